"""The project's FMUs: one recipe for the plate, one per registered controller law.

``build_all`` builds them all into one folder, all or nothing; ``main`` is ``build_fmus.py`` and
``cosim build``. How one FMU is packaged is generic and lives in ``fmu_runtime.packaging``.

``build_standalone_all`` (``cosim build --standalone``) builds the standalone FMUs, models in C
without Python at run time (``fmu_runtime.standalone``), into the folder's ``standalone/``
(FMI 2.0) and ``fmi3/`` (FMI 3.0): the plate from its C core
(``fmu_plate/native/plate_core.c``), the laws with a C core from theirs
(``fmu_controller/native/controller_core.c`` and the law's file: every built-in law); a law
without one (a user's own law) is copied into ``standalone/`` as its Python FMU, and the
folder's record (``standalone.txt``) says which is which.
"""

from __future__ import annotations

import argparse
import inspect
import io
import json
import os
import sys
import tempfile
import zipfile
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from fmu_controller import native_laws
from fmu_controller.controller_fmu import STRUCTURE_FILE as CONTROLLER_STRUCTURE_FILE
from fmu_controller.controller_fmu import controller_variables
from fmu_controller.estimator import checked_pinv
from fmu_controller.laws import ModalController
from fmu_controller.registry import CONTROLLERS, law_named
from fmu_plate import kernel_binding as plate_kernel
from fmu_plate.model import PlateModel
from fmu_plate.params import PlateParams
from fmu_plate.plate_fmu import STRUCTURE_FILE as PLATE_STRUCTURE_FILE
from fmu_plate.plate_fmu import plate_variables
from fmu_runtime.packaging import (
    BuildError,
    FmuRecipe,
    build_fmu,
    built_guid,
    content_guid,
)
from fmu_runtime.parameters import declared
from fmu_runtime.relocation import RelocationError, check_imports, runtime_of
from fmu_runtime.slave import BuildStructure
from fmu_runtime.standalone import (
    StandaloneRecipe,
    build_standalone,
    build_targets,
    standalone_guid,
)

from .system import ConfigurationError, Structure, structure_for

ROOT = Path(__file__).resolve().parent.parent
# Where the FMUs are built and looked for unless a command is given a folder: SMARTPLATE_FMUS,
# or the checkout's fmus/ (an installed, non-editable copy has no checkout: set the variable).
FMUS_VARIABLE = "SMARTPLATE_FMUS"
DEFAULT_FMUS = Path(os.environ.get(FMUS_VARIABLE) or ROOT / "fmus")
DEFAULT_FMUS_TEXT = f"${FMUS_VARIABLE}, or the project's fmus/"  # for the commands' --help

# The FMU scripts are top-level modules of their own; the packages' __main__ only serves the
# command line.
_NOT_IN_FMUS = ("__main__.py", "plate_fmu.py")
RUNTIME_PACKAGES = [ROOT / "fmu_runtime", ROOT / "fmu_plate"]
# The per-step kernels in a Python FMU's binary: the plate's, and with a controller (whose
# design plate is a PlateModel) the laws' as well.
PLATE_KERNEL = plate_kernel.SOURCES
CONTROLLER_KERNELS = (*plate_kernel.SOURCES, *native_laws.SOURCES)


def geometry_icon(structure: Structure, title: str) -> bytes:
    """model.png: the plate of this structure to scale, its patches, load point and probe."""
    from matplotlib.figure import Figure  # (no pyplot: no backend to choose)
    from matplotlib.patches import Rectangle

    p = structure.params()
    fig = Figure(figsize=(2.56, 2.56), dpi=100)
    ax = fig.add_axes((0.04, 0.04, 0.92, 0.8))
    ax.add_patch(Rectangle((0, 0), p.a, p.b, facecolor="#d9dde3", edgecolor="#333333", lw=2))
    for x, y in zip(p.patch_x, p.patch_y, strict=True):
        ax.add_patch(Rectangle((x - p.patch_a / 2, y - p.patch_b / 2), p.patch_a, p.patch_b,
                               facecolor="#c8a03c", edgecolor="#6b5210"))
    ax.plot([p.load_x], [p.load_y], marker="v", color="#b22222", markersize=9)
    ax.plot([p.probe_x], [p.probe_y], marker="o", mfc="none", color="#1f4e9c", markersize=12)
    ax.set_xlim(-0.02 * p.a, 1.02 * p.a)
    ax.set_ylim(-0.02 * p.b, 1.02 * p.b)
    ax.set_aspect("equal")
    ax.axis("off")
    fig.suptitle(title, fontsize=10)
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", metadata={"Software": None})
    return buffer.getvalue()


