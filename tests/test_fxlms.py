"""FxLMS: adaptive feedforward on sinusoidal references at a period's harmonics."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.metrics import attenuation_db, rms, window_mask
from cosim.scenarios import SCENARIOS
from fmu_controller import make_controller, run_closed_loop
from fmu_plate import PlateModel
from fmu_runtime.errors import ParameterError

STEP = 1e-4


def phasor(t: np.ndarray, y: np.ndarray, omega: float, start: float) -> np.ndarray:
    """The complex amplitude of y at omega over t >= start (a whole number of periods)."""
    periods = np.floor((t[-1] - start) * omega / (2 * np.pi))
    mask = (t >= start) & (t < start + periods * 2 * np.pi / omega)
    return 2 * np.mean(y[mask] * np.exp(-1j * omega * t[mask])[:, None], axis=0)


def test_the_secondary_path_is_the_closed_loops_measured_response() -> None:
    """Weights held (no adaptation), no load: the sensor phasor a time run measures equals the
    path G W the law computes from its design model (the velocity feedback closed)."""
    scenario = SCENARIOS["sine"]
    params = scenario.plate_params()
    law = make_controller("fxlms", params, period=scenario.period, n_harmonics=1,
                          adapt_time=1e9)
    weights = np.array([1.0 + 0.5j, -0.3j])
    law.weight_re[0], law.weight_im[0] = weights.real, weights.imag
    plate = PlateModel(params)
    x = plate.initial_state()
    t = np.arange(15000) * STEP
    sensed = []
    for tk in t:
        sensed.append(plate.sensor_voltages(x))
        x = plate.step(x, tk, STEP, law.step(tk, STEP, sensed[-1]))
    measured = phasor(t, np.array(sensed), float(law.reference_omega[0]), 1.0)
    expected = law.secondary_path(STEP)[0] @ weights
    assert measured == pytest.approx(expected, rel=2e-2, abs=2e-2 * np.abs(expected).max())


@pytest.mark.parametrize(("name", "required"), [("sine", -55.0), ("periodic", -50.0)])
def test_it_converges_on_the_periodic_loads(name: str, required: float) -> None:
    scenario = SCENARIOS[name]
    params = scenario.plate_params()
    force = scenario.f_ext()
    open_loop = run_closed_loop(PlateModel(params), None, scenario.stop_time, STEP, force)
    mask = window_mask(open_loop.t, scenario.window_start)
    law = scenario.controller("fxlms")
    assert law.gains.period == scenario.period  # the scenario tells it
    run = run_closed_loop(PlateModel(params), law, scenario.stop_time, STEP, force)
    assert attenuation_db(rms(run.q[mask]), rms(open_loop.q[mask])) < required
    if name == "sine":
        # the weights reach -G^+ D, D the sensor phasor of the velocity feedback alone
        dvf = run_closed_loop(PlateModel(params), make_controller("dvf", params),
                              scenario.stop_time, STEP, force)
        omega = float(law.reference_omega[0])
        d = phasor(dvf.t, dvf.v_sens, omega, 0.5)
        target = -np.linalg.pinv(law.secondary_path(STEP)[0]) @ d
        assert law.weights[0] == pytest.approx(target, rel=0.02)


def test_a_too_short_adaptation_time_is_refused_and_a_limit_holds_the_weights() -> None:
    with pytest.raises(ParameterError, match="adapt_time"):
        make_controller("fxlms", period=0.02, adapt_time=0.05)
    law = make_controller("fxlms", period=0.02, v_max=1.0)
    law.step(0.0, STEP, np.full(law.n_patches, 5.0))
    before = law.weights.copy()
    law.step(STEP, STEP, np.full(law.n_patches, 5e3))  # the feedback alone exceeds the limit
    assert law.last.saturated and np.array_equal(law.weights, before)
    plain = make_controller("fxlms")  # no period: DVF
    assert plain.weights.size == 0
    assert np.array_equal(plain.step(0.0, STEP, np.ones(plain.n_patches)),
                          make_controller("dvf").step(0.0, STEP, np.ones(plain.n_patches)))


def test_a_restored_state_continues_bit_identically() -> None:
    import json

    rng = np.random.default_rng(7)
    inputs = [rng.normal(size=2) for _ in range(120)]
    law = make_controller("fxlms", period=0.02)
    for k, v in enumerate(inputs[:60]):
        law.step(k * STEP, STEP, v)
    saved = json.loads(json.dumps(law.state()))
    ahead = [law.step((60 + k) * STEP, STEP, v) for k, v in enumerate(inputs[60:])]
    other = make_controller("fxlms", period=0.02)
    other.load_state(saved)
    again = [other.step((60 + k) * STEP, STEP, v) for k, v in enumerate(inputs[60:])]
    assert np.array_equal(np.array(ahead), np.array(again))
    with pytest.raises(ValueError, match="saved weights must have shape"):
        make_controller("fxlms", period=0.02, n_harmonics=2).load_state(saved)


@pytest.mark.parametrize("estimator", [{}, {"sensor_lowpass_hz": 300.0}])
def test_its_linear_model_is_the_law(estimator: dict) -> None:
    """The feedforward is a linear system (a resonator per harmonic in the weights' rotating
    frame, Glover 1977): the controller's linear model (``cosim.frf.controller_model``, the
    estimator and DVF under it included) gives the voltages the law's own step gives, to
    rounding, for a two-tone sensor signal with noise."""
    from cosim.frf import controller_model

    options = {"period": 0.02, "n_harmonics": 3, "adapt_time": 0.1, **estimator}
    law = make_controller("fxlms", **options)
    model = controller_model(make_controller("fxlms", **options), STEP)
    assert model is not None and model.exact
    rng = np.random.default_rng(1)
    t = np.arange(3000) * STEP
    tones = np.column_stack([np.sin(2 * np.pi * t / 0.02) + 0.1 * rng.normal(size=t.size),
                             np.cos(6 * np.pi * t / 0.02)])
    readings = tones * (t / t[-1])[:, None]  # from rest, as the linear model starts
    state = np.zeros(model.A.shape[0])
    linear, stepped = [], []
    for k in range(t.size):
        linear.append(model.C @ state + model.D @ readings[k])
        state = model.A @ state + model.B @ readings[k]
        stepped.append(law.step(t[k], STEP, readings[k]))
    stepped_v = np.array(stepped)
    assert np.abs(np.array(linear) - stepped_v).max() <= 1e-12 * np.abs(stepped_v).max()
    assert np.abs(law.weights).max() > 0  # the weights did move
