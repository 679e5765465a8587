"""Standalone FMUs: a model's C core behind the FMI 2.0 face ``native/fmi2_model_face.c`` or the
FMI 3.0 face ``native/fmi3_model_face.c``, with no Python at run time (only the C library and
libm).

Generic: a model brings its C sources and its variables (``StandaloneRecipe``); this module
writes the configuration its core is compiled with (``model_config.h``: the value references
``VR_<name>`` and the structure; ``model_identity.c``: the identifier, the GUID and the
variable table with each parameter's declared range), compiles the
binaries (Linux with the system C compiler, Windows with MinGW-w64 when present) and packages
them with the model description of the model's Python FMU (FMI 3.0: one made from it), so a
standalone FMU has exactly the Python FMU's variables, value references, units and bounds. The
project's recipes (``cosim.build``: ``plate_standalone_recipe``,
``controller_standalone_recipe``) say which sources and which structure.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.util
import os
import re
import shutil
import subprocess
import sys
import tempfile
import uuid
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from .packaging import (
    PROJECT,
    RUNTIME_DIR,
    WIN64_COMPILER,
    BuildError,
    _version,
    add_entry,
    cached_compile,
    compiler_identity,
    fmi_headers,
    win64_compiler,
)
from .parameters import Parameter
from .variables import VarSpec

NATIVE = RUNTIME_DIR / "native"
# What both faces are compiled with: the shared logic, the state header, the per-step path a
# model's kernel plugs into (the model's sources, StandaloneRecipe.sources, bring the kernel).
COMMON_SOURCES = [NATIVE / name for name in (
    "standalone_core.c", "fmi_log.c", "state_blob.c", "native_step.c",
    "model.h", "standalone_core.h", "fmi_log.h", "state_blob.h", "native_step.h")]
# Each FMI version's face.
FACE_SOURCES = {
    2: [NATIVE / name for name in ("fmi2_model_face.c", "fmi2_log.c", "fmi2_log.h",
                                   "fmi2_states.h", "fmi2_calls.h")],
    3: [NATIVE / "fmi3_model_face.c"],
}
CONFIG_HEADER = "model_config.h"
FLAGS = ["-shared", "-O3", "-Wall", "-Wextra", "-Werror", "-ffp-contract=off", "-std=gnu11",
         "-DSMARTPLATE_STANDALONE"]


@dataclass(frozen=True, eq=False)  # (compared and hashed by identity: each is one platform)
class Target:
    """A platform the standalone binaries are built for: its folder under ``binaries/`` in each
    FMI version that names it, the flags of every translation unit (``objects``) and of the
    link (``link``, ``libs`` after the inputs), and zig's target triple where zig's C compiler
    (the ``ziglang`` package) cross-compiles it.
    """

    name: str
    folders: dict[int, str]
    suffix: str
    objects: tuple[str, ...]
    link: tuple[str, ...] = ()
    libs: tuple[str, ...] = ()
    zig: str | None = None

    def compiler(self) -> list[str] | None:
        """The compiler's command, or None where it is not installed (Linux: none is an
        error).
        """
        if self.zig is not None:
            if importlib.util.find_spec("ziglang") is None:
                return None
            return [sys.executable, "-m", "ziglang", "cc", "-target", self.zig]
        if self is WINDOWS:
            compiler = win64_compiler()
        else:
            compiler = os.environ.get("CC") or shutil.which("cc") or shutil.which("gcc")
        return [compiler] if compiler else None


# Only the FMI functions are exported.
LINUX = Target("Linux", {2: "linux64", 3: "x86_64-linux"}, ".so",
               ("-fPIC", "-fvisibility=hidden"), libs=("-lm",))
# A DLL that imports only KERNEL32 and msvcrt, reproducible (no time stamp, fixed image base).
WINDOWS = Target("Windows", {2: "win64", 3: "x86_64-windows"}, ".dll",
                 ("-D__USE_MINGW_ANSI_STDIO=1",),
                 ("-static-libgcc", "-s", "-Wl,--no-insert-timestamp,--disable-auto-image-base"))
# macOS, cross-compiled by zig (libSystem only; -fno-sanitize: zig's clang adds UBSan's runtime
# at -O0). FMI 2.0 names no folder for Apple silicon.
_MACOS_FLAGS = ("-fPIC", "-fvisibility=hidden", "-fno-sanitize=undefined")
MACOS_X86_64 = Target("macOS x86_64", {2: "darwin64", 3: "x86_64-darwin"}, ".dylib",
                      _MACOS_FLAGS, libs=("-lm",), zig="x86_64-macos")
MACOS_AARCH64 = Target("macOS arm64", {3: "aarch64-darwin"}, ".dylib", _MACOS_FLAGS,
                       libs=("-lm",), zig="aarch64-macos")
MACOS = (MACOS_X86_64, MACOS_AARCH64)
STANDALONE_TOOL = "standalone C model, no run-time dependency"

_KINDS = {"Real": "MV_REAL", "Integer": "MV_INTEGER", "Boolean": "MV_BOOLEAN"}
_CAUSALITIES = {"parameter": "MV_PARAMETER", "input": "MV_INPUT", "output": "MV_OUTPUT",
                "local": "MV_LOCAL"}


@dataclass(frozen=True)
class StandaloneRecipe:
    """What goes into one standalone FMU."""

    model_identifier: str
    python_fmu: Path  # the model's Python FMU: its model description is the standalone's
    sources: Sequence[Path]  # the model core's C files and headers
    variables: Sequence[VarSpec]  # in value-reference order, as the Python FMU declares them
    declarations: dict[str, Parameter]  # each parameter's declaration, by its base name
    model_config: str  # the model's own lines of model_config.h (its structure)
    summary: str
    # compiled -O3, the rest of the core -O0: the per-step kernels among ``sources`` and the
    # setup's O(n^3) parts (a residual-mode observer's Riccati equation on 200 states)
    optimized_sources: Sequence[Path] = ()


def _c_string(text: str) -> str:
    return '"' + text.replace("\\", "\\\\").replace('"', '\\"') + '"'


def _c_double(value: float) -> str:
    text = repr(float(value))
    return text if text not in ("inf", "-inf", "nan") else "0.0"


def base_name(name: str) -> str:
    """``zeta`` of ``zeta[2]``."""
    return name.split("[", 1)[0]


_ELEMENT = re.compile(r"(\w+)\[(\d+)\]")
# What names one element in a description (each rule's result reads for the whole array).
_ELEMENT_WORDS = ((re.compile(r"\bmode \(\d+, ?\d+\)"), "each mode"),
                  (re.compile(r"\b(patch|actuator|sensor|mode) \d+\b"), r"each \1"))


def array_description(description: str) -> str:
    """An element's description as its array's: "of patch 2" reads "of each patch"."""
    for pattern, replacement in _ELEMENT_WORDS:
        description = pattern.sub(replacement, description)
    return description


def fmi3_arrays(recipe: StandaloneRecipe) -> list[list[int]]:
    """The FMI 3.0 variables as groups of the table's value references: ``base[1]`` ..
    ``base[K]`` as one array variable where its elements differ in their start values only
    (and in the element their description names), every other variable alone. An array is
    named by its first element's value reference.
    """
    elements: dict[str, list[int]] = {}
    for vr, spec in enumerate(recipe.variables):
        match = _ELEMENT.fullmatch(spec.name)
        if match:
            elements.setdefault(match.group(1), []).append(vr)

    def same_but_start(vrs: list[int]) -> bool:
        specs = [recipe.variables[vr] for vr in vrs]
        indices = [int(_ELEMENT.fullmatch(s.name).group(2)) for s in specs]  # type: ignore[union-attr]

        def rest(spec: VarSpec) -> VarSpec:
            return dataclasses.replace(spec, name="", start=0,
                                       description=array_description(spec.description))

        return indices == list(range(1, len(specs) + 1)) \
            and all(rest(spec) == rest(specs[0]) for spec in specs)

    arrays = {vrs[0]: vrs for vrs in elements.values() if len(vrs) > 1 and same_but_start(vrs)}
    folded = {vr for vrs in arrays.values() for vr in vrs[1:]}
    return [arrays.get(vr, [vr]) for vr in range(len(recipe.variables)) if vr not in folded]


def variable_rows(recipe: StandaloneRecipe) -> list[str]:
    """The C initializers of the variable table, one per value reference."""
    rows = []
    for spec in recipe.variables:
        declaration = recipe.declarations.get(base_name(spec.name))
        bounds, low, high, items, allowed = [], 0.0, 0.0, 0, ""
        if spec.causality == "parameter" and declaration is not None:
            if declaration.ge is not None:
                bounds.append("MV_GE")
            if declaration.gt is not None:
                bounds.append("MV_GT")
            if declaration.le is not None:
                bounds.append("MV_LE")
            if declaration.lt is not None:
                bounds.append("MV_LT")
            low = declaration.low if declaration.low is not None else 0.0
            high = declaration.high if declaration.high is not None else 0.0
            items = len(declaration.items)
            allowed = declaration.allowed()
        start = float(spec.start)
        rows.append(f"    {{{_c_string(spec.name)}, {_KINDS[spec.kind]}, "
                    f"{_CAUSALITIES[spec.causality]}, {int(spec.variability == 'tunable')}, "
                    f"{_c_double(start)}, {' | '.join(bounds) or '0'}, {_c_double(low)}, "
                    f"{_c_double(high)}, {items}, {_c_string(allowed)}}},")
    return rows


def config_header(recipe: StandaloneRecipe) -> str:
    """model_config.h: the build's value references and structure, which the model core is
    compiled with (the same for both FMI versions: their cores share their objects).
    """
    first: dict[str, int] = {}
    for vr, spec in enumerate(recipe.variables):
        first.setdefault(base_name(spec.name), vr)
    lines = ["/* Generated by fmu_runtime/standalone.py for this build: do not edit. */",
             "#ifndef SMARTPLATE_MODEL_CONFIG_H", "#define SMARTPLATE_MODEL_CONFIG_H", "",
             '#include "model.h"', "",
             f"#define MODEL_N_VARIABLES {len(recipe.variables)}", ""]
    for name, vr in first.items():
        if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
            raise BuildError(f"variable {name!r} has no C name")
        lines.append(f"#define VR_{name} {vr}")
    lines += ["", recipe.model_config.rstrip(), "", "#endif", ""]
    return "\n".join(lines)


IDENTITY_SOURCE = "model_identity.c"


def identity_source(recipe: StandaloneRecipe, guid: str, fmi_version: int = 2) -> str:
    """model_identity.c: the model contract's identity (model.h): its identifier, GUID and
    variable table, with each parameter's declared range, and what each value reference of the
    FMI version's description stands for (FMI 3.0: arrays, ``fmi3_arrays``).
    """
    groups = fmi3_arrays(recipe) if fmi_version == 3 else [
        [vr] for vr in range(len(recipe.variables))]
    extent, first, flat = [0] * len(recipe.variables), [0] * len(recipe.variables), []
    for group in groups:
        extent[group[0]], first[group[0]] = len(group), len(flat)
        flat += group
    return "\n".join([
        "/* Generated by fmu_runtime/standalone.py for this build: do not edit. */",
        '#include "model_config.h"', "",
        "static const ModelVariable MODEL_VARIABLES[MODEL_N_VARIABLES] = {",
        *variable_rows(recipe), "};", "",
        "const char *model_identifier(void) { return "
        f"{_c_string(recipe.model_identifier)}; }}",
        f"const char *model_guid(void) {{ return {_c_string('{' + guid + '}')}; }}", "",
        "const ModelVariable *model_variables(size_t *count) {",
        "    *count = MODEL_N_VARIABLES;", "    return MODEL_VARIABLES;", "}", "",
        "/* each reference's elements of the table (0: a reference the description does not",
        " * declare, an array's later element) */",
        "static const int EXTENT[MODEL_N_VARIABLES] = {" + ", ".join(map(str, extent)) + "};",
        "static const int FIRST[MODEL_N_VARIABLES] = {" + ", ".join(map(str, first)) + "};",
        "static const int ELEMENTS[] = {" + ", ".join(map(str, flat)) + "};", "",
        "int model_elements(unsigned int vr, const int **elements) {",
        "    if (vr >= MODEL_N_VARIABLES) return 0;", "    *elements = ELEMENTS + FIRST[vr];",
        "    return EXTENT[vr];", "}", ""])


def sources(recipe: StandaloneRecipe, fmi_version: int) -> list[Path]:
    """Everything the binary of ``fmi_version`` is compiled from (the generated model_config.h
    and model_identity.c aside).
    """
    return [*FACE_SOURCES[fmi_version], *COMMON_SOURCES, *recipe.sources]


def standalone_guid(recipe: StandaloneRecipe, fmi_version: int = 2) -> str:
    """A GUID (FMI 3.0: instantiation token) that changes exactly when the sources, the
    variables or the structure change.
    """
    digest = hashlib.sha256(f"standalone FMI {fmi_version}".encode())
    for path in sources(recipe, fmi_version):
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    digest.update(config_header(recipe).encode())
    digest.update(identity_source(recipe, "", fmi_version).encode())
    return str(uuid.uuid5(uuid.NAMESPACE_URL, digest.hexdigest()))


def _all_sources(recipe: StandaloneRecipe, fmi_version: int, folder: Path, guid: str
                 ) -> list[str]:
    """The sources, model_config.h and model_identity.c copied into ``folder``; the C files'
    names.
    """
    for path in sources(recipe, fmi_version):
        shutil.copy2(path, folder / path.name)
    (folder / CONFIG_HEADER).write_text(config_header(recipe))
    (folder / IDENTITY_SOURCE).write_text(identity_source(recipe, guid, fmi_version))
    return [p.name for p in sources(recipe, fmi_version) if p.suffix == ".c"] + [IDENTITY_SOURCE]


def compile_command(compiler: Sequence[str], c_files: Sequence[str], output: str, headers: str,
                    target: Target, optimize: str = "-O3") -> list[str]:
    """The command that compiles a standalone binary in its sources' folder."""
    flags = [optimize if f == "-O3" else f for f in FLAGS]
    return [*compiler, *flags, *target.objects, *target.link, "-I.", f"-I{headers}", *c_files,
            "-o", output, *target.libs]