def plate_recipe(structure: Structure) -> FmuRecipe:
    """The Plate FMU for this structure."""
    n, p = len(structure.modes), len(structure.patch_x)
    params = structure.params()
    return FmuRecipe(
        model_identifier="Plate",
        script_name="plate_fmu",
        script_source=(ROOT / "fmu_plate" / "plate_fmu.py").read_text(),
        packages=RUNTIME_PACKAGES,
        exclude=_NOT_IN_FMUS,
        kernel_sources=PLATE_KERNEL,
        structure_file=PLATE_STRUCTURE_FILE,
        structure=structure.as_json,
        variables=lambda: plate_variables(list(structure.modes), p, params),
        summary=(f"Von Karman smart plate, {n} modes {list(structure.modes)}, {p} collocated "
                 "piezo patch pairs (Al-Shuka et al., FME Transactions 2022)"),
        extra_docs=("<p>Inputs v_act[k] (V) and f_ext (N) are held over each step (zero-order "
                    "hold); outputs v_sens[k] (V), q[i] (m), qd[i] (m/s), w_probe (m). See the "
                    "project's documentation, docs/reference/plate-fmu.md.</p>"),
        icon=lambda: geometry_icon(structure, "Plate"),
    )


PLATE_SETUP = [ROOT / "fmu_plate" / "native" / name
               for name in ("plate_setup.c", "plate_setup.h", "plate_kernel.h")]
PLATE_CORE = [ROOT / "fmu_plate" / "native" / "plate_core.c", *PLATE_SETUP,
              ROOT / "fmu_plate" / "native" / "plate_kernel.c"]


def plate_structure_lines(structure: Structure) -> str:
    """The plate core's part of model_config.h: its mode set and number of patches."""
    modes = structure.modes
    return "\n".join([
        f"#define PLATE_N_MODES {len(modes)}",
        f"#define PLATE_N_PATCHES {structure.n_patches}",
        "static const int PLATE_MODE_M[PLATE_N_MODES] = {"
        + ", ".join(str(m) for m, _ in modes) + "};",
        "static const int PLATE_MODE_N[PLATE_N_MODES] = {"
        + ", ".join(str(n) for _, n in modes) + "};"])


def plate_standalone_recipe(python_fmu: Path) -> StandaloneRecipe:
    """The standalone twin of the Python Plate FMU ``python_fmu``, for its structure."""
    structure = built_structure(python_fmu)
    if structure is None:
        raise BuildError(f"{python_fmu} is not a Plate FMU of this project")
    n = len(structure.modes)
    return StandaloneRecipe(
        model_identifier="Plate", python_fmu=python_fmu, sources=PLATE_CORE,
        optimized_sources=plate_kernel.SOURCES,
        variables=plate_variables(list(structure.modes), structure.n_patches,
                                  structure.params()),
        declarations={p.name: p for p in declared(PlateParams)},
        model_config=plate_structure_lines(structure),
        summary=(f"Von Karman smart plate, {n} modes {list(structure.modes)}, "
                 f"{structure.n_patches} collocated piezo patch pairs (Al-Shuka et al., FME "
                 "Transactions 2022); standalone: the model in C, no Python at run time"))


CONTROLLER_NATIVE = ROOT / "fmu_controller" / "native"
CONTROLLER_CORE = [*(CONTROLLER_NATIVE / name for name in (
    "controller_core.c", "controller_core.h", "dense.c", "dense.h", "rolloff.c", "rolloff.h",
    "residual.c", "residual.h")),
    *native_laws.SOURCES, *PLATE_SETUP]
