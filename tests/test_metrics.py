"""Vibration metrics of a run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.metrics import settling_time


def test_settling_time_needs_the_signal_to_stay_settled() -> None:
    t = np.linspace(0.0, 1.0, 10001)
    ringing = np.sin(2 * np.pi * 50 * t)  # never settles, but ends at zero
    assert settling_time(t, ringing, 0.1) == math.inf
    decaying = np.exp(-20 * t) * np.sin(2 * np.pi * 50 * t)
    assert settling_time(t, decaying, 0.05) == pytest.approx(math.log(20) / 20, abs=0.01)


def test_a_run_beyond_ten_plate_thicknesses_is_diverged_at_the_crossing() -> None:
    from cosim.results import Results, divergence, run_metrics
    from cosim.scenarios import SCENARIOS

    t = np.linspace(0.0, 5.0, 5001)
    h = 3e-3
    growing = 1e-3 * np.exp(t)  # crosses 10 h = 0.03 m at t = ln 30
    columns = {"plate.q[1]": 1e-4 * np.sin(t), "plate.q[2]": growing,
               "ctrl.v_act[1]": np.zeros_like(t)}
    meta = {"plate_h": h, "patch_h": 0.25e-3, "modes": [[1, 1], [2, 1]]}
    found = divergence(Results(t, columns, {}, meta))
    assert found is not None and found["mode"] == [2, 1]
    assert found["time_s"] == pytest.approx(np.log(30.0), abs=1e-3)
    metrics = run_metrics(Results(t, columns, {}, meta), None, SCENARIOS["impulse"])
    assert metrics["diverged"] == found and metrics["attenuation_dB"] is None
    # The same run kept under 10 h is measured as usual.
    columns["plate.q[2]"] = np.minimum(growing, 9 * h)
    assert divergence(Results(t, columns, {}, meta)) is None
    # Without the plate's thickness only the voltage can tell.
    assert divergence(Results(t, {**columns, "plate.q[2]": growing}, {}, {})) is None
    # A voltage that grows beyond 100 kV/mm diverges where it crosses; one that starts there
    # and decays (a large-amplitude run of an idealised actuator) does not.
    rising = {**columns, "ctrl.v_act[1]": 10.0 * np.exp(2 * t)}  # 25 kV at t = ln(2500)/2
    found = divergence(Results(t, rising, {}, {"patch_h": 0.25e-3}))
    assert found is not None and found["time_s"] == pytest.approx(np.log(2500) / 2, abs=1e-3)
    decaying = {**columns, "ctrl.v_act[1]": 3e5 * np.exp(-5 * t)}
    assert divergence(Results(t, decaying, {}, {"patch_h": 0.25e-3})) is None
    # Nor does a steady demand beyond it under a load that starts late in the run.
    late_load = {**columns, "ctrl.v_act[1]": np.where(t >= 4.0, 5e4 * (1 - np.exp(-50 * (t - 4))),
                                                      0.0)}
    assert divergence(Results(t, late_load, {}, {"patch_h": 0.25e-3})) is None
    # A blow-up late in a run, to 1e10 times the demand before it, still is divergence.
    blow_up = {**columns, "ctrl.v_act[1]": 100.0 * np.sin(t) + np.where(
        t > 4.8, 1e12 * np.exp(50 * (t - 5.0)), 0.0)}
    assert divergence(Results(t, blow_up, {}, {"patch_h": 0.25e-3})) is not None


def test_a_runaway_held_by_the_cubic_stiffening_is_diverged_not_an_amplification() -> None:
    """A loop unstable at once (static divergence), its amplitude held under ten thicknesses by
    the plate's stiffening and its voltage at megavolts from the start: diverged where it first
    asked for 100 kV/mm, although neither the amplitude nor the voltage grew over the run."""
    from cosim.results import Results, run_metrics
    from cosim.scenarios import SCENARIOS

    t = np.linspace(0.0, 1.0, 1001)
    meta = {"plate_h": 3e-3, "patch_h": 0.25e-3, "modes": [[1, 1], [2, 1]]}
    held = 2e-3 * (1 - np.exp(-200 * t))  # 2 mm: under 10 h
    volts = 5e6 * (1 - np.exp(-200 * t))
    open_loop = Results(t, {"plate.q[1]": 1e-5 * np.sin(600 * t), "plate.q[2]": 0 * t}, {}, meta)
    ran_away = Results(t, {"plate.q[1]": held, "plate.q[2]": 0 * t, "ctrl.v_act[1]": volts},
                       {}, meta)
    metrics = run_metrics(ran_away, open_loop, SCENARIOS["impulse"])
    assert metrics["attenuation_dB"] is None and metrics["diverged"]["mode"] == [1, 1]
    assert metrics["diverged"]["time_s"] == pytest.approx(np.log(5e6 / (5e6 - 2.5e4)) / 200,
                                                          abs=1e-3)
    # The same megavolts with the vibration attenuated (a steady load's demand) are measured.
    steady = Results(t, {"plate.q[1]": 1e-6 * np.sin(600 * t), "plate.q[2]": 0 * t,
                         "ctrl.v_act[1]": volts}, {}, meta)
    metrics = run_metrics(steady, open_loop, SCENARIOS["impulse"])
    assert "diverged" not in metrics and metrics["attenuation_dB"] < 0
