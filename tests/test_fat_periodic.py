"""Where FAT earns its keep: a periodic load, FAT-VVEC as a repetitive controller."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.cli.run_commands import law_settings
from cosim.metrics import attenuation_db, rms, window_mask
from cosim.scenarios import SCENARIOS
from fmu_controller import make_controller, run_closed_loop
from fmu_plate import PlateModel

STEP = 1e-4
REPETITIVE = {"Lambda": 200.0, "Q_eta": 3e4, "fat_n": 30}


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


def test_periodic_scenarios_set_the_fat_window_unless_the_user_does() -> None:
    periodic, paper = SCENARIOS["periodic"], SCENARIOS["paper"]
    window = f"ctrl.period={periodic.period!r}"
    assert periodic.assignments("vvec", ["K_ds=100"])[-1] == window
    assert window in periodic.assignments("bsc")
    for user in (["ctrl.fat_window=0.5"], ["ctrl.period=0.1"], ["fat_mapping=0"]):
        assert not any(a.startswith("ctrl.period=" + repr(periodic.period))
                       for a in periodic.assignments("vvec", user))
    assert not any("period" in a for a in periodic.assignments("dvf"))
    assert not any("period" in a for a in periodic.assignments(None))
    assert not any("period" in a for a in paper.assignments("vvec"))


def test_compare_routes_a_law_prefixed_setting_to_that_law_only() -> None:
    labels = ["vvec", "dvf"]
    assert law_settings(["K_ds=100"], "vvec", labels) == ["K_ds=100"]
    assert law_settings(["vvec.fat_window=0.5"], "vvec", labels) == ["ctrl.fat_window=0.5"]
    assert law_settings(["vvec.Q_eta=3e4"], "dvf", labels) == []


def test_a_sweep_gives_the_fat_laws_the_periodic_window(fmu_dir: Path) -> None:
    from cosim.study import SweepSpec, plan

    spec = SweepSpec(controllers=("vvec", "dvf"), scenarios=("periodic",), samples=1,
                     fixed=("Q_eta=100",), fmu_dir=fmu_dir)
    runs, _ = plan(spec)
    by_label = {run.controller: run.assignments for run in runs}
    window = f"ctrl.period={SCENARIOS['periodic'].period!r}"
    assert window in by_label["vvec"]
    assert not any("period" in a for a in by_label["dvf"])
    user = SweepSpec(controllers=("vvec",), scenarios=("periodic",), samples=1,
                     fixed=("ctrl.fat_window=0.5",), fmu_dir=fmu_dir)
    assert not any(a.startswith("ctrl.period") for a in plan(user)[0][-1].assignments)
    varied = SweepSpec(controllers=("vvec",), scenarios=("periodic",), samples=2,
                       vary=("ctrl.fat_window=0.02:0.2",), fmu_dir=fmu_dir)
    windows = [run.assignments for run in plan(varied)[0] if run.controller == "vvec"]
    assert len(windows) == 2 and not any(a.startswith("ctrl.period") for w in windows for a in w)


def test_the_pure_controller_of_a_periodic_scenario_gets_its_window() -> None:
    periodic = SCENARIOS["periodic"]
    vvec = periodic.controller("vvec")
    assert vvec.gains.period == periodic.period and vvec.basis.window == periodic.period
    assert periodic.controller("vvec", fat_window=0.5).basis.window == 0.5
    assert periodic.controller("dvf").gains == SCENARIOS["paper"].controller("dvf").gains
    assert SCENARIOS["paper"].controller("vvec").gains.period == 0.0


@pytest.mark.slow  # eight 1 s closed loops
def test_repetitive_fat_vvec_leads_by_15_db_and_by_10_at_dvfs_peak_voltage() -> None:
    scenario = SCENARIOS["periodic"]
    params, force = scenario.plate_params(), scenario.f_ext()

    def run(law: str, **gains: float) -> tuple[float, float]:
        result = run_closed_loop(PlateModel(params), make_controller(law, params, **gains),
                                 scenario.stop_time, STEP, force)
        return attenuation_db(rms(result.q[mask]), reference), float(np.abs(result.v_act).max())

    open_loop = run_closed_loop(PlateModel(params), None, scenario.stop_time, STEP, force)
    mask = window_mask(open_loop.t, scenario.window_start)
    reference = rms(open_loop.q[mask])
    fat, fat_volts = run("vvec", period=scenario.period, **REPETITIVE)
    dvf, _ = run("dvf")
    pd, _ = run("vvec", Lambda=200.0, Q_eta=0.0, Q_M=0.0)
    assert fat - dvf < -15.0
    assert fat - pd < -15.0
    # DVF at its highest stable gain tried (it diverges at 1.7e4) spends less than the
    # unclipped FAT-VVEC: its peak voltage levels off near 466 V.
    strong_dvf, strong_volts = run("dvf", G_v=1.6e4)
    with pytest.raises(FloatingPointError):
        run("dvf", G_v=1.7e4)
    assert strong_volts < fat_volts
    # Equal effort: FAT-VVEC held at DVF's peak voltage by v_max, with either adaptation under
    # the limit (12.3 and 11.7 dB measured).
    for mode in (0, 1):
        held, held_volts = run("vvec", period=scenario.period, v_max=strong_volts,
                               saturation_adaptation=mode, **REPETITIVE)
        assert held_volts <= strong_volts
        assert held - strong_dvf < -10.0, (mode, held, strong_dvf)
