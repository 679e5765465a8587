"""The co-simulation master: reference agreement, parameters, checks, failures."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.build import build_all
from cosim.cli import main as cli
from cosim.master import ConfigurationError, CoSimulation, CoSimulationError
from cosim.reference import run_reference
from fmu_controller.registry import model_identifiers

from helpers.outside_fmus import THIRD_PARTY, build_outside_fmu

STEP = 1e-4


def cosim(fmu_dir: Path, law: str | None, parameters: list[str] | None = None,
          **kwargs: object) -> CoSimulation:
    ctrl = fmu_dir / f"{model_identifiers()[law]}.fmu" if law else None
    kwargs.setdefault("leave_unconnected", ["f_ext"])
    return CoSimulation(fmu_dir / "Plate.fmu", ctrl, parameters or [], **kwargs)  # type: ignore


@pytest.mark.parametrize("law", [*model_identifiers(), None])
def test_monolithic_reference_reproduces_the_cosimulation(fmu_dir: Path, law: str | None) -> None:
    settings = ["plate.q0[1]=0.001", "zeta[1]=0.01", "pulse_F=4"]
    for ordering in ("gauss-seidel", "jacobi"):
        got = cosim(fmu_dir, law, settings).run(0.05, STEP, ordering)
        ref = run_reference(law, settings, 0.05, STEP, ordering)
        assert set(ref.columns) == set(got.columns)
        for name, values in ref.columns.items():
            scale = np.abs(values).max()
            assert np.abs(got[name] - values).max() <= 1e-10 * scale, (law, ordering, name)


def test_orderings_differ_by_one_step_of_delay(fmu_dir: Path) -> None:
    gs = cosim(fmu_dir, "dvf").run(0.02, STEP, "gauss-seidel")
    jac = cosim(fmu_dir, "dvf").run(0.02, STEP, "jacobi")
    assert not np.allclose(gs["plate.q[1]"], jac["plate.q[1]"])
    # Jacobi applies the voltage the controller computed one step earlier.
    assert np.array_equal(jac["ctrl.v_act[1]"][:3], gs["ctrl.v_act[1]"][:3])


def test_parameters_reach_every_fmu_that_has_them(fmu_dir: Path) -> None:
    both = cosim(fmu_dir, "dvf", ["h=0.0032", "G_v=100"]).run(0.01, STEP)
    ref = run_reference("dvf", ["h=0.0032", "G_v=100"], 0.01, STEP)
    assert np.array_equal(both["ctrl.v_act[1]"], ref["ctrl.v_act[1]"])
    plate_only = cosim(fmu_dir, "dvf", ["plate.h=0.0032", "G_v=100"]).run(0.01, STEP)
    ref_plate = run_reference("dvf", ["plate.h=0.0032", "G_v=100"], 0.01, STEP)
    assert np.array_equal(plate_only["plate.q[1]"], ref_plate["plate.q[1]"])
    assert not np.array_equal(plate_only["plate.q[1]"], both["plate.q[1]"])


@pytest.mark.parametrize(("setting", "message"), [
    ("bogus=1", "unknown parameter 'bogus'"),
    ("plate.K_ds=3", "unknown parameter 'K_ds'"),
    ("nonlinear=maybe", "is Boolean: 'maybe' is not true/false"),
    ("fat_n=2.5", "is Integer: '2.5' is not an integer"),
    ("nu=0.7", "parameter 'nu' must be in (0, 0.5)"),
    ("ctrl.K_ds=-1", "parameter 'K_ds' must be > 0"),
    ("plate.a=0.3", "patch_x[2]"),
    ("plate.max_phase_step=1e-300", "parameter 'max_phase_step' must be in [0.001, 1] rad"),
    ("novalue", "must look like NAME=VALUE"),
])
def test_bad_parameters_fail_before_the_run(fmu_dir: Path, setting: str, message: str) -> None:
    sim = cosim(fmu_dir, "vvec", [setting]) if "=" in setting else None
    with pytest.raises(ConfigurationError) as err:
        (sim or cosim(fmu_dir, "vvec", [setting])).run(0.01, STEP)
    assert message in str(err.value)
    if sim is not None:
        assert sim.instances == {}, "every instance is freed"


def test_mismatched_fmus_are_refused_precisely(fmu_dir: Path, tmp_path: Path) -> None:
    build_all(tmp_path, modes=3, n_patches=3, laws=["dvf"], log=lambda _m: None)
    with pytest.raises(ConfigurationError) as err:
        CoSimulation(fmu_dir / "Plate.fmu", tmp_path / "ControllerDVF.fmu",
                     leave_unconnected=["f_ext"]).run(0.01, STEP)
    text = str(err.value)
    assert "3 v_sens inputs but Plate.fmu has 2 v_sens outputs" in text
    assert "3 v_act outputs but Plate.fmu has 2 v_act inputs" in text
    assert "modes" not in text  # other modes are a truer plate, not a mismatch
    with pytest.raises(ConfigurationError, match="plate.f_ext is not connected.*--leave f_ext"):
        CoSimulation(fmu_dir / "Plate.fmu", fmu_dir / "ControllerDVF.fmu").run(0.01, STEP)


@pytest.mark.slow  # builds an FMU with pythonfmu's own tool chain
def test_a_third_party_controller_fmu_can_be_swapped_in(fmu_dir: Path, tmp_path: Path) -> None:
    fmu = build_outside_fmu(THIRD_PARTY, tmp_path)
    code = cli(["run", "--controller", str(fmu), "--fmus", str(fmu_dir), "--out",
                str(tmp_path / "out"), "--scenario", "impulse", "--stop-time", "0.3", "--quiet"])
    assert code == 0
    metrics = json.loads((tmp_path / "out" / "metrics.json").read_text())["metrics"]
    third = metrics["third_party_rate_feedback"] if "third_party_rate_feedback" in metrics \
        else metrics[Path(fmu).stem]
    assert third["peak_voltage_V"] > 0
    assert third["attenuation_dB"] < -6  # it damps the plate, as rate feedback should


def test_a_failing_run_keeps_its_results(fmu_dir: Path) -> None:
    sim = cosim(fmu_dir, "dvf", ["plate.pulse_F=1e9", "plate.pulse_t0=0.005"])
    with pytest.raises(CoSimulationError) as err:
        sim.run(0.1, 1e-3)
    results = err.value.results
    assert not results.completed
    assert "plate (Plate.fmu) failed at t = 0.005" in str(err.value)
    assert "blow-up" in str(err.value)
    assert len(results.time) == 6 and np.all(np.isfinite(results["plate.q[1]"]))
    assert sim.instances == {}


def test_an_interrupted_run_keeps_its_results(fmu_dir: Path) -> None:
    def force(t: float) -> float:
        if t >= 0.002:
            raise KeyboardInterrupt
        return 1.0

    sim = cosim(fmu_dir, "vvec", f_ext=force, leave_unconnected=[])
    with pytest.raises(CoSimulationError, match="interrupted at t = 0.002") as err:
        sim.run(0.01, STEP)
    assert len(err.value.results.time) == 21
    assert sim.instances == {}


def test_progress_bar_unless_quiet(fmu_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cosim(fmu_dir, None).run(0.01, STEP, progress=True)
    err = capsys.readouterr().err
    assert "co-simulation: 100%" in err and "100/100" in err and "t = 0.0100 s" in err
    cosim(fmu_dir, None).run(0.01, STEP, progress=False)
    assert capsys.readouterr().err == ""
    # Automatic (the CLI's default): no bar when stderr is not a terminal, as in a log file.
    cosim(fmu_dir, None).run(0.01, STEP, progress=None)
    assert capsys.readouterr().err == ""


def test_the_reference_refuses_what_the_master_refuses() -> None:
    with pytest.raises(ConfigurationError, match="unknown parameter 'bogus'"):
        run_reference("vvec", ["bogus=1"], 0.01, STEP)


@pytest.mark.slow  # builds an FMU with pythonfmu's own tool chain
def test_an_unstable_outside_controller_is_reported_as_diverged_not_as_decibels(
        fmu_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The outside rate feedback with the wrong sign pumps energy in: the run is reported as
    diverged (time, growing mode, how far), exit 1, no attenuation and no v_max advice, and its
    results are written all the same."""
    fmu = build_outside_fmu(THIRD_PARTY, tmp_path)
    out = tmp_path / "out"
    code = cli(["run", "--controller", str(fmu), "--fmus", str(fmu_dir), "--out", str(out),
                "--scenario", "impulse", "--stop-time", "0.5", "--quiet",
                "--set", "ctrl.gain=-0.05"])
    captured = capsys.readouterr()
    assert code == 1, captured.err
    label = Path(fmu).stem
    errors = [line for line in captured.err.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and f"{label} diverged at t = " in errors[0], captured.err
    assert "growing mode (" in errors[0] and "plate thicknesses" in errors[0]
    assert "DIVERGED" in captured.out and "v_max" not in captured.out
    metrics = json.loads((out / "metrics.json").read_text())["metrics"]
    assert metrics[label]["attenuation_dB"] is None
    diverged = metrics[label]["diverged"]
    # 100 kV/mm in the 0.25 mm patches or 10 plate thicknesses, whichever comes first
    assert diverged["peak_voltage_V"] > 1e8 * 0.25e-3 or diverged["peak_w_over_h"] > 10
    assert 0 < diverged["time_s"] < 0.5 and diverged["mode"] in ([1, 1], [2, 1])
    assert "diverged" not in metrics["open-loop"]
    assert (out / f"{label}.csv").exists()


def outside_variant(folder: Path, name: str, old: str, new: str) -> Path:
    """The outside rate feedback as class ``name`` with ``old`` replaced by ``new``, built with
    pythonfmu's own tool chain."""
    return build_outside_fmu(THIRD_PARTY.replace("class ThirdPartyRateFeedback", f"class {name}")
                             .replace(old, new), folder)


@pytest.mark.slow  # builds an FMU with pythonfmu's own tool chain
def test_a_controller_that_outputs_nan_is_blamed_not_the_plate(fmu_dir: Path,
                                                              tmp_path: Path) -> None:
    fmu = outside_variant(tmp_path, "NanAfter", "        return True\n",
                          "        if t >= 0.002:\n"
                          "            self.v_act[1] = float('nan')\n"
                          "        return True\n")
    sim = CoSimulation(fmu_dir / "Plate.fmu", fmu, leave_unconnected=["f_ext"])
    with pytest.raises(CoSimulationError) as err:
        sim.run(0.01, 1e-3)
    text = str(err.value)
    assert text.startswith(f"ctrl ({fmu.name}) output non-finite v_act[2] = nan at t = 0.002 s"), \
        text
    assert err.value.results.time[-1] == pytest.approx(0.002)  # kept up to the failure


@pytest.mark.slow  # builds an FMU with pythonfmu's own tool chain
def test_an_outside_fmu_failing_to_initialize_is_named_and_says_how_to_see_why(
        fmu_dir: Path, tmp_path: Path) -> None:
    fmu = outside_variant(tmp_path, "BrokenInit", "    def do_step(self, t, h):",
                          "    def exit_initialization_mode(self):\n"
                          "        raise RuntimeError('calibration table missing')\n\n"
                          "    def do_step(self, t, h):")
    # In a subprocess: the FMU answers fmi2Fatal, after which the process must stay whole
    # (pythonfmu 0.7 corrupts the heap if such an instance is freed: the master does not).
    check = f"""
import gc, sys
from cosim.master import ConfigurationError, CoSimulation
for logging_on, expected in ((False, "it logged nothing"), (True, "calibration table missing")):
    sim = CoSimulation({str(fmu_dir / "Plate.fmu")!r}, {str(fmu)!r},
                       leave_unconnected=["f_ext"], logging_on=logging_on)
    try:
        sim.run(0.01, 1e-3)
    except ConfigurationError as exc:
        text = str(exc)
    else:
        sys.exit("no error")
    assert "ctrl ({fmu.name}) could not finish its initialization" in text, text
    assert expected in text and "invalid parameters" not in text, text
for _ in range(20):  # the heap stays whole: garbage collection over many new objects
    junk = [[object() for _ in range(1000)] for _ in range(100)]
    gc.collect()
print("ok")
"""
    result = subprocess.run([sys.executable, "-c", check], capture_output=True, text=True,
                            timeout=300, cwd=tmp_path)
    assert result.returncode == 0 and result.stdout.strip() == "ok", result.stderr[-3000:]
