"""The standalone Plate FMU's FMI 3.0 face (the same C core as the FMI 2.0 one) against the
Python Plate FMU through fmpy: equal results to 1e-12, states saved, serialized and restored,
the same refusals, a schema-valid model description and no run-time dependency."""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException

from cosim.build import FMI3_FOLDER
from cosim.fmi import FmuError, FmuInstance

from helpers.c_hosts import compile_c_host, host_arguments
from helpers.fmpy_cli import assert_simulate_gives_the_pure_plate
from helpers.standalone import (
    Fmi3Instance,
    assert_declares_the_fmi2_variables,
    assert_equal,
    outputs_of,
    random_parameters,
)

# One xdist worker runs the standalone tests (--dist loadgroup): it builds the FMUs once.
pytestmark = pytest.mark.xdist_group("standalone")


@pytest.fixture(scope="module")
def fmi3_plate(standalone_dir: Path) -> Path:
    return standalone_dir.parent / FMI3_FOLDER / "Plate.fmu"


def test_the_model_description_is_fmi3_and_valid(fmi3_plate: Path, plate_fmu: Path) -> None:
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(fmi3_plate)) == []  # (the FMI 3.0 schema included)
    md3, md2 = read_model_description(str(fmi3_plate)), read_model_description(str(plate_fmu))
    assert md3.fmiVersion == "3.0" and md3.coSimulation is not None
    assert {v.name: v for v in md3.modelVariables}["time"].causality == "independent"
    assert_declares_the_fmi2_variables(md3, md2)
    arrays = {v.name: v.shape for v in md3.modelVariables if v.shape}
    assert arrays == {name: (2,) for name in ("v_act", "v_sens", "q", "qd", "zeta", "patch_x",
                                               "patch_y", "q0", "qd0", "mode_m", "mode_n")}


@pytest.mark.parametrize("seed", [None, 0, 1, 2])
def test_fmi3_equals_the_python_fmu(plate_fmu: Path, fmi3_plate: Path, tmp_path: Path,
                                    seed: int | None) -> None:
    parameters = ({"pulse_F": 400.0} if seed is None
                  else random_parameters(np.random.default_rng(200 + seed)))
    h, steps = 2e-4, 150
    drive = np.random.default_rng(7).normal(0.0, 40.0, (steps, 3))
    plate3 = Fmi3Instance(fmi3_plate, tmp_path)
    try:
        plate3.initialize(parameters)
        inputs = [plate3.variables[n].valueReference for n in ("v_act", "f_ext")]  # (2 + 1)
        rows3 = [plate3.read()]
        for k in range(steps):
            plate3.slave.setFloat64(inputs, list(drive[k]))
            plate3.slave.doStep(k * h, h)
            rows3.append(plate3.read())
    finally:
        plate3.free()
    with FmuInstance(plate_fmu) as fmu:
        fmu.initialize(parameters=parameters)
        refs = [fmu.vr(n) for n in ("v_act[1]", "v_act[2]", "f_ext")]
        rows2 = [outputs_of(fmu)]
        for k in range(steps):
            fmu.set_reals(refs, list(drive[k]))
            fmu.do_step(k * h, h)
            rows2.append(outputs_of(fmu))
    assert_equal(np.array(rows2), np.array(rows3))


def test_an_array_is_read_and_written_whole(fmi3_plate: Path, tmp_path: Path) -> None:
    """An array's reference holds all its elements (their count is the calls' nValues); its
    later elements' references name nothing."""
    plate3 = Fmi3Instance(fmi3_plate, tmp_path)
    try:
        zeta, mode_n = plate3.variables["zeta"], plate3.variables["mode_n"]
        plate3.slave.enterInitializationMode(startTime=0.0)
        with pytest.raises(FMICallException):
            plate3.slave.setFloat64([zeta.valueReference], [0.01])
        assert "1 values for 1 value references, which hold 2" in plate3.log[-1]
        with pytest.raises(FMICallException):
            plate3.slave.getFloat64([zeta.valueReference + 1])
        assert f"value reference {zeta.valueReference + 1} is not a variable" in plate3.log[-1]
        plate3.slave.setFloat64([zeta.valueReference], [0.01, 0.03])
        assert plate3.slave.getFloat64([zeta.valueReference], 2) == [0.01, 0.03]
        # (mode_m and mode_n interleave in the table: each array gathers its own elements)
        assert plate3.slave.getInt32([mode_n.valueReference, plate3.variables["mode_m"]
                                      .valueReference], 4) == [1, 1, 1, 2]
    finally:
        plate3.free()


