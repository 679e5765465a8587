"""The standalone controller FMUs' FMI 3.0 face (each law with a C core: the same C cores as
their FMI 2.0 FMUs) in a closed loop with the FMI 3.0 plate, stepped through fmpy as the
master steps the Python FMUs: equal to the Python pair to 1e-12, a controller state
serialized and restored in another instance, the same refusals and a valid description."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from cosim.build import FMI3_FOLDER, STANDALONE_LAWS
from cosim.fmi import FmuError, FmuInstance
from cosim.master import CoSimulation
from fmu_controller import CONTROLLERS

from helpers.standalone import Fmi3Instance, assert_declares_the_fmi2_variables, assert_runs_equal

# One xdist worker runs the standalone tests (--dist loadgroup): it builds the FMUs once.
pytestmark = pytest.mark.xdist_group("standalone")

# Per law: non-default gains, and the plate both the loop and the controller's design see.
CASES = {
    "dvf": {"G_v": 150.0, "zeta[1]": 0.02, "patch_model": 1},
    "dob": {"dob_share": 0.7, "dob_bandwidth": 300.0, "v_max": 150.0,
            "sensor_lowpass_hz": 2000.0},
    "vvec": {"Q_eta": 500.0, "Q_M": 0.1, "kappa": 0.2, "Lambda": 40.0, "slew_rate": 3e5},
    "fbl": {"K_p": 5000.0, "K_d": 60.0, "Theta": 2.0, "Q_eta": 300.0},
    "bsc": {"c1": 30.0, "Q_eta": 300.0, "m_min_ratio": 0.5, "est_bandwidth": 4000.0},
    "ppf": {"g": 0.8, "zeta_f": 0.1, "filter_ratio": 1.2, "slew_rate": 3e5},
    "resonant": {"period": 0.01, "n_harmonics": 3, "K_r": 1e5, "v_max": 150.0},
    "cppf": {"g": 0.7, "zeta_f": 0.2, "patch_x[1]": 0.12},
    "lqg": {"lqr_voltage": 30.0, "kf_force": 10.0},
    "fxlms": {"period": 0.01, "n_harmonics": 3, "adapt_time": 0.05, "G_v": 400.0},
}
PLATE = {"pulse_F": 60.0, "pulse_T": 0.02}
H, STEPS = 1e-4, 400


@pytest.fixture(scope="module")
def fmi3_dir(standalone_dir: Path) -> Path:
    return standalone_dir.parent / FMI3_FOLDER


def split(law: str) -> tuple[dict, dict]:
    """(the plate's parameters, the controller's): a plate parameter goes to both."""
    controller = CONTROLLERS[law].gains_type.__dataclass_fields__
    plate = PLATE | {name: value for name, value in CASES[law].items()
                     if name.split("[")[0] not in controller}
    return plate, dict(CASES[law])


def fmi3_loop(fmi3_dir: Path, law: str, folder: Path) -> dict[str, np.ndarray]:
    """The loop the master runs (Gauss-Seidel: the controller steps on the plate's sensor
    voltages, then the plate on its voltages), with the FMI 3.0 pair; columns as the master's."""
    plate_parameters, ctrl_parameters = split(law)
    identifier = CONTROLLERS[law].model_identifier
    plate = Fmi3Instance(fmi3_dir / "Plate.fmu", folder / "plate")
    ctrl = Fmi3Instance(fmi3_dir / f"{identifier}.fmu", folder / "ctrl")
    try:
        plate.initialize(plate_parameters)
        ctrl.initialize(ctrl_parameters)
        # the voltages are arrays of the 2 patches, exchanged whole
        sensed, to_ctrl = plate.variables["v_sens"], ctrl.variables["v_sens"]
        actuated, to_plate = ctrl.variables["v_act"], plate.variables["v_act"]
        rows = {"plate": [plate.read()], "ctrl": [ctrl.read()]}
        for k in range(STEPS):
            ctrl.slave.setFloat64([to_ctrl.valueReference], plate.get(sensed))
            ctrl.slave.doStep(k * H, H)
            rows["ctrl"].append(ctrl.read())
            plate.slave.setFloat64([to_plate.valueReference], ctrl.get(actuated))
            plate.slave.doStep(k * H, H)
            rows["plate"].append(plate.read())
        columns = {}
        for key, fmu in (("plate", plate), ("ctrl", ctrl)):
            table = np.array(rows[key])
            columns |= {f"{key}.{name}": table[:, j] for j, name in enumerate(fmu.output_names)}
        return columns
    finally:
        plate.free()
        ctrl.free()


