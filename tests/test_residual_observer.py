"""The residual-mode observer (``observer_modes``, ``sensor_lowpass_hz``): spillover protection
by a Kalman filter whose model has the modes the controller does not control."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from cosim.frf import LinearLoop, LinearPlate
from fmu_controller import make_controller, run_closed_loop
from fmu_controller.estimator import ModalEstimator, ResidualModeObserver
from fmu_plate import PlateModel, PlateParams
from fmu_runtime.errors import ParameterError

STEP = 1e-4
DESIGN = PlateParams()  # the controllers' 2-mode design model


def sorted_poles(values: np.ndarray) -> np.ndarray:
    return np.sort_complex(np.round(values, 9))


@pytest.mark.parametrize("options", [{"observer_modes": 24},
                                     {"observer_modes": 12, "sensor_lowpass_hz": 800.0}])
def test_on_the_plate_it_models_the_loop_has_the_separated_poles(options: dict) -> None:
    """Against the plate the observer models, DVF's closed-loop poles are those of the plate
    with the controlled modes' velocities fed back exactly (computed here from the plate's
    sampled model alone), plus the observer's error poles and the low-pass's own poles: the
    separation principle, which is what makes the loop stable however strongly the law drives
    the residual modes."""
    n_model = options["observer_modes"]
    truth = PlateParams(n_modes=n_model)
    controller = make_controller("dvf", DESIGN, **options)
    assert isinstance(controller.estimator, ResidualModeObserver)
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
    assert np.allclose(sorted_poles(loop.poles()), sorted_poles(expected), atol=1e-7)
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


def test_the_sensor_low_pass_is_the_butterworth_it_declares() -> None:
    """The low-passed readings the observer corrects with are scipy's Butterworth of the
    declared order and corner (bilinear, prewarped) applied to the sensor samples, with the
    filter settled on the first reading."""
    controller = make_controller("dvf", DESIGN, sensor_lowpass_hz=700.0, sensor_lowpass_order=3)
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


def test_a_saved_state_continues_bit_identically() -> None:
    """The observer's and the low-pass's states are saved and restored with the controller."""
    options = {"observer_modes": 8, "sensor_lowpass_hz": 900.0}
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


def test_the_default_keeps_the_per_mode_estimator_and_its_native_kernel() -> None:
    assert isinstance(make_controller("dvf", DESIGN).estimator, ModalEstimator)
    protected = make_controller("dvf", DESIGN, observer_modes=6)
    assert protected.kernel is None  # the residual-mode observer runs in numpy


@pytest.mark.parametrize(("options", "named"), [
    ({"observer_modes": 1}, "observer_modes"),
    ({"observer_modes": 97}, "observer_modes"),
    ({"sensor_lowpass_hz": -1.0}, "sensor_lowpass_hz"),
    ({"sensor_lowpass_order": 9}, "sensor_lowpass_order")])
def test_bad_settings_are_refused_by_name(options: dict, named: str) -> None:
    with pytest.raises(ParameterError, match=named):
        make_controller("dvf", DESIGN, **options)


def test_a_low_pass_above_the_nyquist_frequency_is_refused_at_the_step() -> None:
    controller = make_controller("dvf", DESIGN, sensor_lowpass_hz=6000.0)
    with pytest.raises(ParameterError, match="sensor_lowpass_hz.*Nyquist frequency"):
        controller.step(0.0, STEP, np.zeros(2))
