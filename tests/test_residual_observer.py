"""Spillover protection in the modal laws' estimator: the roll-off estimator (a sensor low-pass
that the per-mode observers model, ``sensor_lowpass_hz``) and the residual-mode observer (a
Kalman filter whose model has modes the controller does not control, ``observer_modes``)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal
from scipy.optimize import linear_sum_assignment

from cosim.frf import LinearLoop, LinearPlate
from fmu_controller import make_controller, run_closed_loop
from fmu_controller.estimator import (
    ModalEstimator,
    ResidualModeObserver,
    RollOffEstimator,
    butterworth,
)
from fmu_plate import PlateModel, PlateParams
from fmu_runtime.errors import ParameterError

STEP = 1e-4
DESIGN = PlateParams()  # the controllers' 2-mode design model


def largest_mismatch(poles: np.ndarray, expected: np.ndarray) -> float:
    """The largest distance between two pole sets paired one to one (the optimal pairing)."""
    distance = np.abs(poles[:, None] - expected[None, :])
    rows, columns = linear_sum_assignment(distance)
    return float(distance[rows, columns].max())


ROLL_OFF = {"sensor_lowpass_hz": 200.0, "sensor_lowpass_order": 4,
            "est_bandwidth": 2 * np.pi * 200.0}
"""The roll-off of the user guide's table: DVF stable to G_v = 80 against every truth plate."""


@pytest.mark.parametrize(("options", "kind"), [
    ({"observer_modes": 24}, ResidualModeObserver),
    ({"observer_modes": 12, "sensor_lowpass_hz": 800.0}, ResidualModeObserver),
    (ROLL_OFF, RollOffEstimator)])
def test_on_the_plate_it_models_the_loop_has_the_separated_poles(options: dict,
                                                                 kind: type) -> None:
    """Against the plate the estimator models, DVF's closed-loop poles are those of the plate
    with the controlled modes' velocities fed back exactly (computed here from the plate's
    sampled model alone), plus the estimator's error poles and the low-pass's own poles: the
    separation principle. For the residual-mode observer that is what makes the loop stable
    however strongly the law drives the residual modes."""
    n_model = options.get("observer_modes", DESIGN.n_modes)
    truth = PlateParams(n_modes=n_model)
    controller = make_controller("dvf", DESIGN, **options)
    assert isinstance(controller.estimator, kind)
    loop = LinearLoop(truth, controller, STEP)
    plate = LinearPlate(truth, STEP)
    # v = -F G_v q'_c with the exact velocities of the two controlled modes
    select = np.zeros((2, 2 * n_model))
    select[0, n_model], select[1, n_model + 1] = 1.0, 1.0
    feedback = plate.A - plate.Gamma_act @ controller.force_to_voltage @ (300.0 * select)
    observer = controller.estimator.observer_model(STEP, controller.actuator)
    ns = controller.estimator.n_states
    error = observer.Phi[:ns, :ns] @ observer.M[:ns, :ns]  # Phi (I - L H)
    lowpass = observer.Phi[ns:, ns:-controller.n_patches] if controller.estimator.n_lowpass \
        else np.zeros((0, 0))
    expected = np.concatenate([np.linalg.eigvals(feedback), np.linalg.eigvals(error),
                               np.linalg.eigvals(lowpass)])
    assert loop.poles().size == expected.size
    # The roll-off estimator places the same poles for each mode and has the low-pass's on
    # each patch: repeated poles, which the eigenvalue solver resolves only to about 1e-4.
    tolerance = 1e-7 if kind is ResidualModeObserver else 1e-4
    assert largest_mismatch(loop.poles(), expected) < tolerance
    assert loop.stable


def test_dvf_with_it_rings_down_against_24_modes_where_the_per_mode_estimator_diverges() -> None:
    """In time, through the pure closed loop: the default DVF (G_v = 300) against the 24-mode
    linear plate from an initial deflection diverges with the modal estimate of its design model
    (a pole at 5 kHz in mode (3,5) growing with 66 us) and rings down with
    ``observer_modes = 24``; the analysis says the same of both."""
    truth = PlateParams(n_modes=24, nonlinear=False, pulse_F=0.0, q0=(1e-6, 5e-7) + (0.0,) * 22)
    sizes = {}
    for observer_modes, stop in ((0, 0.0008), (24, 0.1)):
        controller = make_controller("dvf", DESIGN, observer_modes=observer_modes)
        assert LinearLoop(truth, controller, STEP).stable == (observer_modes == 24)
        run = run_closed_loop(PlateModel(truth), controller, stop, STEP)
        sizes[observer_modes] = np.abs(run.q).max(axis=1)
    assert sizes[0][-1] > 10 * sizes[0][0]  # spillover: the run diverges
    # protected: it rings down (the residual modes the control drives decay with their own
    # damping, 0.005: that is the 5e-3 left after 0.1 s)
    assert sizes[24][-1] < 1e-2 * sizes[24][0]


