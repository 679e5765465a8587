"""The layout's rules, checked on the source: imports flow one way, FMI stays in the scripts."""

from __future__ import annotations

import ast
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
# Of fmu_runtime, model code may load the native per-step kernels (C code, no FMI).
NOT_FMI = {"fmu_runtime.kernel"}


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


# The command line: argparse and printing over the library, imported by nothing in it.
CLI_MODULES = {"cosim/cli.py", "cosim/study_cli.py", "cosim/frf_command.py", "cosim/__main__.py",
               "cosim/console.py"}


def test_the_library_does_not_import_the_command_line() -> None:
    for path in sources("cosim"):
        relative = str(path.relative_to(ROOT))
        if relative in CLI_MODULES:
            continue
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                module = ("cosim." if node.level else "") + (node.module or "")
                assert module not in {f"cosim.{Path(m).stem}" for m in CLI_MODULES}, \
                    f"{relative} imports {module}"