def _run(cmd: list[str], folder: Path, what: str) -> None:
    result = subprocess.run(cmd, cwd=folder, capture_output=True, text=True)
    if result.returncode != 0:
        raise BuildError(f"compiling {what} failed:\n{' '.join(cmd)}\n{result.stderr}")


@functools.cache
def _face_objects(compiler: tuple[str, ...], headers: str, fmi_version: int, target: Target,
                  sources_digest: str) -> tuple[tuple[str, bytes], ...]:
    """The object files of a face and the shared code, which no model's configuration enters:
    compiled once per process for the same compiler and sources, and linked into every
    standalone FMU of that FMI version and platform.
    """
    del sources_digest  # (part of the cache key only)
    with tempfile.TemporaryDirectory(prefix="standalone_objects_") as tmp:
        folder = Path(tmp)
        shared = [*FACE_SOURCES[fmi_version], *COMMON_SOURCES]
        for path in shared:
            shutil.copy2(path, folder / path.name)
        c_files = [p.name for p in shared if p.suffix == ".c"]
        flags = [f for f in FLAGS if f != "-shared"]
        for c_file in c_files:  # (one per command: zig's cc compiles only the first of several)
            _run([*compiler, *flags, *target.objects, "-I.", f"-I{headers}", "-c", c_file],
                 folder, f"the standalone FMI {fmi_version}.0 face ({target.name})")
        return tuple((Path(c).with_suffix(".o").name, (folder / Path(c).with_suffix(".o")
                                                       ).read_bytes()) for c in c_files)