def test_every_c_law_has_an_fmi3_fmu(fmi3_dir: Path, standalone_dir: Path) -> None:
    assert set(CASES) == set(STANDALONE_LAWS)
    record = (standalone_dir / "standalone.txt").read_text()
    for law in CASES:
        identifier = CONTROLLERS[law].model_identifier
        path = fmi3_dir / f"{identifier}.fmu"
        assert f"{FMI3_FOLDER}/{identifier}.fmu\tstandalone FMI 3.0\t" in record
        assert validate_fmu(str(path)) == []  # (the FMI 3.0 schema included)
        md3 = read_model_description(str(path))
        md2 = read_model_description(str(standalone_dir / f"{identifier}.fmu"))
        assert md3.fmiVersion == "3.0"
        assert_declares_the_fmi2_variables(md3, md2)


@pytest.mark.parametrize("law", sorted(CASES))
def test_fmi3_loops_equal_the_python_fmus(fmu_dir: Path, fmi3_dir: Path, tmp_path: Path,
                                          law: str) -> None:
    plate_parameters, ctrl_parameters = split(law)
    settings = [f"plate.{name}={value}" for name, value in plate_parameters.items()]
    settings += [f"ctrl.{name}={value}" for name, value in ctrl_parameters.items()]
    python = CoSimulation(fmu_dir / "Plate.fmu",
                          fmu_dir / f"{CONTROLLERS[law].model_identifier}.fmu", settings,
                          leave_unconnected=["f_ext"]).run(STEPS * H, H)
    expected = dict(python.columns)
    columns = fmi3_loop(fmi3_dir, law, tmp_path)
    assert np.abs(expected["ctrl.v_act[1]"]).max() > 1.0  # the law acted
    assert_runs_equal({name: expected[name] for name in columns}, columns)


def test_an_fmi3_controller_state_restored_in_another_instance(fmi3_dir: Path,
                                                               tmp_path: Path) -> None:
    """FAT-VVEC's weights and estimator: serialized at step 20, restored in a fresh instance,
    the same voltages after it, bit for bit."""
    rng = np.random.default_rng(11)
    sensed = rng.normal(0.0, 0.5, (40, 2))
    first = Fmi3Instance(fmi3_dir / "ControllerVVEC.fmu", tmp_path / "a")
    other = Fmi3Instance(fmi3_dir / "ControllerVVEC.fmu", tmp_path / "b")
    try:
        first.initialize({"Q_eta": 800.0, "v_max": 40.0})
        other.initialize({"Q_eta": 800.0, "v_max": 40.0})
        refs = [first.variables["v_sens"].valueReference]  # (an array of the 2 patches)
        ahead, data = [], b""
        for k in range(40):
            if k == 20:
                data = first.slave.serializeFMUState(first.slave.getFMUState())
            first.slave.setFloat64(refs, list(sensed[k]))
            first.slave.doStep(k * H, H)
            if k >= 20:
                ahead.append(first.read())
        other.slave.setFMUState(other.slave.deserializeFMUState(data))
        again = []
        for k in range(20, 40):
            other.slave.setFloat64(refs, list(sensed[k]))
            other.slave.doStep(k * H, H)
            again.append(other.read())
        assert np.abs(np.array(ahead)).max() > 0.0
        assert np.array_equal(np.array(ahead), np.array(again))
    finally:
        first.free()
        other.free()


@pytest.mark.parametrize("values", [{"G_v": -1.0}, {"observer_modes": 1}],
                         ids=["bound", "rule"])
def test_fmi3_controllers_refuse_as_the_fmi2_ones(standalone_dir: Path, fmi3_dir: Path,
                                                  tmp_path: Path, values: dict) -> None:
    with FmuInstance(standalone_dir / "ControllerDVF.fmu") as fmu, \
            pytest.raises(FmuError) as caught:
        fmu.enter_initialization()
        fmu.set_values(values)
        fmu.exit_initialization()
    expected = caught.value.messages[-1].message
    ctrl = Fmi3Instance(fmi3_dir / "ControllerDVF.fmu", tmp_path)
    try:
        with pytest.raises(FMICallException):
            ctrl.initialize(values)
        assert ctrl.log[-1] == expected
    finally:
        ctrl.free()
