"""Where FAT earns its keep: a periodic load, FAT-VVEC as a repetitive controller."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.cli import law_settings
from cosim.metrics import attenuation_db, rms, window_mask
from cosim.scenarios import SCENARIOS
from fmu_controller import make_controller, run_closed_loop
from fmu_plate import PlateModel

STEP = 1e-4
REPETITIVE = {"Lambda": 300.0, "Q_eta": 3e4, "fat_n": 30}


def test_periodic_scenario_has_harmonics_1_3_5_with_the_third_at_resonance() -> None:
    scenario = SCENARIOS["periodic"]
    f1 = PlateModel(scenario.plate_params().with_(nonlinear=False)).omega[0] / (2 * np.pi)
    assert [k for k, _ in scenario.harmonics] == [1, 3, 5]
    assert 3 / scenario.period == pytest.approx(f1, rel=1e-12)
    force = scenario.f_ext()
    t = np.arange(4000) * STEP
    values = np.array([force(x) for x in t])
    w = 2 * np.pi / scenario.period
    basis = np.column_stack([np.sin(k * w * t) for k in range(1, 8)])
    amplitudes = np.linalg.lstsq(basis, values, rcond=None)[0]
    assert np.allclose(amplitudes, [1.0, 0, 0.1, 0, 0.5, 0, 0], atol=1e-9)
    assert SCENARIOS["sine"].period == pytest.approx(1 / SCENARIOS["sine"].sine_frequency)


def test_compare_sets_the_fat_window_from_the_period_unless_the_user_does() -> None:
    periodic, paper = SCENARIOS["periodic"], SCENARIOS["paper"]
    labels = ["vvec", "dvf"]
    assert law_settings(["K_ds=100"], "vvec", labels, periodic) == [
        f"ctrl.period={periodic.period!r}", "K_ds=100"]
    assert law_settings(["vvec.fat_window=0.5"], "vvec", labels, periodic) == [
        "ctrl.fat_window=0.5"]
    assert law_settings(["vvec.Q_eta=3e4"], "dvf", labels, periodic) == []
    assert law_settings([], "dvf", labels, periodic) == []
    assert law_settings([], "vvec", labels, paper) == []


@pytest.mark.slow  # five 1 s closed loops
def test_repetitive_fat_vvec_beats_dvf_and_its_pd_part_by_15_db() -> None:
    scenario = SCENARIOS["periodic"]
    params, force = scenario.plate_params(), scenario.f_ext()

    def run(law: str, **gains: float) -> tuple[float, float]:
        result = run_closed_loop(PlateModel(params), make_controller(law, params, **gains),
                                 scenario.stop_time, STEP, force)
        return rms(result.q[mask]), float(np.abs(result.v_act).max())

    open_loop = run_closed_loop(PlateModel(params), None, scenario.stop_time, STEP, force)
    mask = window_mask(open_loop.t, scenario.window_start)
    reference = rms(open_loop.q[mask])
    fat, fat_volts = run("vvec", period=scenario.period, **REPETITIVE)
    dvf, _ = run("dvf")
    pd, _ = run("vvec", Lambda=300.0, Q_eta=0.0, Q_M=0.0)
    strong_dvf, strong_volts = run("dvf", G_v=1.5e4)
    fat_db = attenuation_db(fat, reference)
    assert fat_db - attenuation_db(dvf, reference) < -15.0
    assert fat_db - attenuation_db(pd, reference) < -15.0
    # DVF at 50 times its gain (close to its stability limit near G_v = 3e4) spends less
    # voltage than FAT-VVEC and is still clearly worse.
    assert strong_volts < fat_volts
    assert fat_db - attenuation_db(strong_dvf, reference) < -8.0