def compile_binary(recipe: StandaloneRecipe, fmi_version: int, guid: str, target: Target
                   ) -> bytes | None:
    """The binary for ``target`` of the FMI ``fmi_version`` face (None where its compiler is
    not installed): the model's core compiled with this build's model_config.h, linked with the
    face's objects (``_face_objects``).
    """
    compiler = target.compiler()
    if compiler is None:
        if target is not LINUX:
            return None
        raise BuildError("no C compiler found (install gcc or set CC): it builds the "
                         "standalone FMUs")
    headers = str(fmi_headers())
    digest = hashlib.sha256(b"".join(
        p.read_bytes() for p in [*FACE_SOURCES[fmi_version], *COMMON_SOURCES]))
    objects = _face_objects(tuple(compiler), headers, fmi_version, target, digest.hexdigest())
    # -O0 for the model's setup, -O3 for its per-step kernels and dense linear algebra (as for
    # the face objects): the setup compiles in a sixth of the time, and without -ffast-math the
    # numbers are the same
    flags = ["-O0" if f == "-O3" else f for f in FLAGS if f != "-shared"]
    fast = {path.name for path in recipe.optimized_sources}
    with tempfile.TemporaryDirectory(prefix="standalone_") as tmp:
        folder = Path(tmp)
        _all_sources(recipe, fmi_version, folder, guid)
        for name, data in objects:
            (folder / name).write_bytes(data)
        core = [p.name for p in recipe.sources if p.suffix == ".c"] + [IDENTITY_SOURCE]
        compile_object = [*compiler, *flags, *target.objects, "-I.", f"-I{headers}"]
        compile_kernel = ["-O3" if f == "-O0" else f for f in compile_object]
        output = recipe.model_identifier + target.suffix
        cmd = compile_command(compiler, [*(Path(c).with_suffix(".o").name for c in core),
                                         *(name for name, _ in objects)], output, headers,
                              target, optimize="-O0")
        # The same inputs give the same bytes (the flags make the DLL reproducible): a folder
        # built again in this process reuses its binaries, another process through the
        # compile cache.
        inputs = hashlib.sha256(repr((compile_object, sorted(fast), cmd)).encode())
        for path in sorted(folder.iterdir()):
            inputs.update(path.name.encode() + b"\0" + path.read_bytes())
        key = inputs.hexdigest()

        def link() -> bytes:
            for c_file in core:
                command = compile_kernel if c_file in fast else compile_object
                (folder / Path(c_file).with_suffix(".o")).write_bytes(
                    _core_object(command, c_file, folder, recipe.model_identifier))
            _run(cmd, folder, f"the standalone {recipe.model_identifier} ({target.name})")
            return (folder / output).read_bytes()

        if key not in _BINARIES:
            identity = [compiler_identity(compiler[0]),
                        _version("ziglang") if target.zig else ""]
            _BINARIES[key] = cached_compile("standalone", (key, *identity), link)
        return _BINARIES[key]


