"""Generic packaging of a pythonfmu model into a complete, validated FMI 2.0 Co-Simulation FMU.

Nothing here knows the plate or the controllers: a ``FmuRecipe`` says what goes into one FMU
(the FMU script, the pure-Python packages it imports, a structure file, the variable table) and
``build_fmu`` does the rest. It stages the files, lets pythonfmu package them, then
post-processes the archive where pythonfmu falls short:

* ``modelDescription.xml``: units and unit definitions, min/max, ``ModelStructure`` with
  ``InitialUnknowns`` and output ``dependencies`` (no output depends directly on an input), the
  capability flags (FMU state, serialization, no execution tool), a default experiment and a GUID
  derived from the content, so rebuilding the same sources gives the same GUID;
* ``binaries/linux64``: the native front (``FRONT_SOURCES``: ``native/fmu_front.c`` and its
  ``front_*`` files beside this file, compiled with the system C compiler, together with the
  models' per-step kernels the recipe names, ``FmuRecipe.kernel_sources``) becomes ``<id>.so``
  and pythonfmu's binary moves to ``<id>.pythonfmu.so``;
* ``binaries/win64``: when a MinGW-w64 cross-compiler is found (``MINGW_CC`` or
  ``x86_64-w64-mingw32-gcc``), the same front built for Windows becomes ``<id>.dll`` and
  pythonfmu's DLL moves to ``<id>.pythonfmu.dll``; without one, pythonfmu's DLL stays as it is;
* ``resources/python_runtime.txt``: the libpython and interpreter the FMU was built with, for
  non-Python hosts; ``resources/fmu_build.txt``: the GUID and model identifier, which the front
  checks ``fmi2Instantiate``'s arguments against; ``documentation/index.html``: what the FMU is
  and what it needs.

``fmpy validate`` must then report no problem, else the build fails. The finished FMU replaces
the old one atomically: a failed build leaves no half-written FMU behind.
"""

from __future__ import annotations

import ast
import datetime
import functools
import hashlib
import html
import json
import os
import shutil
import subprocess
import sys
import sysconfig
import tempfile
import uuid
import zipfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from xml.etree import ElementTree as ET

from .relocation import RUNTIME_PACKAGES, RUNTIME_RECORD, record_text
from .variables import VarSpec

RUNTIME_DIR = Path(__file__).resolve().parent
# What every FMI 2.0 face shares, the Python-backed front's and the standalone models': the
# state machine, the calls answered alike, the logging and the serialized state's header.
FMI2_SHARED = ("fmi2_states.h", "fmi2_calls.h", "fmi_log.c", "fmi_log.h", "fmi2_log.c",
               "fmi2_log.h", "state_blob.c", "state_blob.h")
# The native front, by concern (fmu_front.c, the FMI 2.0 face, says which file holds what),
# with the native per-step path its models' kernels plug into (native_step.h).
FRONT_SOURCES = [RUNTIME_DIR / "native" / name for name in
                 ("fmu_front.c", "front_platform.c", "front_python.c", "front_state.c",
                  "front.h", "native_step.c", "native_step.h", *FMI2_SHARED)]
