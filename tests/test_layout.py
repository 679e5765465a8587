"""The layout's rules, checked on the source: imports flow one way, FMI stays in the scripts."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PACKAGES = ("fmu_runtime", "fmu_plate", "fmu_controller", "cosim")
# What each package may import of the project (besides itself).
ALLOWED = {
    "fmu_runtime": set(),
    "fmu_plate": {"fmu_runtime"},
    "fmu_controller": {"fmu_runtime", "fmu_plate"},
    "cosim": {"fmu_runtime", "fmu_plate", "fmu_controller"},
}
# The FMU scripts: the only model modules that may use the FMI runtime.
FMU_SCRIPTS = {"fmu_plate/plate_fmu.py", "fmu_controller/controller_fmu.py"}
# Of fmu_runtime, model code may load the native per-step kernels (C code, no FMI) and raise
# its ParameterError.
NOT_FMI = {"fmu_runtime.kernel", "fmu_runtime.errors", "fmu_runtime.parameters",
           "fmu_runtime.variables"}


def imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module, imported names) of every absolute import in a file."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(alias.name, []) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            out.append((node.module, [alias.name for alias in node.names]))
    return out


def sources(package: str) -> list[Path]:
    return sorted((ROOT / package).rglob("*.py"))


@pytest.mark.parametrize("package", PACKAGES)
def test_imports_flow_one_way(package: str) -> None:
    for path in sources(package):
        for module, _ in imports(path):
            top = module.split(".")[0]
            if top in PACKAGES and top != package:
                assert top in ALLOWED[package], f"{path.relative_to(ROOT)} imports {module}"


@pytest.mark.parametrize("package", ["fmu_plate", "fmu_controller"])
def test_only_the_fmu_scripts_touch_fmi(package: str) -> None:
    for path in sources(package):
        relative = str(path.relative_to(ROOT))
        for module, names in imports(path):
            used = [f"{module}.{n}" for n in names] if module == "fmu_runtime" else [module]
            fmi = [m for m in used if m.split(".")[0] in ("pythonfmu", "fmu_runtime", "fmpy")
                   and m not in NOT_FMI]
            assert not fmi or relative in FMU_SCRIPTS, f"{relative} imports {fmi}"


def test_no_module_imports_a_private_name_of_another() -> None:
    for package in PACKAGES:
        for path in sources(package):
            for module, names in imports(path):
                private = [n for n in names if n.startswith("_") and not n.startswith("__")]
                assert not private, f"{path.relative_to(ROOT)} imports {private} from {module}"


# The command line: argparse and printing over the library (cosim/cli/, and the entry points),
# imported by nothing in it.
ENTRY_POINTS = {"cosim.__main__", "cosim.console"}


def _is_command_line(module: str) -> bool:
    return module in ENTRY_POINTS or module == "cosim.cli" or module.startswith("cosim.cli.")


def test_the_library_does_not_import_the_command_line() -> None:
    for path in sources("cosim"):
        if _is_command_line(_module(path)):
            continue
        cli = sorted(m for m in _runtime_imports(path, "cosim") if _is_command_line(m))
        assert not cli, f"{path.relative_to(ROOT)} imports {cli}"


def _runtime_imports(path: Path, package: str) -> set[str]:
    """The project modules a file imports when it runs (in functions too; not the ones under
    ``if TYPE_CHECKING:``, which only name types), as dotted names."""
    tree = ast.parse(path.read_text())
    type_only = {id(n) for node in ast.walk(tree) if isinstance(node, ast.If)
                 and ast.unparse(node.test) in ("TYPE_CHECKING", "typing.TYPE_CHECKING")
                 for n in ast.walk(node)}
    here = _module(path)
    parent = here if path.name == "__init__.py" else here.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(tree):
        if id(node) in type_only:
            continue
        if isinstance(node, ast.Import):
            out |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = parent.split(".")[: len(parent.split(".")) - node.level + 1]
                base = ".".join([*up, *([node.module] if node.module else [])])
            out |= {base, *(f"{base}.{alias.name}" for alias in node.names)}
    return {m.removesuffix(".__init__") for m in out if m.split(".")[0] == package}


def _module(path: Path) -> str:
    return ".".join(path.relative_to(ROOT).with_suffix("").parts).removesuffix(".__init__")


@pytest.mark.parametrize("package", PACKAGES)
def test_no_import_cycles_inside_a_package(package: str) -> None:
    modules = {_module(p): p for p in sources(package)}
    edges = {name: _runtime_imports(path, package) & set(modules) - {name}
             for name, path in modules.items()}

    def reaches(start: str, goal: str) -> list[str] | None:
        seen, todo = set(), [[start]]
        while todo:
            route = todo.pop()
            for nxt in edges[route[-1]]:
                if nxt == goal:
                    return [*route, nxt]
                if nxt not in seen:
                    seen.add(nxt)
                    todo.append([*route, nxt])
        return None

    for name in modules:
        for target in edges[name]:
            if target == package:  # the package's __init__ re-exports its modules
                continue
            back = reaches(target, name)
            assert back is None, f"import cycle: {name} -> {' -> '.join(back or [])}"


def test_cosim_reaches_fmpy_only_through_its_fmi_module() -> None:
    for path in sources("cosim"):
        relative = str(path.relative_to(ROOT))
        used = [m for m, _ in imports(path) if m.split(".")[0] == "fmpy"]
        assert not used or relative == "cosim/fmi.py", f"{relative} imports {used}"
        text = path.read_text()
        if relative != "cosim/fmi.py":
            assert ".slave.dll" not in text and ".slave.component" not in text, \
                f"{relative} reaches into fmpy's slave object"


def test_no_test_imports_another_test_module_or_conftest() -> None:
    tests = ROOT / "tests"
    own = {p.stem for p in tests.glob("test_*.py")} | {"conftest"}
    for path in sorted(tests.rglob("*.py")):
        for module, _ in imports(path):
            assert module.removeprefix("tests.").split(".")[0] not in own, \
                f"{path.relative_to(ROOT)} imports {module}: shared code goes in tests/helpers"


# Private names of the standard library the project uses on purpose (os._exit ends a process
# without running cleanup; argparse's subparsers type has no public name).
STDLIB_PRIVATE = {"_exit", "_SubParsersAction", "_fields_"}  # (_fields_: ctypes' own)


def _private_names_defined(tree: ast.AST) -> set[str]:
    """Private names a module defines itself: functions, classes, variables, and attributes
    of its own objects (``self._x = ...``)."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            names.add(node.name)
        elif isinstance(node, ast.Name) and isinstance(node.ctx, ast.Store):
            names.add(node.id)
        elif isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) \
                and isinstance(node.value, ast.Name) and node.value.id in ("self", "cls"):
            names.add(node.attr)
        elif isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
    return {n for n in names if n.startswith("_")}