def _core_object(command: list[str], c_file: str, folder: Path, what: str) -> bytes:
    """The object file of the translation unit ``c_file`` in ``folder``, compiled with
    ``command``: once per process for the same command and preprocessed text. The FMI 2.0 and
    3.0 binaries of a model share its core's objects, and the laws share those their
    configuration does not enter (the dense algebra, the plate's setup of one structure).
    """
    preprocessed = subprocess.run([*command, "-E", "-P", c_file], cwd=folder,
                                  capture_output=True)
    if preprocessed.returncode != 0:
        raise BuildError(f"compiling the standalone {what} failed:\n"
                         f"{preprocessed.stderr.decode(errors='replace')}")
    key = hashlib.sha256(repr(command).encode() + b"\0" + preprocessed.stdout).hexdigest()
    if key not in _OBJECTS:
        _run([*command, "-c", c_file], folder, f"the standalone {what}")
        _OBJECTS[key] = (folder / Path(c_file).with_suffix(".o")).read_bytes()
    return _OBJECTS[key]


_OBJECTS: dict[str, bytes] = {}
"""The model cores' object files compiled in this process, by their command and preprocessed
text."""
_BINARIES: dict[str, bytes] = {}
"""The binaries built in this process, by their commands and input files."""


def standalone_description(xml_text: bytes, guid: str, summary: str) -> bytes:
    """The Python FMU's model description as the standalone FMU's: its GUID and tool."""
    root = ET.fromstring(xml_text)
    root.set("guid", "{" + guid + "}")
    root.set("generationTool", f"{PROJECT} {_version(PROJECT)} ({STANDALONE_TOOL})")
    root.set("description", summary)
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