# The laws with a C core: the kernel's name for the law, and its law file (controller_core.h)
# with what that file builds on.
_LINEAR = ("linear_model.c", "linear_model.h")
STANDALONE_LAWS = {"dvf": ("SK_LAW_DVF", ("law_velocity.c",)),
                   "dob": ("SK_LAW_DOB", ("law_velocity.c",)),
                   "vvec": ("SK_LAW_VVEC", ("law_fat.c",)), "fbl": ("SK_LAW_FBL", ("law_fat.c",)),
                   "bsc": ("SK_LAW_BSC", ("law_fat.c",)), "ppf": ("SK_LAW_PPF", ("law_ppf.c",)),
                   "resonant": ("SK_LAW_LINEAR", ("law_resonant.c", *_LINEAR)),
                   "cppf": ("SK_LAW_LINEAR", ("law_cppf.c", *_LINEAR)),
                   "lqg": ("SK_LAW_LINEAR", ("law_lqg.c", *_LINEAR)),
                   "fxlms": ("SK_LAW_FXLMS", ("law_fxlms.c",))}


def controller_standalone_recipe(law: type[ModalController], python_dir: Path
                                 ) -> StandaloneRecipe:
    """The standalone twin of the law's Python FMU in ``python_dir`` (its structure is the
    folder's Plate.fmu's).
    """
    structure = built_structure(python_dir / "Plate.fmu")
    if structure is None:
        raise BuildError(f"{python_dir / 'Plate.fmu'} is not a Plate FMU of this project")
    declarations = {p.name: p for p in declared(PlateParams)}
    declarations.update({p.name: p for p in declared(law.gains_type)})
    kernel_law, law_files = STANDALONE_LAWS[law.name]
    return StandaloneRecipe(
        model_identifier=law.model_identifier,
        python_fmu=python_dir / f"{law.model_identifier}.fmu",
        sources=[*CONTROLLER_CORE, *(CONTROLLER_NATIVE / name for name in law_files)],
        optimized_sources=[*native_laws.SOURCES, CONTROLLER_NATIVE / "dense.c"],
        variables=controller_variables(law, list(structure.modes), structure.n_patches,
                                       structure.params()),
        declarations=declarations,
        model_config=(plate_structure_lines(structure)
                      + f"\n#define CONTROLLER_LAW {kernel_law}"),
        summary=(f"Smart-plate vibration controller: {law.title}; modal estimator from the "
                 "collocated sensors (Al-Shuka et al., FME Transactions 2022); standalone: the "
                 "law and its estimator in C, no Python at run time"))


def controller_script(law: type[ModalController]) -> str:
    """The FMU script of a law: a subclass of ControllerSlave named after its identifier."""
    return f'''"""Controller FMU {law.model_identifier}: {law.title}.

Written by the build from the law registry; the glue is fmu_controller.controller_fmu.
"""

from {law.__module__} import {law.__qualname__} as law_class
from fmu_controller.controller_fmu import ControllerSlave
from fmu_runtime.slave import guard_module_dict

guard_module_dict(globals())


class {law.model_identifier}(ControllerSlave):
    """{law.title}"""

    law_class = law_class
'''


def controller_recipe(law: type[ModalController] | str, structure: Structure) -> FmuRecipe:
    """The controller FMU of a registered law (class or short name) for this structure."""
    law_cls = law_named(law) if isinstance(law, str) else law
    params = structure.params()
    n, p = len(structure.modes), len(structure.patch_x)
    packages = [*RUNTIME_PACKAGES, ROOT / "fmu_controller"]
    module_file = Path(inspect.getfile(law_cls)).resolve()
    if not module_file.is_relative_to(ROOT / "fmu_controller"):
        if "." in law_cls.__module__:
            raise BuildError(f"law {law_cls.__qualname__}: a law outside fmu_controller must be "
                             f"defined in a top-level module (got {law_cls.__module__!r})")
        packages.append(module_file)  # a user's law in a module of its own
    return FmuRecipe(
        model_identifier=law_cls.model_identifier,
        script_name=f"{law_cls.name}_fmu",
        script_source=controller_script(law_cls),
        packages=packages,
        exclude=_NOT_IN_FMUS,
        kernel_sources=CONTROLLER_KERNELS,
        structure_file=CONTROLLER_STRUCTURE_FILE,
        structure=structure.as_json,
        variables=lambda: controller_variables(law_cls, list(structure.modes), p, params),
        summary=(f"Smart-plate vibration controller: {law_cls.title}; {n} modes "
                 f"{list(structure.modes)}, {p} patch pairs; sees sensor voltages only"),
        extra_docs=("<p>Input v_sens[k] (V); outputs v_act[k] (V), the voltages to hold over "
                    "the step just taken (computed from v_sens at its start), q_hat[i], "
                    "qd_hat[i]. See the project's documentation, docs/guide/controllers.md."
                    "</p>"),
        icon=lambda: geometry_icon(structure, law_cls.model_identifier),
    )