@pytest.mark.parametrize("observer_modes", [0, 6])
def test_the_sensor_low_pass_is_the_butterworth_it_declares(observer_modes: int) -> None:
    """The low-passed readings the estimator corrects with are scipy's Butterworth of the
    declared order and corner (bilinear, prewarped) applied to the sensor samples, with the
    filter settled on the first reading."""
    controller = make_controller("dvf", DESIGN, sensor_lowpass_hz=700.0, sensor_lowpass_order=3,
                                 observer_modes=observer_modes)
    estimator = controller.estimator
    rng = np.random.default_rng(4)
    readings = rng.normal(size=(200, 2)) + 3.0
    filtered = []
    for y in readings:
        estimator.correct(y, STEP)
        filtered.append(estimator.reading)
        estimator.predict(np.zeros(2), np.zeros(2))
    sos = signal.butter(3, 700.0, fs=1 / STEP, output="sos")
    zi = signal.sosfilt_zi(sos)
    for k in range(2):
        reference, _ = signal.sosfilt(sos, readings[:, k], zi=zi * readings[0, k])
        assert np.allclose(np.array(filtered)[:, k], reference, rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("options", [{"observer_modes": 8, "sensor_lowpass_hz": 900.0},
                                     ROLL_OFF])
def test_a_saved_state_continues_bit_identically(options: dict) -> None:
    """The estimator's and the low-pass's states are saved and restored with the controller."""
    first = make_controller("vvec", DESIGN, **options)
    rng = np.random.default_rng(7)
    readings = rng.normal(scale=0.1, size=(60, 2))
    for k in range(30):
        first.step(k * STEP, STEP, readings[k])
    second = make_controller("vvec", DESIGN, **options)
    second.load_state(first.state())
    for k in range(30, 60):
        assert np.array_equal(first.step(k * STEP, STEP, readings[k]),
                              second.step(k * STEP, STEP, readings[k]))


def test_the_default_keeps_the_per_mode_estimator_and_every_estimator_has_the_kernel() -> None:
    """The per-mode estimator by default; the low-passed ones step in the native kernel too
    (their equality with numpy is tests/test_native_kernel.py's)."""
    from fmu_controller.native_laws import KERNEL

    assert isinstance(make_controller("dvf", DESIGN).estimator, ModalEstimator)
    for options in ({"observer_modes": 6}, ROLL_OFF):
        controller = make_controller("dvf", DESIGN, **options)
        assert not isinstance(controller.estimator, ModalEstimator)
        assert (controller.kernel is not None) == KERNEL.available()


TRUTHS = [PlateParams(n_modes=n) for n in (2, 6, 12, 24, 48)] + [
    PlateParams(n_modes=24, E=DESIGN.E * factor) for factor in (0.95, 1.05)] + [
    PlateParams(n_modes=48, zeta=0.002)]


@pytest.mark.parametrize(("law", "gains"), [("dvf", {"G_v": 80.0}), ("vvec", {"K_ds": 30.0})])
def test_the_roll_off_keeps_dvf_and_vvec_stable_against_every_truth_plate(
        law: str, gains: dict) -> None:
    """With the roll-off, DVF at G_v = 80 and VVEC at K_ds = 30 are stable against 2 to 48
    modes, against 24 modes with the stiffness 5 % off either way, and against 48 modes with
    less damping than the design model's; without it, against none of 12 modes or more.
    The damping they add to the two controlled modes against 24 modes is still 5 to 7 times
    the plate's own 0.005."""
    protected = make_controller(law, DESIGN, **gains, **ROLL_OFF)
    bare = make_controller(law, DESIGN, **gains)
    for truth in TRUTHS:
        assert LinearLoop(truth, protected, STEP).stable, truth.n_modes
        if truth.n_modes >= 12:
            assert not LinearLoop(truth, bare, STEP).stable, truth.n_modes
    damping = [row.damping_closed for row in
               LinearLoop(PlateParams(n_modes=24), protected, STEP).mode_damping()[:2]]
    assert min(damping) > 0.025


def test_with_the_roll_off_the_paper_pulse_rings_down_against_the_24_mode_nonlinear_plate(
        ) -> None:
    """In time, on the nonlinear plate of 24 modes with the paper's pulse: DVF (G_v = 80)
    behind the roll-off more than halves the RMS ring-down of mode (1,1) after the release."""
    truth = PlateParams(n_modes=24)
    open_loop = run_closed_loop(PlateModel(truth), None, 1.3, STEP)
    run = run_closed_loop(PlateModel(truth),
                          make_controller("dvf", DESIGN, G_v=80.0, **ROLL_OFF), 1.3, STEP)
    after = open_loop.t > 1.0
    rms = [np.sqrt(np.mean(r.q[after, 0] ** 2)) for r in (run, open_loop)]
    assert rms[0] < 0.5 * rms[1]


def test_the_roll_off_estimate_has_no_lag_at_the_controlled_modes() -> None:
    """On the design model (nonlinear, the paper's pulse), the estimate of mode (1,1) behind
    the 200 Hz low-pass follows the mode within 1 % (q) and 2 % (q') RMS over the ring-down,
    where the low-passed reading itself is 10 % off (its lag at 107 Hz): the model removes the
    lag. The price is the first 20 ms after the release: the load's step reaches the estimate
    through the low-pass, so those are left out."""
    run = run_closed_loop(PlateModel(DESIGN),
                          make_controller("dvf", DESIGN, G_v=80.0, **ROLL_OFF), 1.4, STEP)
    ring_down = run.t > 1.02
    q, qd = run.q[ring_down, 0], run.qd[ring_down, 0]

    def relative(error: np.ndarray, signal_: np.ndarray) -> float:
        return float(np.sqrt(np.mean(error**2) / np.mean(signal_**2)))

    assert relative(run.q_hat[ring_down, 0] - q, q) < 0.01
    assert relative(run.qd_hat[ring_down, 0] - qd, qd) < 0.02
    sos = signal.butter(4, 200.0, fs=1 / STEP, output="sos")
    modal = make_controller("dvf", DESIGN).estimator.filter
    low_passed = signal.sosfilt(sos, run.v_sens @ modal.T, axis=0)[ring_down, 0]
    assert relative(low_passed - q, q) > 0.1


@pytest.mark.parametrize(("options", "named"), [
    ({"observer_modes": 1}, "observer_modes"),
    ({"observer_modes": 97}, "observer_modes"),
    ({"sensor_lowpass_hz": -1.0}, "sensor_lowpass_hz"),
    ({"sensor_lowpass_order": 9}, "sensor_lowpass_order")])
def test_bad_settings_are_refused_by_name(options: dict, named: str) -> None:
    with pytest.raises(ParameterError, match=named):
        make_controller("dvf", DESIGN, **options)


@pytest.mark.parametrize("observer_modes", [0, 6])
def test_a_low_pass_above_the_nyquist_frequency_is_refused_at_the_step(
        observer_modes: int) -> None:
    controller = make_controller("dvf", DESIGN, sensor_lowpass_hz=6000.0,
                                 observer_modes=observer_modes)
    with pytest.raises(ParameterError, match="sensor_lowpass_hz.*Nyquist frequency"):
        controller.step(0.0, STEP, np.zeros(2))


@pytest.mark.parametrize("order", range(1, 9))
def test_the_butterworth_is_scipys(order: int) -> None:
    """The project's digital Butterworth (written out so the FMUs need not import
    scipy.signal) has scipy's frequency response, for every allowed order and corners from
    50 Hz to near the Nyquist frequency."""
    w = np.linspace(1e-3, np.pi, 200)
    for corner in (50.0, 200.0, 1000.0, 4000.0):
        a, b, c, d = butterworth(order, corner, STEP)
        ours = np.array([(c @ np.linalg.solve(np.exp(1j * x) * np.eye(order) - a, b) + d)[0, 0]
                         for x in w])
        _, theirs = signal.sosfreqz(signal.butter(order, corner, fs=1 / STEP, output="sos"),
                                    worN=w)
        assert np.abs(ours - theirs).max() < 1e-10, corner