FMI3_TYPES = {"Real": "Float64", "Integer": "Int32", "Enumeration": "Enumeration",
              "Boolean": "Boolean"}
"""The FMI 3.0 variable element of each FMI 2.0 type (an FMI 3.0 Enumeration is an Int64)."""


def fmi3_description(xml_text: bytes, token: str, recipe: StandaloneRecipe) -> bytes:
    """The FMI 3.0 model description of the Python FMU's (FMI 2.0) ``xml_text``: the same
    variables, the per-mode and per-patch ones as arrays (``fmi3_arrays``: named by their
    first element's value reference), with their units, quantities, enumerations, bounds and
    starts, the independent variable ``time`` after them, ``token`` as instantiation token.
    """
    old = ET.fromstring(xml_text)
    root = ET.Element("fmiModelDescription", {
        "fmiVersion": "3.0", "modelName": old.get("modelName", recipe.model_identifier),
        "instantiationToken": "{" + token + "}", "description": recipe.summary,
        **{key: old.get(key, "") for key in ("author", "version", "copyright", "license")},
        "generationTool": f"{PROJECT} {_version(PROJECT)} ({STANDALONE_TOOL})",
        "generationDateAndTime": old.get("generationDateAndTime", ""),
        "variableNamingConvention": "structured"})
    ET.SubElement(root, "CoSimulation", {
        "modelIdentifier": recipe.model_identifier,
        "canHandleVariableCommunicationStepSize": "true",
        "canBeInstantiatedOnlyOncePerProcess": "false", "canGetAndSetFMUState": "true",
        "canSerializeFMUState": "true", "providesDirectionalDerivatives": "false",
        "providesAdjointDerivatives": "false", "hasEventMode": "false",
        "providesIntermediateUpdate": "false", "canReturnEarlyAfterIntermediateUpdate": "false",
        "providesEvaluateDiscreteStates": "false"})
    units = old.find("UnitDefinitions")
    if units is not None:
        root.append(units)
    types = old.find("TypeDefinitions")
    if types is not None:
        new_types = ET.SubElement(root, "TypeDefinitions")
        for simple in types.findall("SimpleType"):
            real, enumeration = simple.find("Real"), simple.find("Enumeration")
            if real is not None:
                ET.SubElement(new_types, "Float64Type", {"name": simple.get("name", ""),
                                                          **real.attrib})
            elif enumeration is not None:
                node = ET.SubElement(new_types, "EnumerationType",
                                     {"name": simple.get("name", "")})
                for item in enumeration.findall("Item"):
                    ET.SubElement(node, "Item", item.attrib)
    experiment = old.find("DefaultExperiment")
    if experiment is not None:
        root.append(experiment)
    variables = ET.SubElement(root, "ModelVariables")
    ET.SubElement(variables, "Float64", {
        "name": "time", "valueReference": str(len(recipe.variables)),
        "causality": "independent", "variability": "continuous",
        "description": "simulation time"})
    outputs = []
    scalars = {int(sv.get("valueReference", "-1")): sv for sv in old.iter("ScalarVariable")}
    for group in fmi3_arrays(recipe):
        sv = scalars[group[0]]
        typed = sv[0]
        attributes = {key: sv.get(key) for key in ("name", "valueReference", "description",
                                                   "causality", "variability", "initial")
                      if sv.get(key) is not None}
        attributes.update(typed.attrib)
        if len(group) > 1:  # an array: its elements' starts, its dimension
            attributes["name"] = base_name(attributes["name"])
            attributes["description"] = array_description(attributes.get("description", ""))
            if "start" in attributes:
                attributes["start"] = " ".join(scalars[vr][0].get("start", "") for vr in group)
        node = ET.SubElement(variables, FMI3_TYPES[typed.tag], attributes)
        if len(group) > 1:
            ET.SubElement(node, "Dimension", {"start": str(len(group))})
        if sv.get("causality") == "output":
            outputs.append(sv.get("valueReference", ""))
    structure = ET.SubElement(root, "ModelStructure")
    for vr in outputs:  # functions of the state only: no direct feedthrough
        ET.SubElement(structure, "Output", {"valueReference": vr, "dependencies": ""})
    for vr in outputs:
        ET.SubElement(structure, "InitialUnknown", {"valueReference": vr})
    ET.indent(root, space="  ")
    return ET.tostring(root, encoding="UTF-8", xml_declaration=True)