FRONT_FLAGS = ["-shared", "-fPIC", "-O3", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off"]
FRONT_LIBS = ["-ldl", "-lm"]
# The win64 front (MinGW-w64): C99 printf formats, libgcc linked in (the DLL imports only
# KERNEL32 and msvcrt), the kernels' symbols exported as on Linux, and a reproducible file (no
# time stamp, a fixed image base).
WIN64_COMPILER = "x86_64-w64-mingw32-gcc"
WIN64_FLAGS = ["-shared", "-O3", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off",
               "-D__USE_MINGW_ANSI_STDIO=1", "-static-libgcc", "-s"]
WIN64_LINK = ["-Wl,--export-all-symbols,--exclude-libs,ALL,--no-insert-timestamp,"
              "--disable-auto-image-base"]


def native_sources(kernel_sources: Sequence[Path]) -> list[Path]:
    """Everything an FMU's native binary is compiled from (shipped in its sources/): the front
    and the models' kernels (fmu_runtime.kernel loads them from the same binary).
    """
    return [*FRONT_SOURCES, *kernel_sources]

# SI base-unit exponents of every unit the FMUs use (FMI 2.0 BaseUnit attributes).
UNITS: dict[str, dict[str, int]] = {
    "1": {},
    "rad": {"rad": 1},
    "m": {"m": 1},
    "s": {"s": 1},
    "m/s": {"m": 1, "s": -1},
    "1/s": {"s": -1},
    "Hz": {"s": -1},
    "rad/s": {"rad": 1, "s": -1},
    "N": {"kg": 1, "m": 1, "s": -2},
    "Pa": {"kg": 1, "m": -1, "s": -2},
    "kg/m3": {"kg": 1, "m": -3},
    "V": {"kg": 1, "m": 2, "s": -3, "A": -1},
    "F/m": {"kg": -1, "m": -3, "s": 4, "A": 2},
    "m/V": {"kg": -1, "m": -1, "s": 3, "A": 1},
    "N/V": {"m": -1, "s": 1, "A": 1},
    "V/m": {"kg": 1, "m": 1, "s": -3, "A": -1},
    "V/s": {"kg": 1, "m": 2, "s": -4, "A": -1},
    "1/s2": {"s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N/m": {"kg": 1, "s": -2},
    "kg": {"kg": 1},
    "kg.s2/m2": {"kg": 1, "m": -2, "s": 2},
}

# Physical quantity of each unit (FMI 2.0 TypeDefinitions) and the display unit a person would
# rather read (value_display = factor * value), where one helps.
QUANTITIES: dict[str, tuple[str, tuple[str, float] | None]] = {
    "rad": ("Angle", None),
    "m": ("Length", ("mm", 1e3)),
    "s": ("Time", ("ms", 1e3)),
    "m/s": ("Velocity", ("mm/s", 1e3)),
    "1/s": ("Rate", None),
    "Hz": ("Frequency", None),
    "rad/s": ("AngularVelocity", None),
    "N": ("Force", None),
    "Pa": ("Stress", ("GPa", 1e-9)),
    "kg/m3": ("Density", None),
    "V": ("Voltage", None),
    "F/m": ("Permittivity", ("nF/m", 1e9)),
    "m/V": ("PiezoelectricStrainConstant", ("pm/V", 1e12)),
    "N/V": ("ForcePerVoltage", None),
    "V/m": ("ElectricFieldStrength", ("kV/mm", 1e-6)),
    "V/s": ("VoltageRate", None),
    "1/s2": ("RateSquared", None),
    "N.s/m": ("DampingCoefficient", None),
    "N/m": ("Stiffness", None),
    "kg": ("Mass", None),
    "kg.s2/m2": ("InertiaAdaptationGain", None),
}
PROJECT = "smartplate-cosim"
COPYRIGHT = "Copyright (c) 2026 the smartplate-cosim authors"
LICENSE = "MIT"

# pythonfmu copies its whole package into every FMU; these modules only serve building.
PYTHONFMU_BUILD_ONLY = {f"resources/pythonfmu/{name}" for name in
                        ("csvbuilder.py", "deploy.py", "__main__.py")}


BUILD_RECORD = "fmu_build.txt"


class BuildError(RuntimeError):
    """The build could not produce a valid FMU."""


@dataclass
class FmuRecipe:
    """What goes into one FMU."""

    model_identifier: str
    script_name: str  # module name of the FMU script, unique among the project's FMUs
    script_source: str  # its text: declares the Fmi2Slave subclass named model_identifier
    packages: Sequence[Path]  # pure-Python packages (folders) or modules (.py) it imports
    structure_file: str  # resources/<structure_file>, read by the glue
    structure: dict
    variables: Callable[[], list[VarSpec]]  # the glue's variable list, for post-processing
    summary: str
    extra_docs: str = ""
    exclude: Sequence[str] = ()  # package files the FMU does not need
    # the C sources and headers of the per-step kernels its packages load (compiled into the
    # FMU's binary; each header beside its model's Python, where the binding reads it)
    kernel_sources: Sequence[Path] = ()
    # model.png (FMI 2.0: a picture of the model, in the zip root), or what draws it (drawn
    # when the FMU is written, so a recipe made to compare content costs nothing)
    icon: bytes | Callable[[], bytes] | None = None
    default_experiment: dict[str, str] = field(
        default_factory=lambda: {"startTime": "0", "stopTime": "2", "stepSize": "1e-4"})


# ---- native front -------------------------------------------------------------------------
def fmi_headers() -> Path:
    """The standard FMI 2.0 headers shipped with fmpy."""
    import fmpy

    path = Path(fmpy.__file__).parent / "c-code"
    if not (path / "fmi2Functions.h").exists():
        raise BuildError(f"the FMI 2.0 headers are missing from fmpy ({path})")
    return path


def compile_front(out_dir: Path, kernel_sources: Sequence[Path] = ()) -> Path:
    """Compile the native front with these kernels into ``out_dir`` with the system C compiler;
    once per process for the same compiler, headers and sources (a failed compile is not
    remembered).
    """
    compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise BuildError("no C compiler found (install gcc or set CC): it builds the FMUs' "
                         "native front")
    headers = fmi_headers()
    sources = native_sources(kernel_sources)
    digest = hashlib.sha256()
    for source in [*sources, *sorted(headers.glob("fmi2*.h"))]:
        digest.update(source.read_bytes())
    data, mode = _front_library(compiler, str(headers), tuple(sources), digest.hexdigest())
    target = out_dir / f"fmu_front_{digest.hexdigest()[:12]}.so"
    target.write_bytes(data)
    target.chmod(mode)
    return target


def compile_cache() -> Path | None:
    """Where compiled fronts and standalone binaries are kept between processes, by everything
    that enters them
    (``$SMARTPLATE_COMPILE_CACHE``, else ``smartplate/`` in the user's cache folder; ``off``:
    nowhere).
    """
    chosen = os.environ.get("SMARTPLATE_COMPILE_CACHE")
    if chosen == "off":
        return None
    if chosen:
        return Path(chosen)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "smartplate" / "compiled"


def compiler_identity(compiler: str) -> str:
    """The compiler as a cache key part: its resolved file, size and modification time."""
    path = shutil.which(compiler) or compiler
    try:
        info = os.stat(path)
    except OSError:
        return path
    return f"{os.path.realpath(path)}:{info.st_size}:{info.st_mtime_ns}"


def cached_compile(what: str, key: Sequence[object], compile_: Callable[[], bytes]) -> bytes:
    """``compile_()``'s bytes, from the compile cache when ``key`` (the command, the compiler's
    identity and the inputs' digest) was compiled before in any process; a cache that cannot be
    read or written is only skipped.
    """
    folder = compile_cache()
    digest = hashlib.sha256(repr(tuple(key)).encode()).hexdigest()
    entry = folder / f"{what}-{digest[:32]}.bin" if folder else None
    if entry is not None:
        try:
            return entry.read_bytes()
        except OSError:
            pass
    data = compile_()
    if entry is not None:
        try:
            entry.parent.mkdir(parents=True, exist_ok=True)
            partial = entry.with_name(f".{entry.name}.{os.getpid()}")
            partial.write_bytes(data)
            os.replace(partial, entry)  # (atomic: another process reads it whole or not at all)
        except OSError:
            pass
    return data


@functools.cache
def _front_library(compiler: str, headers: str, sources: tuple[Path, ...],
                   sources_digest: str) -> tuple[bytes, int]:
    """The compiled front's bytes and file mode (once per process, and through the compile
    cache between processes).
    """
    folders = sorted({str(source.parent) for source in sources})
    key = ("linux front", compiler_identity(compiler), FRONT_FLAGS, FRONT_LIBS, folders,
           [source.name for source in sources], sources_digest)
    return cached_compile("front", key, lambda: _compile_front_library(compiler, headers,
                                                                       sources)), 0o755


def _compile_front_library(compiler: str, headers: str, sources: tuple[Path, ...]) -> bytes:
    with tempfile.TemporaryDirectory(prefix="front_") as tmp:
        target = Path(tmp) / "fmu_front.so"
        folders = sorted({str(source.parent) for source in sources})
        cmd = [compiler, *FRONT_FLAGS, f"-I{headers}", *(f"-I{folder}" for folder in folders),
               *(str(source) for source in sources if source.suffix == ".c"),
               "-o", str(target), *FRONT_LIBS]
        result = subprocess.run(cmd, capture_output=True, text=True)
        if result.returncode != 0:
            raise BuildError(f"compiling the native front failed:\n{' '.join(cmd)}\n"
                             f"{result.stderr}")
        return target.read_bytes()


def win64_compiler() -> str | None:
    """The MinGW-w64 cross-compiler for the win64 front (``MINGW_CC``), or None."""
    return os.environ.get("MINGW_CC") or shutil.which(WIN64_COMPILER)


WIN64_FRONT = "fmu_front.dll"
"""The name the win64 front is compiled as, once for every FMU, then stored as <id>.dll (a DLL's
export table records the name it was linked as; the loader goes by its file, as the Linux
front's fmu_front.so does)."""


def win64_front_command(compiler: str, headers: str, sources: Sequence[Path]) -> list[str]:
    """The command that compiles the win64 front as ``WIN64_FRONT`` in the sources' folder."""
    c_files = [s.name for s in sources if s.suffix == ".c"]
    return [compiler, *WIN64_FLAGS, f"-I{headers}", *c_files, "-o", WIN64_FRONT, *WIN64_LINK]


@functools.cache
def _win64_front(compiler: str, sources: tuple[Path, ...], sources_digest: str) -> bytes:
    key = ("win64 front", compiler_identity(compiler), WIN64_FLAGS, WIN64_LINK,
           [source.name for source in sources], sources_digest)
    return cached_compile("win64-front", key, lambda: _compile_win64_front(compiler, sources))


def _compile_win64_front(compiler: str, sources: tuple[Path, ...]) -> bytes:
    with tempfile.TemporaryDirectory(prefix="win64_front_") as tmp:
        for source in sources:
            shutil.copy2(source, Path(tmp) / source.name)
        cmd = win64_front_command(compiler, str(fmi_headers()), sources)
        result = subprocess.run(cmd, cwd=tmp, capture_output=True, text=True)
        if result.returncode != 0:
            raise BuildError(f"compiling the win64 front failed:\n{' '.join(cmd)}\n"
                             f"{result.stderr}")
        return (Path(tmp) / WIN64_FRONT).read_bytes()


def compile_win64_front(kernel_sources: Sequence[Path] = ()) -> bytes | None:
    """The win64 front with these kernels (an FMU's <id>.dll), compiled once per process for
    the same compiler and sources, or None without MinGW.
    """
    compiler = win64_compiler()
    if compiler is None:
        return None
    sources = tuple(native_sources(kernel_sources))
    digest = hashlib.sha256(b"".join(s.read_bytes() for s in sources))
    return _win64_front(compiler, sources, digest.hexdigest())


def build_note(ident: str, kernel_sources: Sequence[Path] = ()) -> str:
    """sources/BUILD.txt: how to compile this FMU's native binary on another platform."""
    sources = native_sources(kernel_sources)
    c_files = " ".join(s.name for s in sources if s.suffix == ".c")
    win64 = win64_front_command(WIN64_COMPILER, "<FMI 2.0 headers>", sources)
    flags, link = len(WIN64_FLAGS) + 1, -len(WIN64_LINK)
    win64_lines = [" ".join(win64[:flags]), " ".join(win64[flags:link]), " ".join(win64[link:])]
    return f"""The native front of {ident} (FMI 2.0 Co-Simulation), with the per-step kernels.

binaries/linux64/{ident}.so is compiled from these files; pythonfmu's own library, which runs
the Python model, sits beside it as {ident}.pythonfmu.so and is loaded by the front. To build
the front for another POSIX platform (the front uses dlopen/dladdr there):

    cc {" ".join(FRONT_FLAGS)} -I<FMI 2.0 headers> {c_files} \\
       -o {ident}.so {" ".join(FRONT_LIBS)}

For Windows (x86_64), with the MinGW-w64 cross-compiler (Debian: gcc-mingw-w64-x86-64), in
this folder; the result, {WIN64_FRONT}, is binaries/win64/{ident}.dll when the FMU was built
with it, beside pythonfmu's DLL as {ident}.pythonfmu.dll (see documentation/index.html):

    {(" " + chr(92) + chr(10) + "       ").join(win64_lines)}

The FMI 2.0 headers are the standard ones (fmi2Functions.h, fmi2FunctionTypes.h,
fmi2TypesPlatform.h; fmpy ships them in fmpy/c-code). Put the result in binaries/<platform>/
as {ident}.<ext>, and pythonfmu's library for that platform beside it as
{ident}.pythonfmu.<ext> (the front loads it by that name; pythonfmu ships it for linux64 and
win64 and builds it from its own sources elsewhere). These files are not a source FMU: the
model itself is the Python code in resources/.
"""


def python_runtime() -> dict[str, str]:
    """The shared libpython and the interpreter of this environment ("" if Python is static)."""
    libdir = Path(sysconfig.get_config_var("LIBDIR") or "")
    names = [sysconfig.get_config_var(k) or "" for k in ("INSTSONAME", "LDLIBRARY")]
    libpython = next((str(libdir / n) for n in names if ".so" in n and (libdir / n).exists()), "")
    if sys.platform == "win32":  # pythonXY.dll lives in the base installation
        libpython = str(Path(sys.base_prefix) / "python{}{}.dll".format(*sys.version_info[:2]))
    return {"libpython": libpython, "executable": sys.executable,
            "version": sys.version.split()[0]}


# ---- model description ----------------------------------------------------------------------
def _fmt(value: float) -> str:
    return repr(float(value))


def complete_model_description(xml_text: bytes, recipe: FmuRecipe, guid: str) -> bytes:
    """Add what pythonfmu leaves out (see the module docstring)."""
    root = ET.fromstring(xml_text)
    _describe_model(root, recipe, guid)
    variables = root.find("ModelVariables")
    assert variables is not None
    used_units, enumerations, outputs = _complete_variables(variables, recipe)
    _insert_type_definitions(root, used_units, enumerations)
    old_experiment = root.find("DefaultExperiment")
    if old_experiment is not None:
        root.remove(old_experiment)
    experiment = ET.Element("DefaultExperiment", recipe.default_experiment)
    root.insert(list(root).index(variables), experiment)
    _write_model_structure(root, outputs)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _describe_model(root: ET.Element, recipe: FmuRecipe, guid: str) -> None:
    """The model's identity and the Co-Simulation capabilities the native front provides."""
    root.set("guid", "{" + guid + "}")
    root.set("description", recipe.summary)
    root.set("generationTool", f"{PROJECT} {_version(PROJECT)} (pythonfmu "
             f"{_version('pythonfmu')}, native FMI front)")
    root.set("copyright", COPYRIGHT)
    root.set("license", LICENSE)
    when = build_time()
    if when is not None:  # a reproducible build's time (pythonfmu writes the time of the build)
        root.set("generationDateAndTime", when)
    cs = root.find("CoSimulation")
    assert cs is not None
    cs.attrib.update({
        "needsExecutionTool": "false",
        "canHandleVariableCommunicationStepSize": "true",
        "canInterpolateInputs": "false",
        "canBeInstantiatedOnlyOncePerProcess": "false",
        "canGetAndSetFMUstate": "true",
        "canSerializeFMUstate": "true",
        "canNotUseMemoryManagementFunctions": "true",
        "providesDirectionalDerivative": "false",
    })


def _complete_variables(variables: ET.Element, recipe: FmuRecipe
                        ) -> tuple[set[str], dict[str, tuple[tuple[str, str], ...]], list[int]]:
    """Units, quantities, enumerations, exact starts and bounds of every variable from its
    ``VarSpec``; (the units used, the enumerations, the outputs' indices).
    """
    specs = {s.name: s for s in recipe.variables()}
    used_units: set[str] = set()
    enumerations: dict[str, tuple[tuple[str, str], ...]] = {}
    outputs: list[int] = []
    for index, sv in enumerate(variables.findall("ScalarVariable"), start=1):
        spec = specs.get(sv.get("name", ""))
        if spec is None:
            raise BuildError(f"variable {sv.get('name')} has no specification")
        type_node = sv[0]
        if spec.unit is not None and spec.kind == "Real":
            type_node.set("unit", spec.unit)
            used_units.add(spec.unit)
            if spec.unit in QUANTITIES:
                type_node.set("declaredType", QUANTITIES[spec.unit][0])
        if spec.enumeration:
            if spec.kind != "Integer" or not spec.items:
                raise BuildError(f"{spec.name}: an enumeration needs an Integer with items")
            if enumerations.setdefault(spec.enumeration, spec.items) != spec.items:
                raise BuildError(f"enumeration {spec.enumeration} is declared twice, "
                                 "differently")
            type_node.tag = "Enumeration"  # accessed as an Integer (FMI 2.0, 2.2.7)
            type_node.set("declaredType", spec.enumeration)
        if spec.kind == "Real" and type_node.get("start") is not None:
            # pythonfmu shortens starts ("0.3" for 0.30000000000000004): write the glue's exact
            # value, so a host that reads the start gets what the FMU holds.
            type_node.set("start", _fmt(float(spec.start)))
        for bound, value in (("min", spec.min), ("max", spec.max)):
            if value is not None:
                type_node.set(bound, _fmt(value) if spec.kind == "Real" else str(int(value)))
        if spec.causality == "output":
            outputs.append(index)
    unknown = used_units - UNITS.keys()
    if unknown:
        raise BuildError(f"units without a definition: {sorted(unknown)}")
    return used_units, enumerations, outputs


def _insert_type_definitions(root: ET.Element, used_units: set[str],
                             enumerations: dict[str, tuple[tuple[str, str], ...]]) -> None:
    """UnitDefinitions and TypeDefinitions (quantities, enumerations) after CoSimulation, in
    the schema's order.
    """
    unit_defs = ET.Element("UnitDefinitions")
    type_defs = ET.Element("TypeDefinitions")
    for name in sorted(used_units):
        unit = ET.SubElement(unit_defs, "Unit", {"name": name})
        ET.SubElement(unit, "BaseUnit", {k: str(v) for k, v in UNITS[name].items()})
        if name not in QUANTITIES:
            continue
        quantity, display = QUANTITIES[name]
        attributes = {"quantity": quantity, "unit": name}
        if display is not None:
            ET.SubElement(unit, "DisplayUnit", {"name": display[0], "factor": _fmt(display[1])})
            attributes["displayUnit"] = display[0]
        simple = ET.SubElement(type_defs, "SimpleType", {"name": quantity})
        ET.SubElement(simple, "Real", attributes)
    for type_name, items in sorted(enumerations.items()):
        simple = ET.SubElement(type_defs, "SimpleType", {"name": type_name})
        enum = ET.SubElement(simple, "Enumeration")
        for value, (item, text) in enumerate(items):
            ET.SubElement(enum, "Item", {"name": item, "value": str(value),
                                         "description": text})
    cs = root.find("CoSimulation")
    assert cs is not None
    position = list(root).index(cs) + 1
    root.insert(position, unit_defs)
    if len(type_defs):
        root.insert(position + 1, type_defs)


def _write_model_structure(root: ET.Element, outputs: list[int]) -> None:
    """ModelStructure: the outputs, without direct feedthrough, and the initial unknowns."""
    structure = root.find("ModelStructure")
    if structure is not None:
        root.remove(structure)
    structure = ET.SubElement(root, "ModelStructure")
    if outputs:
        out_node = ET.SubElement(structure, "Outputs")
        for index in outputs:
            # Outputs are functions of the internal state only: no direct feedthrough.
            ET.SubElement(out_node, "Unknown", {"index": str(index), "dependencies": ""})
        initial = ET.SubElement(structure, "InitialUnknowns")
        for index in outputs:
            # Depend on the parameters (initial state, geometry): dependencies left unspecified.
            ET.SubElement(initial, "Unknown", {"index": str(index)})


WIN64_FRONT_DOC = """<li>Windows (x86_64): <code>binaries/win64/{ident}.dll</code> is the same
native front, cross-compiled with MinGW-w64 (it imports only KERNEL32 and msvcrt), beside
pythonfmu's DLL as <code>{ident}.pythonfmu.dll</code>. It loads the <code>pythonXY.dll</code>
recorded in <code>resources/python_runtime.txt</code> or that of the interpreter named by
<code>SMARTPLATE_PYTHON</code>; a record written on Linux names Linux paths, so on Windows set
that variable or retarget the FMU there. This DLL was built and inspected, never run, on
Windows.</li>"""
WIN64_PYTHONFMU_DOC = """<li>The Windows binary is pythonfmu's own, without the native front
(this FMU was built without a MinGW-w64 cross-compiler): errors come back as fmi2Fatal and
illegal call sequences are not rejected there.</li>"""


def documentation_html(recipe: FmuRecipe, runtime: dict[str, str],
                       win64_front: bool = False) -> str:
    """documentation/index.html: what the FMU is, its variables, what a host needs."""
    rows = "\n".join(
        f"<tr><td>{html.escape(s.name)}</td><td>{s.causality}</td><td>{s.variability}</td>"
        f"<td>{s.kind}</td><td>{html.escape(str(s.start))}</td><td>{s.unit or ''}</td>"
        f"<td>{html.escape(s.description)}</td></tr>" for s in recipe.variables())
    packages = ", ".join(f"{name} {_version(name)}" for name in RUNTIME_PACKAGES)
    tools = ", ".join(f"{name} {_version(name)}" for name in ("pythonfmu", "fmpy"))
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{recipe.model_identifier}</title></head><body>
<h1>{recipe.model_identifier}</h1>
<p>{html.escape(recipe.summary)}</p>
{recipe.extra_docs}
<h2>Structure</h2><pre>{html.escape(json.dumps(recipe.structure, indent=1))}</pre>
<h2>Runtime</h2>
<p>FMI 2.0 Co-Simulation, packaged with pythonfmu. The model is Python code: a host runs it with
the Python it was built with, Python {runtime['version']} with {packages} (what the FMU imports
at run time; pythonfmu's runtime is inside the FMU; built with {tools}).</p>
<ul>
<li>Python hosts (fmpy, libcosimpy) with those packages: nothing else needed.</li>
<li>Non-Python hosts on Linux (x86_64): the native front loads the Python runtime recorded in
<code>resources/python_runtime.txt</code> ({html.escape(runtime['libpython'] or 'none found')})
and points it at the interpreter {html.escape(runtime['executable'])}, whose environment must
exist on the host machine. No PYTHON* or LD_* variables are needed.</li>
{(WIN64_FRONT_DOC if win64_front else WIN64_PYTHONFMU_DOC).format(
    ident=recipe.model_identifier)}
</ul>
<h2>Variables</h2>
<table border="1" cellspacing="0" cellpadding="3">
<tr><th>name</th><th>causality</th><th>variability</th><th>type</th><th>start</th><th>unit</th>
<th>description</th></tr>
{rows}
</table></body></html>
"""


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "(not installed)"


# ---- building ---------------------------------------------------------------------------------
SOURCE_DATE_EPOCH = "SOURCE_DATE_EPOCH"
"""Set (seconds since 1970, the reproducible-builds convention) to date the model descriptions
by it instead of the build's time: the same sources then give the same archives."""


def build_time() -> str | None:
    """``SOURCE_DATE_EPOCH`` as an FMI date and time (UTC), or None where it is not set."""
    epoch = os.environ.get(SOURCE_DATE_EPOCH, "").strip()
    if not epoch:
        return None
    try:
        when = datetime.datetime.fromtimestamp(int(epoch), datetime.UTC)
    except (ValueError, OverflowError, OSError):
        raise BuildError(f"{SOURCE_DATE_EPOCH} must be whole seconds since 1970 "
                         f"(got {epoch!r})") from None
    return when.strftime("%Y-%m-%dT%H:%M:%SZ")


ENTRY_TIME = (1980, 1, 1, 0, 0, 0)
"""Every archive entry's time stamp (the zip format's first): the same contents give the same
bytes, whenever they are packaged."""


def add_entry(archive: zipfile.ZipFile, name: str, data: bytes | str,
              executable: bool = False) -> None:
    """``data`` as the entry ``name``, deflated, with the fixed time stamp and a fixed mode
    (0755 for a binary, else 0644).
    """
    info = zipfile.ZipInfo(name, date_time=ENTRY_TIME)
    info.compress_type = zipfile.ZIP_DEFLATED
    info.external_attr = (0o755 if executable else 0o644) << 16
    archive.writestr(info, data)


def content_guid(recipe: FmuRecipe) -> str:
    """A GUID that changes exactly when what the FMU contains changes."""
    digest = hashlib.sha256()
    digest.update(json.dumps(recipe.structure, sort_keys=True).encode())
    digest.update(recipe.script_source.encode())
    files = native_sources(recipe.kernel_sources)
    for package in recipe.packages:
        files += sorted(package.rglob("*.py")) if package.is_dir() else [package]
    for path in files:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    digest.update(_version("pythonfmu").encode())
    return str(uuid.uuid5(uuid.NAMESPACE_URL, digest.hexdigest()))


def built_guid(fmu: Path) -> str | None:
    """The content GUID an FMU of this project was built with (its build record), or None for
    a file that is no such FMU.
    """
    try:
        with zipfile.ZipFile(fmu) as archive:
            record = archive.read(f"resources/{BUILD_RECORD}").decode()
    except (OSError, KeyError, zipfile.BadZipFile, UnicodeDecodeError):
        return None
    for line in record.splitlines():
        key, _, value = line.partition("\t")
        if key == "guid":
            return value.strip("{}")
    return None


VENDOR_PREFIX = "vendored_"

# The FMU script pythonfmu runs. Its binary compiles and runs the script at every instantiation
# and keeps what that creates (about 20 KiB per instance for a script that defines the model
# class), so the script only imports the class, which the build's package defines once.
SCRIPT_SHIM = '''"""FMU script of {ident}: the model class from this build's packages."""

from {top}.{module} import {ident}  # noqa: F401
from {top}.{runtime}.slave import guard_module_dict

guard_module_dict(globals())
'''


def build_tag(recipe: FmuRecipe, guid: str | None = None) -> str:
    """A name part unique to what the FMU contains (from its content GUID)."""
    return (guid or content_guid(recipe)).replace("-", "")[:16]


def _rewrite_imports(source: str, vendored: set[str],
                     target: Callable[[str], str]) -> str:
    """``source`` with every import of a vendored module taken from ``target(module)``."""
    tree = ast.parse(source)
    lines = source.splitlines(keepends=True)
    starts = [0]
    for line in lines:
        starts.append(starts[-1] + len(line))
    edits: list[tuple[int, int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level == 0 and node.module \
                and node.module.split(".")[0] in vendored:
            names = ", ".join(a.name + (f" as {a.asname}" if a.asname else "")
                              for a in node.names)
            text = f"from {target(node.module)} import {names}"
        elif isinstance(node, ast.Import) and any(a.name.split(".")[0] in vendored
                                                  for a in node.names):
            if len(node.names) != 1 or (node.names[0].asname is None
                                        and "." in node.names[0].name):
                raise BuildError(f"write 'from ... import ...' for {ast.unparse(node)!r}: the "
                                 "build renames the packages an FMU ships")
            alias = node.names[0]
            package, _, name = alias.name.rpartition(".")
            text = (f"from {target(package) if package else target('')} import {name}"
                    + (f" as {alias.asname}" if alias.asname else ""))
        else:
            continue
        assert node.end_lineno is not None and node.end_col_offset is not None
        edits.append((starts[node.lineno - 1] + node.col_offset,
                      starts[node.end_lineno - 1] + node.end_col_offset, text))
    for begin, end, text in sorted(edits, reverse=True):
        source = source[:begin] + text + source[end:]
    return source


def relative_imports(source: str, vendored: set[str], depth: int) -> str:
    """A vendored module's imports of the other vendored modules, made relative.

    ``depth`` is the number of path parts below the top-level package (1 for top/mod.py).
    """
    return _relative_imports(source, frozenset(vendored), depth)


@functools.lru_cache(maxsize=512)
def _relative_imports(source: str, vendored: frozenset[str], depth: int) -> str:
    # (every FMU of a build vendors the same modules: each is parsed once per process)
    dots = "." * depth
    return _rewrite_imports(source, set(vendored), lambda module: f"{dots}{module}")


def build_fmu(recipe: FmuRecipe, out_dir: Path,
              runtime: dict[str, str] | None = None) -> Path:
    """Build, post-process and validate one FMU; returns its path in ``out_dir``.

    ``runtime``: the Python runtime record for C hosts (default: this interpreter's).
    """
    from fmpy.validation import validate_fmu
    from pythonfmu.builder import FmuBuilder

    build_time()  # (a malformed SOURCE_DATE_EPOCH is refused before any work)
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{recipe.model_identifier}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"build_{recipe.model_identifier}_") as tmp:
        tmp_dir = Path(tmp)
        front = compile_front(tmp_dir, recipe.kernel_sources)  # (compiled once per process)
        stage = tmp_dir / "stage"
        stage.mkdir()
        # Per-build names: the packages under a top-level package named after the content, the
        # script as a module of its own, so different builds (and the installed sources) run
        # side by side in one process, each with its own code.
        guid = content_guid(recipe)  # hashes every shipped file: once per FMU
        tag = build_tag(recipe, guid)
        top = f"{VENDOR_PREFIX}{tag}"
        vendored = {package.stem for package in recipe.packages}
        if RUNTIME_DIR not in [package.resolve() for package in recipe.packages]:
            raise BuildError(f"{recipe.model_identifier}: the recipe must ship {RUNTIME_DIR.name}"
                             " (its FMU script needs the slave base)")
        top_dir = stage / top
        top_dir.mkdir()
        (top_dir / "__init__.py").write_text(f'"""The Python packages of one build ({tag})."""\n')
        for package in recipe.packages:
            if package.is_dir():
                # (no kernel library built at install: the FMU's own binary carries them)
                shutil.copytree(package, top_dir / package.name, ignore=shutil.ignore_patterns(
                    "__pycache__", "*.pyc", "*.so", "*.pyd", *recipe.exclude))
            else:
                shutil.copy2(package, top_dir / package.name)
        (top_dir / f"{recipe.script_name}.py").write_text(recipe.script_source)
        vendored.add(recipe.script_name)
        script = stage / f"{recipe.script_name}_{tag}.py"
        script.write_text(SCRIPT_SHIM.format(ident=recipe.model_identifier, top=top,
                                             module=recipe.script_name,
                                             runtime=RUNTIME_DIR.name))
        for module in sorted(top_dir.rglob("*.py")):
            depth = len(module.relative_to(top_dir).parts)
            module.write_text(relative_imports(module.read_text(), vendored, depth))
        project_files = [top_dir]
        (stage / recipe.structure_file).write_text(json.dumps(recipe.structure, indent=1))
        project_files.append(stage / recipe.structure_file)
        runtime = runtime or python_runtime()
        win64_front = compile_win64_front(recipe.kernel_sources)
        docs = tmp_dir / "documentation"
        docs.mkdir()
        (docs / "index.html").write_text(documentation_html(recipe, runtime,
                                                            win64_front is not None))

        raw = tmp_dir / "raw.fmu"
        try:
            FmuBuilder.build_FMU(script, dest=raw, project_files=project_files,
                                 documentation_folder=docs)
        except Exception as exc:
            raise BuildError(f"pythonfmu could not build {recipe.model_identifier}: {exc}") \
                from exc
        finished = tmp_dir / f"{recipe.model_identifier}.fmu"
        _post_process(raw, finished, recipe, front, runtime, guid,
                      win64_front)
        problems = validate_fmu(str(finished))
        if problems:
            raise BuildError(f"fmpy validate found problems in {recipe.model_identifier}:\n"
                             + "\n".join(f"  {p}" for p in problems))
        tmp_target = out_dir / f".{recipe.model_identifier}.fmu.tmp"
        shutil.copy2(finished, tmp_target)
        os.replace(tmp_target, target)
    return target


def _post_process(raw: Path, finished: Path, recipe: FmuRecipe, front: Path,
                  runtime: dict[str, str], guid: str, win64_front: bytes | None = None) -> None:
    ident = recipe.model_identifier
    linux_binary = f"binaries/linux64/{ident}.so"
    win64_binary = f"binaries/win64/{ident}.dll"
    with zipfile.ZipFile(raw) as src, zipfile.ZipFile(finished, "w",
                                                       zipfile.ZIP_DEFLATED) as dst:
        names = src.namelist()
        if linux_binary not in names:
            raise BuildError(f"pythonfmu produced no {linux_binary}")
        if win64_front is not None and win64_binary not in names:
            raise BuildError(f"pythonfmu produced no {win64_binary}")
        for name in names:
            data = src.read(name)
            if name == "modelDescription.xml":
                data = complete_model_description(data, recipe, guid)
            if name == linux_binary:
                add_entry(dst, f"binaries/linux64/{ident}.pythonfmu.so", data, executable=True)
                add_entry(dst, linux_binary, front.read_bytes(), executable=True)
                continue
            if name == win64_binary and win64_front is not None:
                add_entry(dst, f"binaries/win64/{ident}.pythonfmu.dll", data, executable=True)
                add_entry(dst, win64_binary, win64_front, executable=True)
                continue
            if "__pycache__" in name or name in PYTHONFMU_BUILD_ONLY:
                continue
            add_entry(dst, name, data, executable=name.startswith("binaries/"))
        add_entry(dst, RUNTIME_RECORD, record_text(runtime))
        if recipe.icon is not None:
            add_entry(dst, "model.png", recipe.icon() if callable(recipe.icon) else recipe.icon)
        for source in native_sources(recipe.kernel_sources):
            add_entry(dst, f"sources/{source.name}", source.read_bytes())
        add_entry(dst, "sources/BUILD.txt", build_note(ident, recipe.kernel_sources))
        # What the native front checks fmi2Instantiate's arguments against (hosts such as
        # fmpy's simulate_fmu extract only binaries/ and resources/).
        add_entry(dst, f"resources/{BUILD_RECORD}",
                  f"guid\t{{{guid}}}\nmodelIdentifier\t{ident}\n")


