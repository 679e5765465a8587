"""cosim tune: one optimiser for every law's gains, at a voltage budget, resumable, on dask."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

from cosim.cli import main as cli
from cosim.system import ConfigurationError
from cosim.tune import TuneSpec, evaluate, gain_ranges, read_params, tune


def rows(path: Path) -> list[dict[str, str]]:
    with (path / "evaluations.csv").open(newline="") as handle:
        return list(csv.DictReader(handle))


def test_a_bad_start_is_improved_within_the_budget_and_the_file_reproduces_it_in_the_fmus(
        fmu_dir: Path, tmp_path: Path) -> None:
    spec = TuneSpec("dvf", ["G_v=10:3e4"], scenario="sine", budget_peak_v=250.0,
                    start={"G_v": 10.0}, generations=3, population=5)
    start = evaluate(spec, {"G_v": 10.0})
    result = tune(spec, tmp_path / "tune", workers=0)
    assert result.best["attenuation_db"] < start["attenuation_db"] - 10.0
    table = rows(tmp_path / "tune")
    assert len(table) == result.computed and float(table[0]["G_v"]) == 10.0  # the start
    assert all(float(r["peak_v"]) <= 250.0 + 1e-9 for r in table)  # every evaluation
    assert (tmp_path / "tune" / "convergence.png").stat().st_size > 10_000
    law, gains = read_params(tmp_path / "tune" / "tuned.json")
    assert law == "dvf" and gains == {"G_v": result.best["G_v"], "v_max": 250.0}
    # the parameter file runs the FMUs to the tuned result (the pure loop is the co-simulation)
    out = tmp_path / "run"
    assert cli(["run", "--controller", "dvf", "--scenario", "sine", "--params",
                str(tmp_path / "tune" / "tuned.json"), "--fmus", str(fmu_dir), "--out",
                str(out), "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())["metrics"]["dvf"]
    assert metrics["attenuation_dB"] == pytest.approx(result.best["attenuation_db"], abs=1e-6)
    assert metrics["peak_voltage_V"] <= 250.0 + 1e-9
    # a file for another law is refused in one line
    assert cli(["run", "--controller", "ppf", "--scenario", "sine", "--params",
                str(tmp_path / "tune" / "tuned.json"), "--fmus", str(fmu_dir), "--out",
                str(out), "--quiet"]) == 2


@pytest.mark.slow  # builds an FMU with pythonfmu's own tool chain
def test_an_fmu_from_elsewhere_is_tuned_in_its_parameters_with_its_patches_held_to_the_budget(
        fmu_dir: Path, tmp_path: Path) -> None:
    """A controller FMU with no v_max: the drive's rails hold the patches within the peak budget
    in every evaluation (the command itself may exceed it), and a bad start of its parameter
    is improved by more than 10 dB; what is refused is refused by name."""
    from helpers.outside_fmus import THIRD_PARTY, build_outside_fmu

    fmu = build_outside_fmu(THIRD_PARTY, tmp_path)
    spec = TuneSpec(str(fmu), ["gain=1e-5:1e-1"], scenario="sine", budget_peak_v=250.0,
                    start={"gain": 1e-5}, generations=2, population=4, fmu_dir=str(fmu_dir))
    assert spec.controller_gains({"gain": 1e-3}) == {"gain": 1e-3}  # no v_max to set
    start = evaluate(spec, {"gain": 1e-5})
    result = tune(spec, tmp_path / "tune", workers=0)
    assert result.best["attenuation_db"] < start["attenuation_db"] - 10.0
    table = rows(tmp_path / "tune")
    assert float(table[0]["gain"]) == 1e-5 and all(r["status"] == "ok" for r in table)
    assert all(float(r["peak_v"]) <= 250.0 + 1e-9 for r in table)
    assert max(float(r["peak_v"]) for r in table) == pytest.approx(250.0)  # the rails acted
    # the patches' voltage is what the budget holds: without it the same gain asks for more
    held, free = (evaluate(TuneSpec(str(fmu), ["gain"], scenario="sine", budget_peak_v=budget,
                                    fmu_dir=str(fmu_dir)), {"gain": 1e-2})
                  for budget in (250.0, 0.0))
    assert held["peak_v"] == pytest.approx(250.0) and free["peak_v"] > 1.2 * 250.0
    assert free["status"] == held["status"] == "ok"
    with pytest.raises(ConfigurationError, match=r"--set ctrl\.gain="):
        read_params(tmp_path / "tune" / "tuned.json")
    with pytest.raises(ConfigurationError, match="has no gain 'G_v'"):
        TuneSpec(str(fmu), ["G_v"], fmu_dir=str(fmu_dir))
    with pytest.raises(ConfigurationError, match="linear model"):
        TuneSpec(str(fmu), ["gain"], plate_modes=6, fmu_dir=str(fmu_dir))
    with pytest.raises(ConfigurationError, match="no such FMU"):
        TuneSpec(str(tmp_path / "missing.fmu"), ["gain"], fmu_dir=str(fmu_dir))


def test_a_second_call_resumes_without_recomputing_and_another_definition_is_refused(
        tmp_path: Path) -> None:
    spec = TuneSpec("ppf", ["g", "zeta_f=0.05:0.9"], scenario="sine", generations=1,
                    population=3)
    first = tune(spec, tmp_path, workers=0)
    count = len(rows(tmp_path))
    # a tuning cut short: its last evaluation lost, and a line cut by the crash
    lines = (tmp_path / "evaluations.csv").read_text().splitlines()
    (tmp_path / "evaluations.csv").write_text("\n".join(lines[:-1]) + "\n0.5,0.3\n")
    again = tune(spec, tmp_path, workers=0)
    assert again.computed == 1 and again.best == first.best
    assert tune(spec, tmp_path, workers=0).computed == 0
    assert len(rows(tmp_path)) >= count
    with pytest.raises(ConfigurationError, match="another definition"):
        tune(TuneSpec("ppf", ["g"], scenario="sine", generations=1, population=3), tmp_path,
             workers=0)


def test_evaluations_on_dask_workers_equal_those_computed_here(tmp_path: Path) -> None:
    spec = TuneSpec("dvf", ["G_v=100:1e4"], scenario="impulse", generations=1, population=3,
                    budget_rms_v=60.0)
    here = tune(spec, tmp_path / "here", workers=0)
    there = tune(spec, tmp_path / "there", workers=2)
    assert [r["objective"] for r in here.evaluations] == \
        [r["objective"] for r in there.evaluations]
    # the RMS budget: evaluations above it are flagged, the best is within it
    assert any(r["status"] == "over the RMS budget" for r in here.evaluations)
    assert here.best["rms_v"] <= 60.0


def test_gains_unstable_against_the_truth_plate_are_refused_before_they_run(
        tmp_path: Path) -> None:
    """DVF on the modal estimate is stable against a 6-mode plate below G_v of about 101
    (the spillover table of the analysis guide)."""
    spec = TuneSpec("dvf", ["G_v=10:1000"], scenario="impulse", plate_modes=6,
                    generations=2, population=4)
    result = tune(spec, tmp_path, workers=0)
    assert result.best["G_v"] < 102
    unstable = [r for r in result.evaluations if r["status"].startswith("unstable")]
    assert unstable and all(r["G_v"] > 95 for r in unstable)
    assert all(r["attenuation_db"] != r["attenuation_db"] for r in unstable)  # not run: NaN


def test_gain_ranges_follow_the_declared_bounds_and_errors_name_the_gain() -> None:
    [g] = gain_ranges("ppf", ["g"])  # default 0.5, bounds (0, 1): a decade down, 1 open
    assert g.low == pytest.approx(0.05) and 0.99 < g.high < 1.0
    [n] = gain_ranges("vvec", ["fat_n=10:45"])
    assert n.integer and {n.value(0.0), n.value(1.0)} == {10, 45}
    assert isinstance(n.value(0.37), int)
    [k] = gain_ranges("dvf", ["G_v=1:1e4"])
    assert k.logarithmic and k.value(0.5) == pytest.approx(100.0)
    for texts, message in ((["K_ds"], "dvf has no gain 'K_ds'"),
                           (["g=0.5:1.5"], "within g's bounds"),
                           (["v_max"], "give its range"),
                           (["saturation_adaptation"], "an option")):
        with pytest.raises(ConfigurationError, match=message):
            gain_ranges("ppf" if texts[0].startswith("g") else
                        "vvec" if texts[0].startswith("sat") else "dvf", texts)
    with pytest.raises(ConfigurationError, match="sets v_max"):
        TuneSpec("dvf", ["G_v"], budget_peak_v=100.0, fixed={"v_max": 50.0})
    with pytest.raises(ConfigurationError, match="'zeta_f' must be in"):
        TuneSpec("ppf", ["g"], fixed={"zeta_f": -1.0})


def test_cosim_tune_prints_the_result_and_refuses_bad_options(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture
                                                             ) -> None:
    assert cli(["tune", "--controller", "dvf", "--gains", "G_v=100:1e4", "--scenario",
                "impulse", "--generations", "1", "--population", "3", "--workers", "0",
                "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "dvf on impulse: G_v = " in printed and "tuned.json" in printed
    assert cli(["tune", "--controller", "dvf", "--gains", "Gv", "--out",
                str(tmp_path / "x"), "--workers", "0"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "has no gain 'Gv'" in err


def test_every_registered_law_names_tuning_gains_that_exist_within_their_bounds() -> None:
    from fmu_controller.registry import CONTROLLERS

    for name, law in CONTROLLERS.items():
        assert law.tuning, name  # what a scorecard at a budget tunes
        assert [g.name for g in gain_ranges(name, law.tuning)]


def test_a_parameter_file_sets_its_laws_gains_in_every_run_of_a_study(
        fmu_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from cosim.study import SweepSpec, plan
    from cosim.tune import write_params

    spec = TuneSpec("dvf", ["G_v"], scenario="impulse", budget_peak_v=200.0)
    write_params(tmp_path / "tuned.json", spec, {"G_v": 1234.5, "attenuation_db": -9.0,
                                                 "peak_v": 200.0, "rms_v": 50.0})
    law, gains = read_params(tmp_path / "tuned.json")
    study = SweepSpec(controllers=["dvf", "ppf"], scenarios=["impulse", "sine"],
                      stop_time=0.02, fmu_dir=fmu_dir)
    study.law_gains = {scenario: {law: gains} for scenario in study.scenarios}
    for run in plan(study)[0]:
        tuned = {"ctrl.G_v=1234.5", "ctrl.v_max=200.0"} <= set(run.assignments)
        assert tuned == (run.controller == "dvf"), run
    # a file of a law the study does not run, and a file with a budget, are refused
    assert cli(["sweep", "--controllers", "ppf", "--scenarios", "impulse", "--params",
                str(tmp_path / "tuned.json"), "--fmus", str(fmu_dir), "--out",
                str(tmp_path / "sweep"), "--quiet"]) == 2
    assert "tunes dvf, which is not among" in capsys.readouterr().err
    assert cli(["score", "--controller", "dvf", "--scenarios", "impulse", "--params",
                str(tmp_path / "tuned.json"), "--budget-peak-v", "100", "--fmus", str(fmu_dir),
                "--out", str(tmp_path / "score"), "--quiet"]) == 2
    assert "give one of them" in capsys.readouterr().err
    (tmp_path / "bad.json").write_text('{"law": "dvf"}')
    with pytest.raises(ConfigurationError, match="not a parameter file"):
        read_params(tmp_path / "bad.json")