def _check_variables(xml_text: bytes, recipe: StandaloneRecipe) -> None:
    """The model description declares the recipe's variables, in value-reference order."""
    root = ET.fromstring(xml_text)
    declared = [(sv.get("name"), int(sv.get("valueReference", "-1")))
                for sv in root.iter("ScalarVariable")]
    expected = [(spec.name, vr) for vr, spec in enumerate(recipe.variables)]
    if declared != expected:
        raise BuildError(f"{recipe.python_fmu} declares other variables than the standalone "
                         f"{recipe.model_identifier} is compiled with (rebuild the Python FMUs)")


def build_note(recipe: StandaloneRecipe, fmi_version: int, built: Sequence[Target]) -> str:
    """sources/BUILD.txt: how to compile the binary on another platform."""
    c_files = [p.name for p in sources(recipe, fmi_version) if p.suffix == ".c"]
    c_files.append(IDENTITY_SOURCE)
    ident = recipe.model_identifier
    headers = f"<FMI {fmi_version}.0 headers>"
    how = {LINUX: ("Linux", ["cc"]),
           WINDOWS: ("Windows, cross-compiled with MinGW-w64", [WIN64_COMPILER])}
    for target in MACOS:
        how[target] = (f"{target.name}, cross-compiled with zig's C compiler (pip install "
                       "ziglang)", ["python", "-m", "ziglang", "cc", "-target", str(target.zig)])
    shown = [t for t in (LINUX, WINDOWS, *built) if fmi_version in t.folders]
    lines = []
    for target in dict.fromkeys(shown):
        title, compiler = how[target]
        command = compile_command(compiler, c_files, f"{ident}{target.suffix}", headers, target)
        lines.append(f"{title} (binaries/{target.folders[fmi_version]}/{ident}{target.suffix}):"
                     f"\n  {' '.join(command)}\n")
    return f"""The standalone {ident} (FMI {fmi_version}.0 Co-Simulation): the model's C core behind
the FMI {fmi_version}.0 face, with no run-time dependency beyond the C library and libm.
{CONFIG_HEADER} and {IDENTITY_SOURCE} are this build's (the structure and value references; the
identifier, the GUID and the variable table); the model description names the same GUID.
From this folder, with the standard FMI {fmi_version}.0 headers:

""" + "\n".join(lines)


