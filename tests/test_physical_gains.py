"""Gains in physical terms: the requested damping ratio and adaptation time constant come out
in simulation (the pure closed loop on the nonlinear plate), within 10 %."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_controller import make_controller, run_closed_loop
from fmu_controller.basis import RESTART
from fmu_plate import PlateModel, PlateParams

STEP = 1e-4


def decay_damping(signal: np.ndarray, skip: int = 1, count: int = 6) -> float:
    """Damping ratio from the logarithmic decrement of successive positive peaks."""
    inner = signal[1:-1]
    peaks = np.nonzero((inner > signal[:-2]) & (inner >= signal[2:]) & (inner > 0))[0] + 1
    values = signal[peaks][skip: skip + count + 1]
    delta = math.log(values[0] / values[-1]) / (len(values) - 1)
    return delta / math.sqrt(4 * math.pi**2 + delta**2)


@pytest.mark.parametrize("law", ["vvec", "dvf", "dob"])
@pytest.mark.parametrize("mode", [0, 1])
def test_zeta_add_gives_the_requested_damping(law: str, mode: int) -> None:
    q0 = [0.0, 0.0]
    q0[mode] = 1e-5
    params = PlateParams(pulse_F=0.0, q0=tuple(q0))
    zeta_add = 0.08
    controller = make_controller(law, params, zeta_add=zeta_add)
    result = run_closed_loop(PlateModel(params), controller, 0.12, STEP)
    measured = decay_damping(result.q[:, mode]) - params.zeta
    assert measured == pytest.approx(zeta_add, rel=0.10), (law, mode, measured)
    # The raw gain would give another damping: the option is applied.
    raw = make_controller(law, params)
    assert not np.allclose(getattr(controller, "k_ds" if law == "vvec" else "g_v"),
                           getattr(raw, "k_ds" if law == "vvec" else "g_v"))


def quasi_static_time_constant(law: str, **gains: float) -> float:
    """1 N step at the centre; the time constant of the decay of the mode-1 deflection the
    integral action removes, from a fit of log |q| averaged over 10 ms blocks."""
    params = PlateParams(pulse_F=1.0, pulse_T=100.0)
    controller = make_controller(law, params, **gains)
    stop = 1.2
    q = run_closed_loop(PlateModel(params), controller, stop, STEP).q[:-1, 0]
    blocks = q.reshape(-1, 100).mean(axis=1)
    t = (np.arange(len(blocks)) + 0.5) * 0.01
    keep = t > 0.15
    slope = np.polyfit(t[keep], np.log(np.abs(blocks[keep])), 1)[0]
    return -1.0 / slope


@pytest.mark.parametrize("law, tau, gains", [
    ("vvec", 0.3, {"fat_n": 1, "fat_window": 0.01}),
    ("vvec", 0.3, {"fat_n": 3, "fat_window": 0.02}),
    ("vvec", 1.0, {"fat_window": 0.05}),
    ("bsc", 0.3, {"fat_n": 3, "fat_window": 0.02}),
])
def test_adapt_time_gives_the_requested_time_constant(law: str, tau: float, gains: dict) -> None:
    """Settings whose linearized loop is stable (15 basis terms at tau = 0.3 s are not: see the
    warnings' tests)."""
    from cosim.frf import LinearLoop

    linear = PlateParams(nonlinear=False)
    assert LinearLoop(linear, make_controller(law, linear, adapt_time=tau, **gains), STEP).stable
    measured = quasi_static_time_constant(law, adapt_time=tau, **gains)
    assert measured == pytest.approx(tau, rel=0.10), (law, gains, measured)


def test_paper_gains_have_a_time_constant_far_beyond_the_run() -> None:
    """Q_eta = 75: the mapping's inverse says hundreds of seconds (inert in a 2 s run)."""
    from fmu_controller.laws import adaptation_time

    controller = make_controller("vvec", PlateParams())
    assert adaptation_time(controller) > 100.0
    fast = make_controller("vvec", PlateParams(), adapt_time=0.3, fat_window=0.02, fat_n=3)
    assert adaptation_time(fast) == pytest.approx(0.3, rel=1e-6)


def test_period_selects_the_restarted_window() -> None:
    controller = make_controller("vvec", PlateParams(), period=0.0123)
    assert controller.basis.mapping == RESTART and controller.basis.window == 0.0123


@pytest.mark.parametrize("law, gains, message", [
    ("vvec", {"zeta_add": 1.5}, "'zeta_add' must be in \\[0, 1\\)"),
    ("dvf", {"zeta_add": -0.1}, "'zeta_add' must be in \\[0, 1\\)"),
    ("vvec", {"zeta_add": 0.001}, "'zeta_add' = 0.001 is below what the robust term"),
    ("vvec", {"adapt_time": 0.02, "fat_window": 0.001}, "'adapt_time' = 0.02 s is too short"),
    ("vvec", {"adapt_time": 1.0}, "'adapt_time' = 1 s is shorter than 5 periods"),
    ("fbl", {"adapt_time": 5.0, "fat_window": 0.2}, "must exceed 20 s"),
    ("vvec", {"adapt_time": -1.0}, "'adapt_time' must be >= 0"),
    ("bsc", {"period": -0.01}, "'period' must be >= 0"),
])
def test_physical_gains_are_checked(law: str, gains: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        make_controller(law, PlateParams(), **gains)


@pytest.mark.parametrize("scenario", ["amplitude-0.5", "amplitude-1"])
def test_zeta_add_at_the_papers_amplitudes_holds_or_is_warned_with_what_it_delivers(
        scenario: str) -> None:
    """At W/h = 0.5 and 1 FAT-VVEC's robust term saturates: the share of zeta_add it was given
    is lost, and the advice says so before the run, with the damping delivered (within 15 % of
    the measured decay); with kappa = 0 the whole zeta_add is in K_ds and holds (within 15 %),
    without a warning."""
    import re

    from cosim.advice import damping_shortfall
    from cosim.scenarios import SCENARIOS

    params = SCENARIOS[scenario].plate_params()
    base = params.zeta if isinstance(params.zeta, float) else params.zeta[0]

    def measured(**gains: float) -> float:
        controller = make_controller("vvec", params, zeta_add=0.1, **gains)
        result = run_closed_loop(PlateModel(params), controller, 0.2, STEP)
        return decay_damping(result.q[:, 0]) - base

    [warning] = damping_shortfall(params, make_controller("vvec", params, zeta_add=0.1))
    predicted = float(re.search(r"damping ratio of about ([0-9.e-]+)", warning).group(1))
    assert "mode (1,1)" in warning and "kappa = 0" in warning
    assert predicted == pytest.approx(measured(), rel=0.15) and predicted < 0.085
    assert measured(kappa=0.0) == pytest.approx(0.1, rel=0.15)
    assert damping_shortfall(params, make_controller("vvec", params, zeta_add=0.1,
                                                     kappa=0.0)) == []
    small = params.with_(q0=(1e-5, 0.0))  # inside the boundary layer: no warning
    assert damping_shortfall(small, make_controller("vvec", small, zeta_add=0.1)) == []


def decay_crossings(law: str, params: PlateParams, fraction: float, **gains: float) -> float:
    """The simulated time the mode-1 deflection under the plate's held pulse takes to fall from
    ``fraction`` of its peak to fraction / e of it (10 ms block means)."""
    controller = make_controller(law, params, **gains)
    q = run_closed_loop(PlateModel(params), controller, 4.0, STEP).q[:-1, 0]
    blocks = np.abs(q.reshape(-1, 100).mean(axis=1))
    peak = int(np.argmax(blocks))
    after = blocks[peak:]
    start = np.flatnonzero(after < fraction * after[0])[0]
    end = np.flatnonzero(after < fraction * after[0] / np.e)[0]
    return 0.01 * float(end - start)


@pytest.mark.parametrize("force, depth", [(1000.0, 0.6), (3000.0, 1.07)])
def test_adapt_time_at_the_papers_amplitudes_is_warned_with_what_it_delivers(
        force: float, depth: float) -> None:
    """A held pulse that deflects the plate to W/h = 0.6 and 1.07: the cubic stiffening slows
    the integral action (the same adapt_time delivers 1.4 and 2.2 s for 1 s); the advice says
    so before the run, with a decay time that the nonlinear simulation reproduces within 10 %;
    the paper's 10 N pulse gets no warning. With the default projection bound the larger load
    cannot be cancelled at all, and that is warned too."""
    import re

    from cosim.advice import adaptation_shortfall, quasi_static_decay

    gains = {"adapt_time": 1.0, "fat_window": 0.05, "w_max": 1e5}
    params = PlateParams(pulse_F=force, pulse_T=100.0)
    controller = make_controller("vvec", params, **gains)
    mode, w_over_h, seconds = quasi_static_decay(params, controller, fraction=0.8)
    assert mode == 0 and w_over_h == pytest.approx(depth, abs=0.02)
    assert seconds == pytest.approx(decay_crossings("vvec", params, 0.8, **gains), rel=0.10)
    [warning] = adaptation_shortfall(params, controller)
    stated = float(re.search(r"about ([0-9.]+) s to fall", warning).group(1))
    assert stated == pytest.approx(quasi_static_decay(params, controller)[2], rel=5e-3)
    assert stated > 1.3 and f"W/h = {depth:.2f}" in warning
    # on the linear plate, and under the paper's pulse, adapt_time holds: no warning
    linear = params.with_(nonlinear=False)
    assert adaptation_shortfall(linear, make_controller("vvec", linear, **gains)) == []
    assert quasi_static_decay(linear, make_controller("vvec", linear, **gains))[2] == \
        pytest.approx(1.0, rel=1e-3)
    paper = PlateParams()
    assert adaptation_shortfall(paper, make_controller("vvec", paper, **gains)) == []
    capped = [w for w in adaptation_shortfall(params, make_controller(
        "vvec", params, **{**gains, "w_max": 1e3})) if "w_max" in w]
    assert bool(capped) == (force > 1e3)
