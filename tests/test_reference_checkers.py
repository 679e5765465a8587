"""The FMUs in the two outside checkers of the FMI community, where they are installed: the FMU
Compliance Checker runs every FMI 2.0 FMU (the standalone ones and the Python ones), the
Reference FMUs' fmusim every FMU, FMI 3.0 and 2.0 (with the defaults and with randomised
plates). Each tool drives the FMU's inputs from a CSV file with a sample at every
communication point; it must report nothing, and record what fmpy records for the Python FMU
(the numpy reference) with the same inputs, to 1e-12 of each output's range.

Neither tool is on the package registries this project installs from, so a machine without
them (CI's) skips these tests. Point SMARTPLATE_FMU_CHECKER at the checker's executable
(``fmuCheck.linux64``) and SMARTPLATE_FMUSIM at ``fmusim``, or put them on PATH; with
SMARTPLATE_FMU_CHECKER_WIN64 naming the checker built for Windows (``fmuCheck.win64.exe``),
the standalone FMUs' win64 DLLs are checked too, under wine.
"""

from __future__ import annotations

import csv
import os
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.build import FMI3_FOLDER, STANDALONE_LAWS
from cosim.fmi import FmuInstance
from fmu_controller import CONTROLLERS

from helpers.c_hosts import wine_launcher
from helpers.standalone import assert_equal, outputs_of, random_parameters

# One xdist worker runs the standalone tests (--dist loadgroup): it builds the FMUs once.
pytestmark = pytest.mark.xdist_group("standalone")

CHECKER = os.environ.get("SMARTPLATE_FMU_CHECKER") or shutil.which("fmuCheck.linux64")
# The checker built for Windows (fmuCheck.win64.exe, cross-compiled with MinGW-w64): it runs
# the standalone FMUs' win64 DLLs under wine.
CHECKER_WIN64 = os.environ.get("SMARTPLATE_FMU_CHECKER_WIN64")
FMUSIM = os.environ.get("SMARTPLATE_FMUSIM") or shutil.which("fmusim")
needs_fmusim = pytest.mark.skipif(
    not FMUSIM, reason="the Reference FMUs' fmusim is not installed (SMARTPLATE_FMUSIM)")

IDENTIFIERS = ["Plate", *(CONTROLLERS[law].model_identifier for law in sorted(STANDALONE_LAWS))]
H, STEPS = 1e-4, 500  # the FMUs' default step; 50 ms
GRID = np.arange(STEPS + 1) * H
# Inputs well inside the paper's range: actuator voltages, the load, the sensor voltages a
# controller sees near the paper's amplitudes (V, N, V).
AMPLITUDES = {"v_act": 50.0, "f_ext": 20.0, "v_sens": 0.05}


def input_names(fmu: Path) -> list[str]:
    """The FMI 2.0 FMU's inputs, as scalars (``v_act[1]``, ...), in its description's order."""
    md = read_model_description(str(fmu))
    return [v.name for v in md.modelVariables if v.causality == "input"]


def base(name: str) -> str:
    return name.partition("[")[0]


def drive(names: list[str]) -> np.ndarray:
    """Each input a sine of its own frequency (40-290 Hz, about the plate's first modes) and
    phase, sampled at every communication point: (STEPS + 1, inputs)."""
    return np.column_stack([
        AMPLITUDES[base(name)] * np.sin(2 * np.pi * (40.0 + 25.0 * j) * GRID + 0.3 + 0.7 * j)
        for j, name in enumerate(names)])


def write_inputs(path: Path, names: list[str], values: np.ndarray, arrays: bool) -> None:
    """The tools' CSV input: a time column, then a column per variable; FMI 3.0 arrays (for
    fmusim) as one column of space-separated elements."""
    columns = list(dict.fromkeys(base(n) for n in names)) if arrays else names
    with path.open("w", newline="") as file:
        writer = csv.writer(file, quoting=csv.QUOTE_NONNUMERIC)
        writer.writerow(["time", *columns])
        for t, row in zip(GRID, values, strict=True):
            fields: list[object] = [float(t)]
            for column in columns:
                elements = [repr(float(x)) for n, x in zip(names, row, strict=True)
                            if (base(n) if arrays else n) == column]
                fields.append(" ".join(elements) if arrays else float(elements[0]))
            writer.writerow(fields)