def documentation(recipe: StandaloneRecipe, fmi_version: int, built: Sequence[Target]) -> str:
    platforms = " and ".join(t.folders[fmi_version] for t in built)
    untested = [t.folders[fmi_version] for t in built if t.zig is not None]
    never_run = (f" The {' and '.join(untested)} binaries are cross-compiled and have never "
                 "run." if untested else "")
    return f"""<!DOCTYPE html>
<html><head><meta charset="utf-8"><title>{recipe.model_identifier} (standalone)</title></head>
<body>
<h1>{recipe.model_identifier}: standalone FMI {fmi_version}.0 Co-Simulation FMU</h1>
<p>{recipe.summary}</p>
<p>The model runs in C: no Python, no other library than the C library and libm, no
resources. Binaries: {platforms}.{never_run} Its variables, value references, units and bounds
are those of the project's Python-based FMU of the same model, and its results equal that FMU's
to 1e-12 (the project's tests). The sources and the command that compiles them are in
<code>sources/</code>.</p>
</body></html>
"""


def build_targets(fmi_version: int, macos: bool = False) -> list[Target]:
    """The platforms a standalone FMU of ``fmi_version`` is built for: Linux, Windows (where
    MinGW-w64 is installed), with ``macos`` the macOS ones the version names (zig's C compiler
    required).
    """
    if macos and importlib.util.find_spec("ziglang") is None:
        raise BuildError("macOS binaries need zig's C compiler: pip install ziglang (the "
                         "project's 'macos' extra)")
    return [t for t in (LINUX, WINDOWS, *(MACOS if macos else ())) if fmi_version in t.folders]


