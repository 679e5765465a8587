"""The sigma modification's leakage rate ``sigma_leak`` (1/s): a weight without a driver decays
toward its start with the time constant 1/sigma_leak, the same for both weight sets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_controller import make_controller
from fmu_controller.laws import DRIFT_SIGMA
from fmu_controller.native_laws import KERNEL as LAW_KERNEL
from fmu_plate import PlateParams

STEP = 1e-4


def free_decay(law: str, native: bool, sigma_leak: float,
               duration: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(t, |W_eta|, |W_M - W_M(0)|) after every step of a run from perturbed weights without
    an adaptation term (Q_eta = Q_M = 0: whatever the driver, only the leak moves them)."""
    controller = make_controller(law, PlateParams(), drift=DRIFT_SIGMA, sigma_leak=sigma_leak,
                                 Q_eta=0.0, Q_M=0.0)
    if not native:
        controller.kernel = None
    assert (controller.kernel is not None) == native
    rng = np.random.default_rng(4)
    state = controller.state()
    start = np.array(state["law"]["w_m"])
    state["law"]["w_eta"] = rng.normal(size=np.shape(state["law"]["w_eta"])).tolist()
    w_m = start.copy()
    # on T_0 = 1 and upward on the diagonal, so M^ stays above the floor of the BSC law
    w_m[0] += np.abs(rng.normal(size=w_m.shape[1]))
    state["law"]["w_m"] = w_m.tolist()
    controller.load_state(state)
    steps = round(duration / STEP)
    eta, mass = np.empty(steps), np.empty(steps)
    sensors = 0.1 * rng.normal(size=(steps, controller.n_patches))
    for k in range(steps):
        controller.step(k * STEP, STEP, sensors[k])
        eta[k] = np.linalg.norm(controller.w_eta)
        mass[k] = np.linalg.norm(controller.w_m - start)
    return STEP * np.arange(1, steps + 1), eta, mass


def time_constant(t: np.ndarray, size: np.ndarray) -> float:
    """The time constant of a log-linear fit of a decaying size."""
    slope = np.polyfit(t, np.log(size), 1)[0]
    return -1.0 / float(slope)


NATIVE = [False, *([True] if LAW_KERNEL.available() else [])]


@pytest.mark.parametrize("native", NATIVE)
@pytest.mark.parametrize("law", ["vvec", "bsc"])  # BSC's M^ leaks toward its nominal start
def test_weights_without_adaptation_decay_with_time_constant_one_over_sigma_leak(
        law: str, native: bool) -> None:
    """Both weight sets decay at the rate sigma_leak even with Q_eta = Q_M = 0 (a leak that
    scaled with the adaptation gains would not move them at all)."""
    sigma_leak = 4.0  # 1/s, not the default
    t, eta, mass = free_decay(law, native, sigma_leak, 1.0)
    for size in (eta, mass):
        assert size[-1] < 0.05 * size[0]  # it did decay, by e^-4
        assert time_constant(t, size) == pytest.approx(1.0 / sigma_leak, rel=0.01)
        # and against the closed form exp(-sigma_leak t) point by point
        expected = size[0] * np.exp(-sigma_leak * (t - t[0]))
        assert np.allclose(size, expected, rtol=0.01)


def test_sigma_leak_is_a_rate_in_the_gain_metadata() -> None:
    from fmu_controller.laws import FatGains
    from fmu_runtime.parameters import declaration

    assert declaration(FatGains, "sigma_leak").unit == "1/s"
    with pytest.raises(ValueError, match="'sigma_leak'.*1/s"):
        make_controller("vvec", PlateParams(), sigma_leak=-1.0)
    assert math.isfinite(FatGains().sigma_leak)