def built_structure(plate_fmu: Path) -> Structure | None:
    """The structure (modes, patches) a Plate FMU of this project was built for, or None."""
    try:
        with zipfile.ZipFile(plate_fmu) as archive:
            data = json.loads(archive.read(f"resources/{PLATE_STRUCTURE_FILE}"))
        built = BuildStructure.from_json(data, str(plate_fmu))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile):
        return None
    return Structure(built.modes, built.patch_x, built.patch_y)


def stale_fmus(out_dir: Path) -> list[Path]:
    """The FMUs of ``out_dir`` (the plate and every registered law's) that these sources would
    build differently: built from other code (an edited law, another version of the project)
    for the structure of its Plate.fmu. Empty when that structure cannot be read or is not one
    ``build_all`` makes (nothing to rebuild it as).
    """
    structure = built_structure(out_dir / "Plate.fmu")
    if structure is None or structure != structure_for(structure.modes, structure.n_patches):
        return []
    recipes = [plate_recipe(structure)] + [controller_recipe(law, structure)
                                           for law in CONTROLLERS.values()]
    return [out_dir / f"{recipe.model_identifier}.fmu" for recipe in recipes
            if built_guid(out_dir / f"{recipe.model_identifier}.fmu") != content_guid(recipe)]


def build_all(out_dir: Path, modes: Sequence[tuple[int, int]] | int = 2, n_patches: int = 2,
              log: Callable[[str], None] = print,
              laws: Sequence[type[ModalController] | str] | None = None,
              python: Path | None = None) -> list[Path]:
    """Build the plate and a controller FMU per law (default: every registered law).

    ``python``: the interpreter C hosts are to run the FMUs with (default: this one), checked
    as ``cosim retarget`` checks it, each FMU's imports included, before anything is replaced.
    """
    try:
        structure = structure_for(modes, n_patches)
        runtime = runtime_of(python) if python is not None else None
    except (ConfigurationError, RelocationError) as exc:
        raise BuildError(str(exc)) from exc
    warning = observability_warning(structure)
    if warning:
        log(f"warning: {warning}")
    chosen = list(CONTROLLERS.values()) if laws is None else list(laws)
    recipes = [plate_recipe(structure)] + [controller_recipe(law, structure) for law in chosen]
    built = []
    out_dir.mkdir(parents=True, exist_ok=True)
    # All or nothing: a failure leaves the previous set of FMUs in out_dir untouched.
    with tempfile.TemporaryDirectory(prefix="fmus_", dir=out_dir) as tmp:
        staging = Path(tmp)
        staged = [build_fmu(recipe, staging / "fmus", runtime) for recipe in recipes]
        if runtime is not None:
            for path in staged:
                try:
                    check_imports(path, runtime["executable"])
                except RelocationError as exc:
                    raise BuildError(str(exc)) from exc
        for recipe, path in zip(recipes, staged, strict=True):
            target = out_dir / path.name
            os.replace(path, target)
            log(f"built {target} ({recipe.summary})")
            built.append(target)
    return built


STANDALONE_FOLDER = "standalone"
FMI3_FOLDER = "fmi3"
STANDALONE_RECORD = "standalone.txt"


def standalone_folder(fmu_dir: Path) -> bool:
    """Whether ``fmu_dir`` is (or is to be) a folder of standalone FMUs (FMI 2.0)."""
    return fmu_dir.name == STANDALONE_FOLDER or (fmu_dir / STANDALONE_RECORD).exists()


