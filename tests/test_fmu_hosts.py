"""The same Plate.fmu in independent FMI hosts: libcosim (C++, FMI Library) and a plain C host."""

from __future__ import annotations

import os
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.fmi import FmuInstance

from helpers.fmpy_cli import FMPY, assert_simulate_gives_the_pure_plate

HERE = Path(__file__).parent
OUTPUTS = ["q[1]", "q[2]", "qd[1]", "v_sens[1]", "v_sens[2]", "w_probe"]
PARAMETERS = {"pulse_F": 25.0, "pulse_T": 0.01, "q0[2]": 5e-4, "zeta[1]": 0.02}


def fmpy_trajectory(fmu: Path, steps: int, h: float) -> np.ndarray:
    with FmuInstance(fmu) as inst:
        inst.initialize(parameters=PARAMETERS)
        refs = [inst.vr(n) for n in OUTPUTS]
        out = []
        for k in range(steps):
            inst.do_step(k * h, h)
            out.append(inst.get_reals(refs))
    return np.array(out)


def test_libcosim_gives_the_same_trajectory_as_fmpy(plate_fmu: Path) -> None:
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    log_output_level(CosimLogLevel.WARNING)
    steps, h = 60, 1e-3
    execution = CosimExecution.from_step_size(step_size=int(round(h * 1e9)))
    slave = execution.add_local_slave(CosimLocalSlave(fmu_path=str(plate_fmu),
                                                      instance_name="plate"))
    refs = {v.name.decode(): v.reference for v in execution.slave_variables(slave)}
    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)
    for name, value in PARAMETERS.items():
        execution.real_initial_value(slave, refs[name], value)
    got = []
    for _ in range(steps):
        assert execution.step(step_count=1)
        got.append(observer.last_real_values(slave, [refs[n] for n in OUTPUTS]))
    expected = fmpy_trajectory(plate_fmu, steps, h)
    assert np.allclose(got, expected, rtol=1e-12, atol=1e-14 * np.abs(expected).max())


def unzip(fmu: Path, tmp_path: Path) -> tuple[Path, object, dict[str, int]]:
    """(folder, model description, value references) of an FMU extracted for a C host."""
    unzipped = tmp_path / fmu.stem
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(unzipped)
    md = read_model_description(str(fmu))
    return unzipped, md, {v.name: v.valueReference for v in md.modelVariables}


def test_plain_c_host_in_a_plain_environment(plate_fmu: Path, c_host: Path,
                                             tmp_path: Path) -> None:
    """No PYTHON*, LD_* or virtual environment: the FMU's front loads Python by itself."""
    unzipped, md, refs = unzip(plate_fmu, tmp_path)
    steps, h = 60, 1e-3
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)}
    args = [str(c_host), str(unzipped), "Plate", md.guid, repr(h), str(steps),
            ",".join(str(refs[n]) for n in OUTPUTS)]
    args += [f"{refs[name]}={value!r}" for name, value in PARAMETERS.items()]
    result = subprocess.run(args, env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    table = np.loadtxt(result.stdout.splitlines())
    assert np.allclose(table[:, 0], h * np.arange(1, steps + 1))
    expected = fmpy_trajectory(plate_fmu, steps, h)
    assert np.allclose(table[:, 1:], expected, rtol=1e-12, atol=1e-14 * np.abs(expected).max())


def test_plain_c_host_gets_fmi2error_for_a_bad_parameter(plate_fmu: Path, c_host: Path,
                                                        tmp_path: Path) -> None:
    unzipped, md, refs = unzip(plate_fmu, tmp_path)
    result = subprocess.run([str(c_host), str(unzipped), "Plate", md.guid, "1e-3", "1",
                             str(refs["q[1]"]), f"{refs['nu']}=0.7"],
                            env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 3  # the host's exit code for a call returning > fmi2Warning
    assert "fmi2SetReal(c, &vr, 1, &v) -> 3" in result.stderr
    assert "parameter 'nu' must be in (0, 0.5)" in result.stderr
    assert os.path.isdir(unzipped / "resources")


def test_fmpy_command_line_recipes(plate_fmu: Path, fmu_dir: Path, tmp_path: Path) -> None:
    """The 'fmpy info' / 'fmpy validate' / 'fmpy simulate' recipes of the guide (every build
    already validates each FMU with fmpy's validator, so the command line checks one)."""
    info = subprocess.run([*FMPY, "info", str(plate_fmu)], capture_output=True, text=True,
                          timeout=120)
    assert info.returncode == 0 and "Co-Simulation" in info.stdout and "v_sens[1]" in info.stdout
    check = subprocess.run([*FMPY, "validate", str(fmu_dir / "ControllerVVEC.fmu")],
                           capture_output=True, text=True, timeout=120)
    assert check.returncode == 0 and "No problems found" in check.stdout
    assert_simulate_gives_the_pure_plate(plate_fmu, tmp_path)