def read_outputs(path: Path) -> tuple[list[str], np.ndarray, np.ndarray]:
    """A tool's CSV result: column names, times, and values (array elements flattened)."""
    with path.open(newline="") as file:
        rows = list(csv.reader(file))
    header, body = rows[0], rows[1:]
    times = np.array([float(row[0]) for row in body])
    values = np.array([[float(x) for field in row[1:] for x in field.split()] for row in body])
    return header[1:], times, values


def fmpy_reference(python_fmu: Path, names: list[str], values: np.ndarray,
                   times: np.ndarray, parameters: dict | None = None) -> np.ndarray:
    """The Python FMU through fmpy, inputs set before each step as the tools set them, stepped
    between the communication points the tool recorded (which it sums step by step)."""
    with FmuInstance(python_fmu) as fmu:
        starts = dict(zip(names, map(float, values[0]), strict=True))
        fmu.initialize(parameters={**(parameters or {}), **starts})
        refs = [fmu.vr(n) for n in names]
        rows = [outputs_of(fmu)]
        for k in range(STEPS):
            fmu.set_reals(refs, list(values[k]))
            fmu.do_step(float(times[k]), float(times[k + 1] - times[k]))
            rows.append(outputs_of(fmu))
    return np.array(rows)


def declared_random_parameters(python_fmu: Path, seed: int) -> dict:
    """A randomised plate (helpers.standalone), as far as the FMU declares it: the plate's own
    parameters, or a controller's design model of it."""
    declared = {v.name: v for v in read_model_description(str(python_fmu)).modelVariables}
    chosen = random_parameters(np.random.default_rng(300 + seed))
    chosen = {name: value for name, value in chosen.items() if name in declared}
    # FMI 3.0 sets an array whole: the elements not chosen keep their start values.
    arrays = {base(name) for name in chosen if "[" in name}
    siblings = {name: float(v.start) for name, v in declared.items()
                if "[" in name and base(name) in arrays and name not in chosen}
    return {**siblings, **chosen}


def start_value_arguments(parameters: dict, arrays: bool) -> list[str]:
    """fmusim's --start-value pairs: FMI 2.0 scalars, or an FMI 3.0 array whole, its elements
    space-separated."""
    def element(name: str) -> int:
        return int(name.partition("[")[2].rstrip("]") or 0)

    variables: dict[str, list[str]] = {}
    for name, value in sorted(parameters.items(), key=lambda item: element(item[0])):
        text = ("true" if value else "false") if isinstance(value, bool) else \
            str(value) if isinstance(value, int) else repr(float(value))
        variables.setdefault(base(name) if arrays else name, []).append(text)
    return [part for name, texts in variables.items()
            for part in ("--start-value", name, " ".join(texts))]