def test_fmi3_states_serialized_and_restored(fmi3_plate: Path, tmp_path: Path) -> None:
    plate3 = Fmi3Instance(fmi3_plate, tmp_path / "a")
    other = Fmi3Instance(fmi3_plate, tmp_path / "b")
    try:
        h = 1e-4
        plate3.initialize({"pulse_F": 300.0, "patch_model": 1})
        for k in range(10):
            plate3.slave.doStep(k * h, h)
        data = plate3.slave.serializeFMUState(plate3.slave.getFMUState())
        ahead = []
        for k in range(10, 20):
            plate3.slave.doStep(k * h, h)
            ahead.append(plate3.read())
        other.slave.setFMUState(other.slave.deserializeFMUState(data))
        assert other.slave.getFloat64([plate3.variables["time"].valueReference]) == [10 * h]
        again = []
        for k in range(10, 20):
            other.slave.doStep(k * h, h)
            again.append(other.read())
        assert np.array_equal(np.array(ahead), np.array(again))
        with pytest.raises(FMICallException):  # another format: an FMI 2.0 state
            with FmuInstance(fmi3_plate.parent.parent / "standalone" / "Plate.fmu") as fmu2:
                fmu2.initialize()
                other.slave.deserializeFMUState(fmu2.serialize_state(fmu2.get_state()))
        assert "another format" in other.log[-1]
    finally:
        plate3.free()
        other.free()


def test_fmi3_refuses_in_the_python_fmus_words(plate_fmu: Path, fmi3_plate: Path,
                                               tmp_path: Path) -> None:
    with FmuInstance(plate_fmu) as fmu, pytest.raises(FmuError) as caught:
        fmu.set(a=-1.0)
    expected = caught.value.messages[0].message
    plate3 = Fmi3Instance(fmi3_plate, tmp_path)
    try:
        with pytest.raises(FMICallException):
            plate3.set({"a": -1.0})
        assert plate3.log == [expected]
        plate3.initialize()
        with pytest.raises(FMICallException):  # a fixed parameter while stepping
            plate3.set({"E": 1e11})
        assert "fixed after initialization" in plate3.log[-1]
        assert "fmi3ExitInitializationMode" in plate3.log[-1]
        with pytest.raises(FMICallException):  # not allowed in Step Mode
            plate3.slave.enterInitializationMode()
        assert "not allowed in state 'Step Mode'" in plate3.log[-1]
    finally:
        plate3.free()


def test_fmi3_binaries_need_only_the_c_library(fmi3_plate: Path, tmp_path: Path) -> None:
    with zipfile.ZipFile(fmi3_plate) as archive:
        archive.extractall(tmp_path)
        names = archive.namelist()
    binary = tmp_path / "binaries/x86_64-linux/Plate.so"
    needed = subprocess.run(["readelf", "-d", str(binary)], capture_output=True, text=True,
                            check=True).stdout
    assert {line.split("[")[1].rstrip("]") for line in needed.splitlines()
            if "(NEEDED)" in line} == {"libc.so.6", "libm.so.6"}
    objdump = shutil.which("x86_64-w64-mingw32-objdump")
    if "binaries/x86_64-windows/Plate.dll" in names and objdump:
        dump = subprocess.run([objdump, "-p", str(tmp_path / "binaries/x86_64-windows/Plate.dll")],
                              capture_output=True, text=True, check=True).stdout
        assert {line.split(":")[1].strip() for line in dump.splitlines()
                if "DLL Name" in line} == {"KERNEL32.dll", "msvcrt.dll"}


@pytest.fixture(scope="module")
def c_host3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The plain FMI 3.0 C host of tests/c_host."""
    return compile_c_host("fmi3_host", tmp_path_factory.mktemp("c_host3"))


def test_fmi3_in_a_plain_c_host_with_nothing_in_its_environment(
        plate_fmu: Path, fmi3_plate: Path, c_host3: Path, tmp_path: Path) -> None:
    unzipped = tmp_path / "Plate"
    with zipfile.ZipFile(fmi3_plate) as archive:
        archive.extractall(unzipped)
    md = read_model_description(str(fmi3_plate))
    names = ["v_sens[1]", "q[1]", "q[2]", "w_probe"]
    settings = {"pulse_F": 400.0, "load_x": 0.13, "zeta[2]": 0.02}
    outputs, assignments, columns = host_arguments(md, names, settings)
    h, steps = 1e-4, 200
    result = subprocess.run(["env", "-i", str(c_host3), str(unzipped), "Plate", md.guid,
                             repr(h), str(steps), outputs, *assignments],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    table = np.loadtxt(result.stdout.splitlines())
    assert np.allclose(table[:, 0], h * np.arange(1, steps + 1), rtol=1e-12)
    with FmuInstance(plate_fmu) as fmu:
        fmu.initialize(parameters=settings)
        expected = []
        for k in range(steps):
            fmu.do_step(k * h, h)
            expected.append(fmu.get(*names))
    assert_equal(np.array(expected), table[:, [1 + c for c in columns]])


def test_the_guides_fmpy_command_on_the_fmi3_plate(fmi3_plate: Path, tmp_path: Path) -> None:
    """``fmpy simulate fmus/fmi3/Plate.fmu --stop-time 0.05 --start-values pulse_F 20`` (the
    guide's recipe) gives the pure model's result."""
    assert_simulate_gives_the_pure_plate(fmi3_plate, tmp_path)
