"""Controller FMUs through fmpy: contract, closed loop with Plate.fmu, state, errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim.fmi import FmuError, FmuInstance
from fmu_controller import make_controller, run_closed_loop
from fmu_controller.registry import model_identifiers
from fmu_plate import PlateModel, PlateParams

from helpers.fmu_loops import STEP, fmu_closed_loop

LAWS = list(model_identifiers())
@pytest.mark.parametrize("law", LAWS)
def test_validates_and_follows_the_contract(fmu_dir: Path, law: str) -> None:
    path = fmu_dir / f"{model_identifiers()[law]}.fmu"
    assert validate_fmu(str(path)) == []
    md = read_model_description(str(path))
    variables = {v.name: v for v in md.modelVariables}
    assert variables["v_sens[1]"].causality == "input" and variables["v_act[2]"].causality \
        == "output"
    assert variables["v_max"].unit == "V" and float(variables["v_max"].start) == 0.0
    for name in ("a", "b", "h", "E", "rho", "patch_x[1]", "patch_y[2]", "d31", "eps33"):
        assert variables[name].causality == "parameter", name  # the plate's names
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate


@pytest.mark.parametrize("law", LAWS)
def test_fmu_loop_reproduces_the_pure_closed_loop(fmu_dir: Path, plate_fmu: Path,
                                                 law: str) -> None:
    steps = 400
    with FmuInstance(plate_fmu, "plate") as plate, \
            FmuInstance(fmu_dir / f"{model_identifiers()[law]}.fmu", "ctrl") as ctrl:
        plate.initialize()
        ctrl.initialize()
        got = fmu_closed_loop(plate, ctrl, steps)
    params = PlateParams()
    pure = run_closed_loop(PlateModel(params), make_controller(law, params), steps * STEP, STEP)
    expected = np.column_stack([pure.q[1:], pure.qd[1:], pure.v_act[:-1]])
    scale = np.abs(expected).max(axis=0)
    assert np.all(np.abs(got - expected) <= 1e-12 * scale + 1e-300), law


def test_gains_and_nominal_plate_are_parameters(fmu_dir: Path, plate_fmu: Path) -> None:
    gains = {"K_ds": 150.0, "Lambda": 10.0, "Q_eta": 1e3, "v_max": 400.0, "est_bandwidth": 5e3}
    with FmuInstance(plate_fmu, "plate") as plate, \
            FmuInstance(fmu_dir / "ControllerVVEC.fmu", "ctrl") as ctrl:
        plate.initialize()
        ctrl.initialize(parameters={**gains, "zeta[1]": 0.01})
        got = fmu_closed_loop(plate, ctrl, 300)
    params = PlateParams()
    pure = run_closed_loop(PlateModel(params),
                           make_controller("vvec", params.with_(zeta=(0.01, 0.005)), **gains),
                           300 * STEP, STEP)
    assert np.allclose(got[:, 4:], pure.v_act[:-1], rtol=1e-12, atol=1e-9)
    assert np.abs(got[:, 4:]).max() <= 400.0


def test_state_includes_weights_and_estimator(fmu_dir: Path, plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu, "plate") as plate, \
            FmuInstance(fmu_dir / "ControllerVVEC.fmu", "ctrl") as ctrl:
        plate.initialize()
        ctrl.initialize(parameters={"Q_eta": 1e4})
        fmu_closed_loop(plate, ctrl, 200)
        plate_state, ctrl_state = plate.get_state(), ctrl.get_state()
        ctrl_blob = ctrl.serialize_state(ctrl_state)
        reference = fmu_closed_loop(plate, ctrl, 100, t0=200 * STEP)
        plate.set_state(plate_state)
        ctrl.set_state(ctrl.deserialize_state(ctrl_blob))
        again = fmu_closed_loop(plate, ctrl, 100, t0=200 * STEP)
    assert np.array_equal(reference, again)


def test_errors(fmu_dir: Path) -> None:
    with FmuInstance(fmu_dir / "ControllerVVEC.fmu") as ctrl:
        with pytest.raises(FmuError, match="'K_ds' must be > 0") as err:
            ctrl.set(K_ds=-300.0)
        assert err.value.status == 3
        with pytest.raises(FmuError, match="'fat_n'"):
            ctrl.set(fat_n=0)
        ctrl.set_values({"patch_x[1]": 0.2, "patch_x[2]": 0.2, "patch_y[1]": 0.1,
                         "patch_y[2]": 0.25})  # both patches on the nodal line of (2,1)
        with pytest.raises(FmuError, match="cannot observe the modes"):
            ctrl.initialize()
    with FmuInstance(fmu_dir / "ControllerPPF.fmu") as ctrl:
        with pytest.raises(FmuError, match="'g' must be in \\(0, 1\\)"):
            ctrl.set(g=1.5)
        ctrl.initialize()
        with pytest.raises(FmuError, match="finite"):
            ctrl.set_values({"v_sens[1]": float("nan")})
        ctrl.do_step(0.0, STEP)
        with pytest.raises(FmuError, match="fixed after initialization"):
            ctrl.set(g=0.3)


def test_many_instantiations_in_one_process(fmu_dir: Path) -> None:
    """Regression: pythonfmu's binary releases a reference to the script module's namespace at
    every instantiation; without the guard the second or third instance crashed the host."""
    import subprocess
    import sys

    script = f"""
from pathlib import Path
from cosim.fmi import FmuInstance
for name in {[p.name for p in sorted(fmu_dir.glob('*.fmu'))]!r}:
    for k in range(25):
        with FmuInstance(Path({str(fmu_dir)!r}) / name, f"i{{k}}") as inst:
            inst.initialize()
            inst.do_step(0.0, 1e-4)
print("ok")
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=300)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr[-2000:]


def test_the_nominal_plate_parameters_declare_the_plates_bounds(fmu_dir: Path,
                                                                plate_fmu: Path) -> None:
    """A host sees the ranges a controller enforces on its design model: the plate's own."""
    plate = {v.name: v for v in read_model_description(str(plate_fmu)).modelVariables}
    ctrl = {v.name: v for v in read_model_description(
        str(fmu_dir / "ControllerDVF.fmu")).modelVariables}
    shared = [n for n in ctrl if n in plate and ctrl[n].causality == "parameter"
              and ctrl[n].type == "Real" and "[" not in n]
    assert {"h", "E", "nu", "d31"} <= set(shared)
    for name in shared:
        assert (ctrl[name].min, ctrl[name].max) == (plate[name].min, plate[name].max), name
    assert any(plate[n].min is not None for n in shared)
