"""The one-line warnings before a run fire when they should, and not otherwise; what they claim
holds in simulation."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.advice import peak_voltage, pre_run_warnings
from cosim.cli import main as cli
from cosim.scenarios import SCENARIOS
from fmu_controller import make_controller, run_closed_loop
from fmu_plate import PlateModel

STEP = 1e-4
PAPER = SCENARIOS["paper"]


def warnings_for(law: str, stop_time: float = 2.0, **gains: float) -> list[str]:
    params = PAPER.plate_params()
    return pre_run_warnings(params, make_controller(law, params, **gains), stop_time, STEP)


def test_paper_gains_warn_of_inert_adaptation_and_kilovolts() -> None:
    found = warnings_for("vvec")
    assert len(found) == 2
    assert found[0].startswith("adaptation inert: its time constant is 250 s for a 2 s run")
    assert found[1].startswith("peak voltage 137") and "field limit 250 V" in found[1]


def test_no_warning_for_a_gentle_dvf() -> None:
    """G_v = 30 N s/m (zeta_add about 0.03) stays under 250 V; DVF does not adapt."""
    assert warnings_for("dvf", G_v=30.0) == []


def test_an_adaptation_fast_enough_for_the_run_is_not_inert() -> None:
    found = warnings_for("vvec", stop_time=2.0, adapt_time=0.5, fat_window=0.02, fat_n=3,
                         E_max=1e9)
    assert found == []


def test_the_field_limit_follows_e_max_and_the_patch_thickness() -> None:
    found = warnings_for("dvf", E_max=2e6)
    assert len(found) == 1 and "field limit 500 V (2 kV/mm, E_max" in found[0]
    assert warnings_for("dvf", E_max=1e7) == []  # 2.5 kV allowed: 1.2 kV needed is fine


def test_peak_voltage_estimate_matches_the_nonlinear_closed_loop() -> None:
    params = PAPER.plate_params()
    for law in ("dvf", "vvec", "ppf"):
        estimate = peak_voltage(params, make_controller(law, params), 2.0, STEP)
        run = run_closed_loop(PlateModel(params), make_controller(law, params), 2.0, STEP)
        assert estimate == pytest.approx(np.abs(run.v_act).max(), rel=0.05), law


@pytest.mark.parametrize("law, gains", [("dvf", {"G_v": 3e4}),
                                        ("vvec", {"adapt_time": 0.3, "fat_window": 0.01})])
def test_unstable_gains_are_flagged_and_do_diverge(law: str, gains: dict) -> None:
    found = warnings_for(law, **gains)
    assert len(found) >= 1 and found[-1].startswith("unstable against this plate")
    # The linear plate (the cubic terms would shrink the integrator's substeps as it grows):
    # the voltage grows past 1e5 V within 2 s. The FAT case grows in mode (2,1), which the
    # centre load does not excite: a 1 nm start seeds it, so the outcome does not hang on
    # rounding noise (which differs between the kernel and numpy).
    params = PAPER.plate_params().with_(nonlinear=False, q0=(0.0, 1e-9))
    plate, controller = PlateModel(params), make_controller(law, params, **gains)
    x = plate.initial_state()
    peak = 0.0
    for k in range(20000):
        v = controller.step(k * STEP, STEP, plate.sensor_voltages(x))
        peak = max(peak, float(np.abs(v).max()))
        if peak > 1e5:
            break
        x = plate.step(x, k * STEP, STEP, v)
    assert peak > 1e5


def test_stable_neighbours_are_not_flagged() -> None:
    assert not any("stable range" in w for w in warnings_for("dvf", G_v=3e3))
    assert not any("stable range" in w for w in warnings_for(
        "vvec", adapt_time=0.3, fat_window=0.01, fat_n=1))


def test_the_cli_prints_the_warnings_before_the_run(fmu_dir: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture) -> None:
    assert cli(["run", "--controller", "vvec", "--stop-time", "0.05", "--fmus", str(fmu_dir),
                "--out", str(tmp_path), "--quiet"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert sum(line.startswith("warning: vvec: adaptation inert") for line in err) == 1
    assert cli(["run", "--controller", "dvf", "--set", "G_v=30", "--stop-time", "0.05",
                "--fmus", str(fmu_dir), "--out", str(tmp_path), "--quiet"]) == 0
    err = capsys.readouterr().err.splitlines()
    assert not any(line.startswith("warning: dvf:") for line in err), err  # no advice
    # ... only the note that 0.05 s ends before the paper scenario's metric window opens
    assert len(err) == 1 and "ends before scenario 'paper' starts measuring" in err[0], err


@pytest.mark.slow  # simulates a 60 s run once in full, for the comparison
def test_the_advice_simulates_only_until_the_peak_can_show_not_the_whole_run(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """On a 60 s paper run the peak estimate simulates the pulse and the settling of the
    slowest closed-loop pole, a small fraction of the run, and finds the same peak."""
    from cosim.frf import LinearLoop

    simulated: list[int] = []
    original = LinearLoop.simulate

    def counting(self: LinearLoop, force: np.ndarray, *args: object) -> np.ndarray:
        simulated.append(len(force))
        return original(self, force, *args)

    monkeypatch.setattr(LinearLoop, "simulate", counting)
    params = PAPER.plate_params()
    controller = make_controller("dvf", params)
    short = peak_voltage(params, controller, 60.0, STEP)
    assert simulated and simulated[-1] * STEP < 0.2 * 60.0, simulated
    monkeypatch.setattr("cosim.advice.SETTLING_TIME_CONSTANTS", 1e9)  # the whole run
    whole = peak_voltage(params, controller, 60.0, STEP)
    assert simulated[-1] == round(60.0 / STEP)
    assert short == pytest.approx(whole, rel=1e-9)
