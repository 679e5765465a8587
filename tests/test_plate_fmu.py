"""Plate.fmu through fmpy: contract, agreement with the pure model, state, errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.validation import validate_fmu

from cosim.fmi import FmuError, FmuInstance
from fmu_plate import PlateModel, PlateParams

OUTPUTS = ["q[1]", "q[2]", "qd[1]", "qd[2]", "v_sens[1]", "v_sens[2]", "w_probe"]


def run_fmu(inst: FmuInstance, steps: int, h: float, t0: float = 0.0,
            inputs: dict[str, float] | None = None) -> np.ndarray:
    refs = [inst.vr(n) for n in OUTPUTS]
    out = []
    for k in range(steps):
        if inputs:
            inst.set_values(inputs)
        inst.do_step(t0 + k * h, h)
        out.append(inst.get_reals(refs))
    return np.array(out)


def run_model(params: PlateParams, steps: int, h: float, v_act: np.ndarray | None = None,
              f_ext: float = 0.0) -> np.ndarray:
    model = PlateModel(params)
    x = model.initial_state()
    out = []
    for k in range(steps):
        x = model.step(x, k * h, h, v_act if v_act is not None else np.zeros(2), f_ext)
        out.append(np.concatenate([x, model.sensor_voltages(x), [model.probe(x)]]))
    return np.array(out)


def test_validates_and_declares_the_contract(plate_fmu: Path) -> None:
    assert validate_fmu(str(plate_fmu)) == []
    md = read_model_description(str(plate_fmu))
    assert md.coSimulation.modelIdentifier == "Plate"
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert not md.coSimulation.needsExecutionTool
    variables = {v.name: v for v in md.modelVariables}
    for name in ["v_act[1]", "v_act[2]", "f_ext"]:
        assert variables[name].causality == "input"
    for name in OUTPUTS:
        assert variables[name].causality == "output"
    assert variables["q[1]"].unit == "m" and variables["v_sens[1]"].unit == "V"
    assert variables["E"].unit == "Pa" and variables["rho"].unit == "kg/m3"
    assert variables["a"].variability == "fixed" and variables["pulse_F"].variability == "tunable"
    assert variables["zeta[2]"].variability == "tunable"
    assert variables["nonlinear"].type == "Boolean" and variables["inplane"].type == "Enumeration"
    assert float(variables["a"].start) == 0.40
    assert float(variables["patch_x[2]"].start) == 3 * 0.40 / 4  # exact, as the FMU holds it
    for name in ["q0[1]", "qd0[2]", "load_x", "probe_y", "d31", "eps33", "nu_p", "E_p"]:
        assert name in variables
    # Outputs depend on the state only: no direct feedthrough from the inputs.
    assert all(u.dependencies == [] for u in md.outputs)


def test_simulate_fmu_runs_with_defaults_and_matches_the_pure_model(plate_fmu: Path) -> None:
    result = simulate_fmu(str(plate_fmu), stop_time=0.05, output_interval=1e-3)
    expected = run_model(PlateParams(), 50, 1e-3)
    for column, name in enumerate(OUTPUTS):
        assert np.allclose(result[name][1:], expected[:, column], rtol=1e-12, atol=0), name


def test_step_equals_pure_model_with_inputs(plate_fmu: Path) -> None:
    params = {"pulse_F": 0.0, "q0[1]": 1e-4, "qd0[2]": 0.02, "zeta[1]": 0.01}
    with FmuInstance(plate_fmu) as inst:
        inst.initialize(parameters=params)
        got = run_fmu(inst, 40, 2.5e-4, inputs={"v_act[1]": 120.0, "v_act[2]": -80.0,
                                                "f_ext": 2.0})
    p = PlateParams(pulse_F=0.0, q0=(1e-4, 0.0), qd0=(0.0, 0.02), zeta=(0.01, 0.005))
    expected = run_model(p, 40, 2.5e-4, np.array([120.0, -80.0]), 2.0)
    assert np.allclose(got, expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max(axis=0))


def test_free_vibration_reproduces_linear_frequencies(plate_fmu: Path) -> None:
    h, steps = 2e-5, 5000
    with FmuInstance(plate_fmu) as inst:
        inst.initialize(parameters={"nonlinear": False, "pulse_F": 0.0, "zeta[1]": 0.0,
                                    "zeta[2]": 0.0, "q0[1]": 1e-6, "q0[2]": 1e-6})
        q = run_fmu(inst, steps, h)[:, :2]
    model = PlateModel(PlateParams())
    for i in range(2):
        signal = q[:, i]
        crossings = np.nonzero((signal[:-1] < 0) & (signal[1:] >= 0))[0]
        exact = crossings - signal[crossings] / (signal[crossings + 1] - signal[crossings])
        omega = 2 * math.pi / (np.mean(np.diff(exact)) * h)
        assert omega == pytest.approx(model.omega[i], rel=1e-4)


def test_papers_pulse_quasi_static_deflection_and_ring_down(plate_fmu: Path) -> None:
    h = 1e-3
    with FmuInstance(plate_fmu) as inst:
        inst.initialize()
        got = run_fmu(inst, 1500, h)
    model = PlateModel(PlateParams())
    static = 10.0 / model.stiffness[0]
    w = got[:, OUTPUTS.index("w_probe")]
    assert w[800:1000].mean() == pytest.approx(static, rel=3e-3)
    after = np.abs(w[1000:])
    assert after[-100:].max() < 0.5 * after[:100].max(), "rings down after the pulse"
    assert np.allclose(got, run_model(PlateParams(), 1500, h), rtol=1e-12, atol=1e-18)


def test_pulse_and_external_force_add_up(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu, "a") as a, FmuInstance(plate_fmu, "b") as b:
        a.initialize(parameters={"pulse_F": 3.0})
        b.initialize(parameters={"pulse_F": 7.0})
        got_a = run_fmu(a, 30, 1e-3, inputs={"f_ext": 4.0})
        got_b = run_fmu(b, 30, 1e-3)
    assert np.allclose(got_a, got_b, rtol=1e-12, atol=1e-20)


def test_state_save_restore_and_serialize_continue_bit_identically(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        inst.initialize(parameters={"q0[1]": 2e-3, "q0[2]": -1e-3})  # nonlinear regime
        run_fmu(inst, 20, 1e-3)
        state = inst.get_state()
        blob = inst.serialize_state(state)
        reference = run_fmu(inst, 20, 1e-3, t0=0.02)
        inst.set_state(state)
        restored = run_fmu(inst, 20, 1e-3, t0=0.02)
        inst.set_state(inst.deserialize_state(blob))
        deserialized = run_fmu(inst, 20, 1e-3, t0=0.02)
        inst.free_state(state)
    assert np.array_equal(reference, restored)
    assert np.array_equal(reference, deserialized)


def test_state_restores_tuned_parameters(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        inst.initialize()
        state = inst.get_state()
        reference = run_fmu(inst, 10, 1e-3)
        inst.set(pulse_F=50.0)
        inst.set_state(state)
        assert inst.get("pulse_F") == [10.0]
        assert np.array_equal(run_fmu(inst, 10, 1e-3), reference)


def test_reset_returns_to_the_initial_state(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        inst.initialize()
        first = run_fmu(inst, 15, 1e-3)
        inst.reset()
        inst.initialize()
        again = run_fmu(inst, 15, 1e-3)
    assert np.array_equal(first, again)


def test_two_instances_are_independent(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu, "p1") as p1, FmuInstance(plate_fmu, "p2") as p2:
        p1.initialize(parameters={"pulse_F": 10.0})
        p2.initialize(parameters={"pulse_F": -4.0, "a": 0.5, "zeta[1]": 0.02})
        out1, out2 = [], []
        for k in range(25):
            out1.append(run_fmu(p1, 1, 1e-3, t0=k * 1e-3)[0])
            out2.append(run_fmu(p2, 1, 1e-3, t0=k * 1e-3)[0])
    assert np.allclose(out1, run_model(PlateParams(), 25, 1e-3), rtol=1e-12, atol=0)
    expected2 = run_model(PlateParams(pulse_F=-4.0, a=0.5, patch_x=(0.1, 0.3), load_x=0.2,
                                      probe_x=0.2, zeta=(0.02, 0.005)), 25, 1e-3)
    assert np.allclose(out2, expected2, rtol=1e-12, atol=0)


def test_tunable_parameters_take_effect_while_running(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        inst.initialize(parameters={"pulse_F": 0.0})
        run_fmu(inst, 5, 1e-3)
        assert inst.get("w_probe") == [0.0]
        inst.set(pulse_F=10.0)
        run_fmu(inst, 5, 1e-3, t0=5e-3)
        assert inst.get("w_probe")[0] > 0


# ---- errors ---------------------------------------------------------------------------------
def error_of(call: object, *args: object, **kwargs: object) -> FmuError:
    with pytest.raises(FmuError) as err:
        call(*args, **kwargs)  # type: ignore[operator]
    return err.value


def test_invalid_parameter_rejected_at_set_time(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        err = error_of(inst.set, nu=0.7)
        assert err.status == 3 and "'nu'" in str(err) and "(0, 0.5)" in str(err)
        err = error_of(inst.set, h=-1.0)
        assert err.status == 3 and "'h'" in str(err) and "[1e-06, 10] m" in str(err)
        err = error_of(inst.set_values, {"zeta[1]": -0.1})
        assert "'zeta[1]'" in str(err) and "[0, 1)" in str(err)  # the variable set
        inst.initialize()  # the rejected values were not applied
        assert inst.get("nu", "h") == [0.3, 3e-3]


def test_inconsistent_parameters_rejected_at_initialization(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        # A shorter plate is fine by itself, but leaves patch 2 (at x = 0.3) hanging over the
        # edge: only the whole parameter set shows it.
        inst.set(a=0.3)
        err = error_of(inst.initialize)
        assert err.function == "fmi2ExitInitializationMode" and err.status == 3
        assert "patch_x[2]" in str(err) and "lies on the plate" in str(err)
        # Still in initialization mode: fix it and initialize.
        inst.set_values({"patch_x[2]": 0.2})
        inst.exit_initialization()
        inst.do_step(0.0, 1e-3)


def test_nan_and_infinite_inputs_are_errors(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        inst.initialize()
        for bad in (float("nan"), float("inf")):
            err = error_of(inst.set_values, {"v_act[1]": bad})
            assert err.status == 3 and "v_act[1]" in str(err) and "finite" in str(err)
        inst.do_step(0.0, 1e-3)  # the instance is unharmed
        assert all(math.isfinite(v) for v in inst.get(*OUTPUTS))


def test_blow_up_is_discarded_with_a_message(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        inst.initialize(parameters={"pulse_F": 1e9})
        before = inst.get("q[1]")
        err = error_of(inst.do_step, 0.0, 1e-2)
        assert err.discard and "blow-up" in str(err)
        assert inst.get("q[1]") == before, "the state is kept at the start of the step"
        # After a discard the FMU is in 'step failed': another step is an illegal call.
        err = error_of(inst.do_step, 0.0, 1e-2)
        assert err.status == 3 and "not allowed" in str(err)


def test_illegal_call_sequences_are_errors_not_crashes(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        err = error_of(inst.do_step, 0.0, 1e-3)
        assert err.status == 3 and "fmi2DoStep is not allowed" in str(err)
        err = error_of(inst.get, "q[1]")
        assert err.status == 3
        err = error_of(inst.exit_initialization)
        assert "not allowed" in str(err)
        inst.initialize()
        err = error_of(inst.set, a=0.5)
        assert "'a' is fixed after initialization" in str(err)
        err = error_of(inst.set_values, {"q[1]": 1.0})
        assert "output" in str(err)
        err = error_of(inst.do_step, 0.0, -1e-3)
        assert "communicationStepSize > 0" in str(err)
        inst.do_step(0.0, 1e-3)
        inst.terminate()
        err = error_of(inst.do_step, 1e-3, 1e-3)
        assert "terminated" in str(err)


def test_moving_the_probe_updates_w_probe_at_once(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        inst.initialize(parameters={"q0[1]": 1e-3, "pulse_F": 0.0})
        assert inst.get("w_probe")[0] == pytest.approx(1e-3)  # centre: psi_11 = 1
        inst.set(probe_x=0.1)
        assert inst.get("w_probe")[0] == pytest.approx(1e-3 * math.sin(math.pi * 0.25))


def test_an_inconsistent_parameter_does_not_hide_another_ones_range(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        inst.set(h=0.039)  # thicker than min(a, b)/10: only checked at initialization
        err = error_of(inst.set, nu=0.7)
        assert "'nu'" in str(err) and "(0, 0.5)" in str(err)