def run(command: list[str], env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(command, capture_output=True, text=True, timeout=600, check=False,
                          env=env)


def checker_command(kind: str, folder: Path) -> tuple[list[str], dict[str, str] | None]:
    """The checker for ``kind`` (the Linux one, or the Windows one under wine) and its
    environment."""
    if kind != "win64":
        return [str(CHECKER)], None
    env = {"PATH": "/usr/bin:/bin", "HOME": str(folder), "WINEDEBUG": "-all",
           "WINEPREFIX": str(folder / "wine")}
    return [str(wine_launcher()), str(CHECKER_WIN64)], env


# (skipped by marks, so that no FMU is built for a tool that is not there)
needs_checker = pytest.mark.skipif(
    not CHECKER, reason="the FMU Compliance Checker is not installed (SMARTPLATE_FMU_CHECKER)")
needs_checker_win64 = pytest.mark.skipif(
    not (CHECKER_WIN64 and wine_launcher()),
    reason="the FMU Compliance Checker for Windows is not installed "
           "(SMARTPLATE_FMU_CHECKER_WIN64), or wine is absent")


@pytest.mark.parametrize("kind", [pytest.param("standalone", marks=needs_checker),
                                  pytest.param("python", marks=needs_checker),
                                  pytest.param("win64", marks=needs_checker_win64)])
@pytest.mark.parametrize("identifier", IDENTIFIERS)
def test_the_compliance_checker_reports_nothing_and_records_what_fmpy_does(
        fmu_dir: Path, standalone_dir: Path, tmp_path: Path, identifier: str, kind: str) -> None:
    """The FMI 2.0 FMUs: standalone and Python on Linux, and the standalone ones' win64 DLLs
    in the checker built for Windows, under wine."""
    command, env = checker_command(kind, tmp_path)
    python_fmu = fmu_dir / f"{identifier}.fmu"
    fmu = python_fmu if kind == "python" else standalone_dir / f"{identifier}.fmu"
    names = input_names(python_fmu)
    values = drive(names)
    write_inputs(tmp_path / "inputs.csv", names, values, arrays=False)
    unpack = tmp_path / "unpacked"
    unpack.mkdir()
    result = run([*command, "-l", "3", "-h", repr(H), "-s", repr(float(GRID[-1])), "-n", "0",
                  "-i", str(tmp_path / "inputs.csv"), "-o", str(tmp_path / "result.csv"),
                  "-e", str(tmp_path / "check.log"), "-t", str(unpack), str(fmu)], env)
    assert result.returncode == 0, result.stdout + result.stderr
    log = (tmp_path / "check.log").read_text()
    assert re.search(r"FMU reported:\s+0 warning\(s\) and error\(s\)", log), log
    assert re.search(r"Checker reported:\s+0 Warning\(s\)\s+0 Error\(s\)", log), log

    columns, times, recorded = read_outputs(tmp_path / "result.csv")
    reference = fmpy_reference(python_fmu, names, values, times)
    assert columns == [v.name for v in read_model_description(str(python_fmu)).modelVariables
                       if v.causality == "output"]
    np.testing.assert_allclose(times, GRID, rtol=0, atol=1e-9 * H)
    assert_equal(reference, recorded)


FMUSIM_CASES = [("fmi3", None), ("fmi3", 0), ("fmi3", 1), ("fmi2-standalone", None),
                ("fmi2-standalone", 0), ("fmi2-python", None), ("fmi2-python", 0)]


@needs_fmusim
@pytest.mark.parametrize(("kind", "seed"), FMUSIM_CASES,
                         ids=[f"{k}-{'defaults' if s is None else f'random-plate-{s}'}"
                              for k, s in FMUSIM_CASES])
@pytest.mark.parametrize("identifier", IDENTIFIERS)
def test_fmusim_runs_every_fmu_and_records_what_fmpy_does(
        fmu_dir: Path, standalone_dir: Path, tmp_path: Path, identifier: str, kind: str,
        seed: int | None) -> None:
    """Every FMI 3.0 FMU, and the FMI 2.0 ones (standalone and Python), with the defaults
    and with a randomised plate set by fmusim's --start-value (a controller's design model of
    it, as far as the controller declares it)."""
    python_fmu = fmu_dir / f"{identifier}.fmu"
    folder = {"fmi3": standalone_dir.parent / FMI3_FOLDER, "fmi2-standalone": standalone_dir,
              "fmi2-python": fmu_dir}[kind]
    fmu = folder / f"{identifier}.fmu"
    arrays = kind == "fmi3"
    parameters = {} if seed is None else declared_random_parameters(python_fmu, seed)
    names = input_names(python_fmu)
    values = drive(names)
    write_inputs(tmp_path / "inputs.csv", names, values, arrays=arrays)
    result = run([str(FMUSIM), "--interface-type", "cs", "--stop-time", repr(float(GRID[-1])),
                  "--output-interval", repr(H), "--logging-on", "--log-level", "warning",
                  *start_value_arguments(parameters, arrays),
                  "--input-file", str(tmp_path / "inputs.csv"),
                  "--output-file", str(tmp_path / "result.csv"), str(fmu)])
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout + result.stderr == ""  # (no warning and no error, logged or printed)

    columns, times, recorded = read_outputs(tmp_path / "result.csv")
    reference = fmpy_reference(python_fmu, names, values, times, parameters)
    outputs = [v.name for v in read_model_description(str(fmu)).modelVariables
               if v.causality == "output"]
    assert columns == outputs
    np.testing.assert_allclose(times, GRID, rtol=0, atol=1e-9 * H)
    assert_equal(reference, recorded)