def _standalone_record(python_dir: Path) -> str:
    """What the standalone FMUs built from ``python_dir``'s FMUs are, one line each: the path
    below ``python_dir``, its kind (a standalone build, or a copy of the Python FMU) and the
    GUID it must have.
    """
    recipe = plate_standalone_recipe(python_dir / "Plate.fmu")
    lines = [f"{STANDALONE_FOLDER}/Plate.fmu\tstandalone FMI 2.0\t{standalone_guid(recipe, 2)}",
             f"{FMI3_FOLDER}/Plate.fmu\tstandalone FMI 3.0\t{standalone_guid(recipe, 3)}"]
    for law in CONTROLLERS.values():
        name = f"{law.model_identifier}.fmu"
        if law.name in STANDALONE_LAWS and (python_dir / name).exists():
            law_recipe = controller_standalone_recipe(law, python_dir)
            lines += [f"{STANDALONE_FOLDER}/{name}\tstandalone FMI 2.0\t"
                      f"{standalone_guid(law_recipe, 2)}",
                      f"{FMI3_FOLDER}/{name}\tstandalone FMI 3.0\t"
                      f"{standalone_guid(law_recipe, 3)}"]
        elif (python_dir / name).exists():
            lines.append(f"{STANDALONE_FOLDER}/{name}\tPython FMU, copied\t"
                         f"{built_guid(python_dir / name)}")
    return "\n".join(lines) + "\n"


def stale_standalone(out_dir: Path) -> bool:
    """Whether the standalone folder ``out_dir`` (or its FMI 3.0 sibling) is missing an FMU or
    holds another build than its Python FMUs (the folder above it) and these sources make.
    """
    python_dir = out_dir.parent
    record = out_dir / STANDALONE_RECORD
    if not record.exists() or not (python_dir / "Plate.fmu").exists():
        return True
    try:
        expected = _standalone_record(python_dir)
    except BuildError:
        return True
    paths = [line.split("\t")[0] for line in expected.splitlines()]
    return (record.read_text() != expected
            or not all((python_dir / path).exists() for path in paths))


def build_standalone_all(python_dir: Path, log: Callable[[str], None] = print,
                         macos: bool = False) -> list[Path]:
    """The standalone FMUs of ``python_dir``'s Python FMUs (same structure, same variables),
    all or nothing: the plate as FMI 2.0 into ``python_dir/standalone`` and as FMI 3.0 into
    ``python_dir/fmi3``; the laws with a C core (``STANDALONE_LAWS``) the same way, each other
    law's FMU of the folder copied into ``standalone`` as its Python FMU (said in the log and
    in standalone.txt; ``fmi3`` holds only standalone FMUs). Linux and Windows binaries, with
    ``macos`` the macOS ones too (cross-compiled by zig's C compiler, never run).
    """
    recipe = plate_standalone_recipe(python_dir / "Plate.fmu")  # (refused before any folder)
    out_dir, fmi3_dir = python_dir / STANDALONE_FOLDER, python_dir / FMI3_FOLDER
    out_dir.mkdir(parents=True, exist_ok=True)
    fmi3_dir.mkdir(parents=True, exist_ok=True)
    built = []
    with tempfile.TemporaryDirectory(prefix="standalone_", dir=out_dir) as tmp:
        staging = Path(tmp)
        jobs = [(recipe, 2, out_dir, recipe.summary),
                (recipe, 3, fmi3_dir, "the same, FMI 3.0 Co-Simulation")]
        for law in CONTROLLERS.values():
            if law.name in STANDALONE_LAWS and (python_dir / f"{law.model_identifier}.fmu"
                                                ).exists():
                law_recipe = controller_standalone_recipe(law, python_dir)
                jobs += [(law_recipe, 2, out_dir, law_recipe.summary),
                         (law_recipe, 3, fmi3_dir, "the same, FMI 3.0 Co-Simulation")]
        # (the compilers run as subprocesses: two at a time use both cores)
        with ThreadPoolExecutor(max_workers=2) as pool:
            paths = list(pool.map(lambda job: build_standalone(
                job[0], staging / f"{job[0].model_identifier}-{job[1]}", job[1], macos), jobs))
        staged = [(path, folder, summary)
                  for path, (_, _, folder, summary) in zip(paths, jobs, strict=True)]
        for law in CONTROLLERS.values():
            name = f"{law.model_identifier}.fmu"
            if law.name in STANDALONE_LAWS or not (python_dir / name).exists():
                continue  # (built above; or a folder built for some laws only)
            copy = staging / name
            copy.write_bytes((python_dir / name).read_bytes())
            staged.append((copy, out_dir,
                           f"{law.title}: the Python FMU (the law has no C core)"))
        record = _standalone_record(python_dir)
        for path, folder, summary in staged:
            target = folder / path.name
            os.replace(path, target)
            log(f"built {target} ({summary})")
            built.append(target)
        (out_dir / STANDALONE_RECORD).write_text(record)
    return built