@pytest.mark.parametrize("package", PACKAGES)
def test_no_module_reads_a_private_attribute_of_another(package: str) -> None:
    """``obj._name`` (or getattr/setattr with such a name) only where the module itself
    defines ``_name``: what one module needs of another is public, named and documented."""
    for path in sources(package):
        tree = ast.parse(path.read_text())
        own = _private_names_defined(tree) | STDLIB_PRIVATE
        for node in ast.walk(tree):
            name = None
            if isinstance(node, ast.Attribute) and not (
                    isinstance(node.value, ast.Name) and node.value.id in ("self", "cls")):
                name = node.attr
            elif isinstance(node, ast.Call) and isinstance(node.func, ast.Name) \
                    and node.func.id in ("getattr", "setattr", "hasattr") \
                    and len(node.args) > 1 and isinstance(node.args[1], ast.Constant):
                name = node.args[1].value
            if isinstance(name, str) and name.startswith("_") and not name.startswith("__"):
                assert name in own, \
                    f"{path.relative_to(ROOT)}:{node.lineno} reads {name} of another module"


def test_the_plate_fmu_loads_no_scipy() -> None:
    """The plate runs on numpy alone: with scipy loaded in its embedded interpreter, the plain
    C host that runs the plate and a controller crashed in Python's finalisation at exit."""
    code = ("import sys, fmu_plate.plate_fmu, fmu_plate.model\n"
            "from fmu_plate import PlateModel, PlateParams\n"
            "PlateModel(PlateParams(n_modes=6, patch_model=1))\n"
            "loaded = sorted(m for m in sys.modules if m.split('.')[0] == 'scipy')\n"
            "assert not loaded, loaded\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr


def test_the_runtimes_c_code_knows_no_model() -> None:
    """fmu_runtime's C (the fronts, the standalone faces, the per-step path) reaches a model
    only through its contracts (model.h, ns_model_step): it includes no model's header and
    calls no model's kernel (sk_*), so a model's C lives with the model."""
    native = ROOT / "fmu_runtime" / "native"
    own = {path.name for path in native.glob("*.h")}
    standard = {"fmi2Functions.h", "fmi3Functions.h"}
    for path in sorted(native.glob("*.[ch]")):
        code = re.sub(r"/\*.*?\*/", "", path.read_text(), flags=re.S)
        included = set(re.findall(r'#include "([^"]+)"', code))
        assert included <= own | standard, f"{path.name} includes {included - own - standard}"
        assert not re.findall(r"\bsk_\w+", code), path.name