def build_standalone(recipe: StandaloneRecipe, out_dir: Path, fmi_version: int = 2,
                     macos: bool = False) -> Path:
    """Build, package and validate one standalone FMU of FMI ``fmi_version`` (2 or 3), with
    ``macos`` also its macOS binaries (``build_targets``); returns its path in ``out_dir``.
    """
    from fmpy.validation import validate_fmu

    guid = standalone_guid(recipe, fmi_version)
    with zipfile.ZipFile(recipe.python_fmu) as python_fmu:
        xml_text = python_fmu.read("modelDescription.xml")
        icon = python_fmu.read("model.png") if "model.png" in python_fmu.namelist() else None
    _check_variables(xml_text, recipe)
    description = (standalone_description(xml_text, guid, recipe.summary) if fmi_version == 2
                   else fmi3_description(xml_text, guid, recipe))
    binaries = {target: compile_binary(recipe, fmi_version, guid, target)
                for target in build_targets(fmi_version, macos)}
    built = [target for target, binary in binaries.items() if binary is not None]
    ident = recipe.model_identifier
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / f"{ident}.fmu"
    with tempfile.TemporaryDirectory(prefix=f"standalone_{ident}_") as tmp:
        staged = Path(tmp) / f"{ident}.fmu"
        with zipfile.ZipFile(staged, "w", zipfile.ZIP_DEFLATED) as fmu:
            add_entry(fmu, "modelDescription.xml", description)
            for platform in built:
                add_entry(fmu, f"binaries/{platform.folders[fmi_version]}/{ident}"
                               f"{platform.suffix}", binaries[platform], executable=True)
            for path in sources(recipe, fmi_version):
                add_entry(fmu, f"sources/{path.name}", path.read_bytes())
            add_entry(fmu, f"sources/{CONFIG_HEADER}", config_header(recipe))
            add_entry(fmu, f"sources/{IDENTITY_SOURCE}",
                      identity_source(recipe, guid, fmi_version))
            add_entry(fmu, "sources/BUILD.txt", build_note(recipe, fmi_version, built))
            add_entry(fmu, "documentation/index.html", documentation(recipe, fmi_version, built))
            if icon is not None:
                add_entry(fmu, "model.png", icon)
        problems = validate_fmu(str(staged))
        if problems:
            raise BuildError(f"fmpy validate found problems in the standalone {ident}:\n"
                             + "\n".join(f"  {p}" for p in problems))
        tmp_target = out_dir / f".{ident}.fmu.tmp"
        shutil.copy2(staged, tmp_target)
        os.replace(tmp_target, target)
    return target