def observability_warning(structure: Structure) -> str | None:
    """Why the controllers cannot start with the default patch layout, if they cannot."""
    model = PlateModel(structure.params().with_(nonlinear=False))
    try:
        checked_pinv(model.sensor, "observe", model.modes)
        checked_pinv(model.actuator, "drive", model.modes)
    except ValueError as exc:
        return (f"with the default patch layout the controllers cannot start ({exc}); set "
                "patch_x[k]/patch_y[k] on them (and the plate) before initialization")
    return None


def parse_mode(text: str) -> tuple[int, int]:
    try:
        m, n = (int(v) for v in text.split(","))
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"a mode is written m,n (got {text!r})") from exc
    return m, n


def add_build_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--modes", type=int, default=2,
                        help="number of lowest plate modes (default 2: (1,1) and (2,1))")
    parser.add_argument("--mode-list", type=parse_mode, nargs="+", metavar="M,N",
                        help="explicit modes instead of --modes, e.g. 1,1 2,1 1,2")
    parser.add_argument("--patches", type=int, default=2,
                        help="number of collocated patch pairs, spread evenly along y = b/2 "
                             "(default 2: at a/4 and 3a/4)")
    parser.add_argument("--python", type=Path, default=None, metavar="PATH",
                        help="the Python interpreter C hosts run the FMUs with (default: this "
                             "one); checked first, as by cosim retarget")
    parser.add_argument("--out", type=Path, default=DEFAULT_FMUS,
                        help=f"output folder (default: {DEFAULT_FMUS_TEXT})")
    parser.add_argument("--standalone", action="store_true",
                        help="also build the standalone FMUs (models in C, no Python at run "
                             "time) into OUT/standalone/ (FMI 2.0) and OUT/fmi3/ (FMI 3.0)")
    parser.add_argument("--macos", action="store_true",
                        help="with --standalone: also their macOS binaries (x86_64; FMI 3.0 "
                             "also arm64), cross-compiled by zig's C compiler (pip install "
                             "ziglang); built, never run")


def modes_arg(args: argparse.Namespace) -> Sequence[tuple[int, int]] | int:
    return args.mode_list if args.mode_list else args.modes


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="build_fmus.py",
        description="Build the project's FMI 2.0 Co-Simulation FMUs (pythonfmu), complete and "
                    "validate their model descriptions. The number of modes and patches is "
                    "structural: it is fixed here, at build time.")
    add_build_arguments(parser)
    return build_from_args(parser.parse_args(argv))


def build_from_args(args: argparse.Namespace) -> int:
    """``cosim build`` and ``build_fmus.py`` with ``add_build_arguments``' options."""
    try:
        if args.macos and not args.standalone:
            raise BuildError("--macos builds the standalone FMUs' macOS binaries: give "
                             "--standalone too")
        if args.macos:
            build_targets(3, macos=True)  # (refused without zig, before anything is built)
        build_all(Path(args.out), modes_arg(args), args.patches, python=args.python)
        if args.standalone:
            build_standalone_all(Path(args.out), macos=args.macos)
    except BuildError as exc:
        print(f"build failed: {exc}", file=sys.stderr)
        return 1
    return 0
