"""The plain C hosts of tests/c_host, compiled for Linux or, with MinGW-w64, for Windows."""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fmpy import read_model_description

from fmu_runtime.packaging import fmi_headers, win64_compiler

SOURCES = Path(__file__).resolve().parent.parent / "c_host"


def wine_launcher() -> str | None:
    """Debian's 64-bit wine loader (package wine64), or None."""
    for candidate in (shutil.which("wine64"), "/usr/lib/wine/wine64", shutil.which("wine")):
        if candidate and os.access(candidate, os.X_OK):
            return candidate
    return None


def compile_c_host(name: str, folder: Path, windows: bool = False) -> Path:
    """tests/c_host/<name>.c built into ``folder`` (skips the test without a C compiler)."""
    compiler = win64_compiler() if windows else (shutil.which("cc") or shutil.which("gcc"))
    if compiler is None:
        pytest.skip("no C compiler" + (" for Windows (MinGW-w64)" if windows else ""))
    exe = folder / (f"{name}.exe" if windows else name)
    flags = ["-D__USE_MINGW_ANSI_STDIO=1"] if windows else []
    libs = [] if windows else ["-ldl"]
    subprocess.run([compiler, "-O2", *flags, f"-I{fmi_headers()}", str(SOURCES / f"{name}.c"),
                    "-o", str(exe), *libs], check=True)
    return exe


def closed_loop_arguments(plate_fmu: Path, ctrl_fmu: Path, folder: Path, step: float,
                          steps: int, recorded: list[str]
                          ) -> tuple[list[str], dict[str, dict[str, int]]]:
    """The arguments of tests/c_host/fmi2_closed_loop.c for a plate and a controller FMU of 2
    patches, each unpacked into ``folder``, recording the plate's variables ``recorded``; and
    each FMU's value references by name ("plate", "ctrl"), for the settings that follow."""
    arguments, refs = [], {}
    for key, fmu in (("plate", plate_fmu), ("ctrl", ctrl_fmu)):
        with zipfile.ZipFile(fmu) as archive:
            archive.extractall(folder / key)
        md = read_model_description(str(fmu))
        refs[key] = {v.name: v.valueReference for v in md.modelVariables}
        arguments += [str(folder / key), md.coSimulation.modelIdentifier, md.guid]

    def vrs(key: str, base: str) -> str:
        return ",".join(str(refs[key][f"{base}[{k}]"]) for k in (1, 2))

    arguments += [repr(step), str(steps), "2", vrs("plate", "v_sens"), vrs("ctrl", "v_sens"),
                  vrs("ctrl", "v_act"), vrs("plate", "v_act"),
                  ",".join(str(refs["plate"][name]) for name in recorded)]
    return arguments, refs


def host_arguments(md: Any, outputs: list[str], settings: dict[str, float]
                   ) -> tuple[str, list[str], list[int]]:
    """The plain hosts' (fmi2_host.c, fmi3_host.c) output references and vr=value settings for
    variables and array elements named as the FMI 2.0 FMUs name them (``base[k]``), and each
    requested output's column in the host's table (after the time). An FMI 3.0 array is read
    whole (vr:count) and set whole (its other elements at their start values)."""
    variables = {v.name: v for v in md.modelVariables}

    def located(name: str) -> tuple[Any, int | None]:
        if name in variables:
            return variables[name], None
        base, _, index = name.partition("[")
        return variables[base], int(index.rstrip("]")) - 1

    items, columns, placed, width = [], [], {}, 0
    for name in outputs:
        variable, index = located(name)
        if variable.name not in placed:
            size = int(np.prod(variable.shape)) if variable.shape else 1
            placed[variable.name] = width
            items.append(f"{variable.valueReference}:{size}" if variable.shape
                         else str(variable.valueReference))
            width += size
        columns.append(placed[variable.name] + (index or 0))
    given: dict[str, tuple[Any, list[float]]] = {}
    for name, value in settings.items():
        variable, index = located(name)
        if index is None:
            given[variable.name] = (variable, [value])
            continue
        array = given.get(variable.name,
                          (variable, [float(s) for s in str(variable.start).split()]))[1]
        array[index] = value
        given[variable.name] = (variable, array)
    arguments = [f"{variable.valueReference}=" + ",".join(repr(float(v)) for v in values)
                 for variable, values in given.values()]
    return ",".join(items), arguments, columns
