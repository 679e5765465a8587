"""Controllers judged against a truer plate than their design model: more modes (spillover)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from cosim.advice import pre_run_warnings
from cosim.cli import main as cli
from cosim.frf import LinearLoop
from cosim.locate import truth_plate
from cosim.master import ConfigurationError, CoSimulation
from cosim.reference import run_reference
from fmu_controller import make_controller, run_closed_loop
from fmu_plate import PlateModel, PlateParams

STEP = 1e-4
DESIGN = PlateParams()  # the controllers' 2-mode design model


@pytest.mark.slow  # builds three plate FMUs
@pytest.mark.parametrize("n_modes", [6, 12, 24])
def test_a_two_mode_controller_runs_alike_against_truer_plates(fmu_dir: Path,
                                                               n_modes: int) -> None:
    """Through the FMUs, the monolithic reference and the pure loop, the 2-mode DVF against a
    plate of 6, 12 and 24 modes gives the same run to 1e-9 (the nonlinear plate, the paper's
    pulse). G_v = 1 N s/m: against 24 modes every larger gain is unstable (mode (3,5)), and a
    diverging run amplifies rounding; at this gain its pole grows with 0.27 s, slow for 30 ms."""
    plate_fmu = truth_plate(fmu_dir, n_modes, quiet=True)
    settings = ["ctrl.G_v=1"]
    stop = 0.03
    run = CoSimulation(plate_fmu, fmu_dir / "ControllerDVF.fmu", settings,
                       leave_unconnected=["f_ext"]).run(stop, STEP)
    assert run.metadata["modes"] == list(PlateModel(PlateParams(n_modes=n_modes)).modes)
    assert run.metadata["controller_modes"] == [(1, 1), (2, 1)]
    reference = run_reference("dvf", settings, stop, STEP, modes=n_modes, controller_modes=2)
    loop = run_closed_loop(PlateModel(PlateParams(n_modes=n_modes)),
                           make_controller("dvf", DESIGN, G_v=1.0), stop, STEP)
    assert loop.q.shape[1] == n_modes and loop.q_hat.shape[1] == 2
    # Relative to the largest signal of the same kind (an unexcited mode sits at rounding level).
    scale: dict[str, float] = {}
    for name, values in reference.columns.items():
        kind = name.split("[")[0]
        scale[kind] = max(scale.get(kind, 1e-300), float(np.abs(values).max()))
    for name, values in reference.columns.items():
        assert np.abs(run[name] - values).max() <= 1e-9 * scale[name.split("[")[0]], name
    for i in range(n_modes):
        assert np.abs(reference[f"plate.q[{i + 1}]"] - loop.q[:, i]).max() \
            <= 1e-9 * scale["plate.q"], i


@pytest.mark.slow  # builds the 24-mode plate FMU (shared with the test above)
@pytest.mark.parametrize("protection", [
    {"G_v": 80.0, "sensor_lowpass_hz": 200.0, "sensor_lowpass_order": 4,
     "est_bandwidth": 2 * np.pi * 200.0},
    {"observer_modes": 24}])
def test_a_protected_controller_fmu_runs_as_its_pure_law_against_24_modes(
        fmu_dir: Path, protection: dict) -> None:
    """The spillover protections (the roll-off, the residual-mode observer) set as FMU
    parameters, Integer ones included, run the controller FMU's numpy step as the pure law runs
    against the 24-mode plate: the plate's modes equal to 1e-9 over the paper's pulse."""
    plate_fmu = truth_plate(fmu_dir, 24, quiet=True)
    settings = [f"ctrl.{name}={value!r}" for name, value in protection.items()]
    stop = 0.02
    run = CoSimulation(plate_fmu, fmu_dir / "ControllerDVF.fmu", settings,
                       leave_unconnected=["f_ext"]).run(stop, STEP)
    loop = run_closed_loop(PlateModel(PlateParams(n_modes=24)),
                           make_controller("dvf", DESIGN, **protection), stop, STEP)
    scale = np.abs(loop.q).max()
    for i in range(24):
        assert np.abs(run[f"plate.q[{i + 1}]"] - loop.q[:, i]).max() <= 1e-9 * scale, i


@pytest.mark.parametrize(("g_v", "unstable"), [(300.0, True), (30.0, False)])
def test_spillover_the_frequency_analysis_finds_also_grows_in_time(g_v: float,
                                                                  unstable: bool) -> None:
    """DVF designed on 2 modes, against the 6 lowest: at G_v = 300 the linear loop has a
    growing pole mostly in mode (1,3), which the design model lacks, and the time run grows at
    that pole's rate (within 2 %); at G_v = 30 it is stable and the run decays."""
    truth = PlateParams(n_modes=6, nonlinear=False, pulse_F=0.0, q0=1e-7)
    loop = LinearLoop(truth, make_controller("dvf", DESIGN, G_v=g_v), STEP)
    growing = loop.fastest_growing()
    assert (growing is not None) == unstable == (not loop.stable)
    model = PlateModel(truth)
    run = run_closed_loop(model, make_controller("dvf", DESIGN, G_v=g_v), 0.006, STEP)
    size = np.hypot(run.q, run.qd / model.omega).max(axis=1)
    envelope = np.array([size[k:k + 6].max() for k in range(len(size) - 6)])
    late = run.t[:len(envelope)] > 0.003
    rate = np.polyfit(run.t[:len(envelope)][late], np.log(envelope[late]), 1)[0]
    if unstable:
        assert growing.mode == (1, 3) and growing.mode not in PlateModel(DESIGN).modes
        assert rate == pytest.approx(1.0 / growing.time_constant, rel=0.02)
    else:
        assert rate < 0 and size[-1] < size[0]


def test_the_advice_names_the_mode_the_design_model_lacks() -> None:
    truth = PlateParams(n_modes=6)
    warnings = pre_run_warnings(truth, make_controller("dvf", DESIGN), 1.0, STEP)
    assert len(warnings) == 1 and warnings[0].startswith("unstable against this plate")
    assert "mostly mode (1,3), which the controller's design model does not have" in warnings[0]
    calm = pre_run_warnings(truth, make_controller("dvf", DESIGN, G_v=30.0), 1.0, STEP)
    assert not any(w.startswith("unstable") for w in calm)


def test_a_patch_count_mismatch_is_the_one_refusal() -> None:
    three = PlateModel(PlateParams(patch_x=(0.08, 0.2, 0.32), patch_y=(0.175,) * 3))
    with pytest.raises(ValueError, match="designed for 2 patches, the plate has 3"):
        run_closed_loop(three, make_controller("dvf", DESIGN), 0.01, STEP)


@pytest.mark.slow  # builds a plate FMU
def test_cli_runs_and_analyses_against_a_plate_with_more_modes(
        fmu_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # DVF's default gain is unstable against it: said before the run, the run is reported as
    # diverged (time, growing mode), never as an attenuation, and the comparison goes on to
    # CPPF, which stays stable.
    unstable = tmp_path / "unstable"
    code = cli(["compare", "--controllers", "dvf,cppf", "--plate-modes", "6", "--stop-time",
                "0.05", "--fmus", str(fmu_dir), "--out", str(unstable), "--quiet"])
    captured = capsys.readouterr()
    assert "unstable against this plate" in captured.err and "mode (1,3)" in captured.err
    assert code == 1 and "dvf diverged at t = " in captured.err
    record = json.loads((unstable / "metrics.json").read_text())
    assert record["runs"]["cppf"]["modes"][-1] == [1, 3]  # the truth's sixth mode
    metrics = record["metrics"]
    assert metrics["dvf"]["diverged"]["time_s"] < 0.05  # with its time and largest mode
    assert metrics["cppf"]["attenuation_dB"] < 0 and "diverged" not in metrics["cppf"]
    assert (unstable / "dvf.csv").exists() and (unstable / "cppf.csv").exists()
    # Against 24 modes DVF's run blows up the plate (its step fails): still that law's result,
    # and the others run.
    blown = tmp_path / "blown"
    code = cli(["compare", "--controllers", "dvf,cppf", "--plate-modes", "24", "--stop-time",
                "0.05", "--fmus", str(fmu_dir), "--out", str(blown), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1 and "error: dvf: the run diverged" in err and "the other runs go on" in err
    metrics = json.loads((blown / "metrics.json").read_text())["metrics"]
    assert "diverged" in metrics["dvf"] and metrics["cppf"]["attenuation_dB"] < 0
    frf_out = tmp_path / "frf"
    assert cli(["frf", "--controller", "dvf", "--plate-modes", "6", "--no-measure",
                "--fmus", str(fmu_dir), "--out", str(frf_out), "--quiet"]) == 0
    analysis = json.loads((frf_out / "analysis.json").read_text())
    assert analysis["stable"] is False and len(analysis["plate_modes"]) == 6
    assert analysis["growing_pole"]["mode"] == [1, 3]
    assert analysis["growing_pole"]["in_design_model"] is False
    assert "mostly mode (1,3), which the controller's design model does not have" in \
        capsys.readouterr().out
    for bad in (0, 65, 2.5):
        with pytest.raises(ConfigurationError, match="--plate-modes"):
            truth_plate(fmu_dir, bad, quiet=True)  # type: ignore[arg-type]


def test_the_largest_stable_gain_is_the_stability_boundary() -> None:
    """Against 6 modes DVF's G_v is stable below the bound and unstable just above it (the
    spillover table in docs/guide/analysis.md: about 101 N s/m)."""
    from cosim.frf import largest_stable_gain

    truth = PlateParams(n_modes=6)

    def dvf(g_v: float):  # noqa: ANN202 - a ModalController
        return make_controller("dvf", DESIGN, G_v=g_v)

    limit = largest_stable_gain(truth, dvf, 0.01, 1e5, STEP)
    assert limit is not None and 90 < limit < 110
    assert LinearLoop(truth, dvf(0.99 * limit), STEP).stable
    assert not LinearLoop(truth, dvf(1.01 * limit), STEP).stable
    assert largest_stable_gain(PlateParams(), dvf, 0.01, 10.0, STEP) == 10.0  # design model
    assert largest_stable_gain(truth, dvf, 200.0, 1e3, STEP) is None


def test_collocated_ppf_is_stable_against_every_truth_plate() -> None:
    """CPPF (each patch filters its own sensor, gain a fraction of the whole plate's static
    limit) is stable against the 2 to 48 lowest modes and adds damping to both design modes;
    against 24 modes, mode (1,1)'s free decay in time has the analysis's rate within 2 %, four
    times the open loop's."""
    for n in (2, 6, 12, 24, 48):
        loop = LinearLoop(PlateParams(n_modes=n), make_controller("cppf", DESIGN), STEP)
        assert loop.stable, n
        first, second = loop.mode_damping()[:2]
        assert first.damping_closed > 0.018 and second.damping_closed > 0.024, n
    truth = PlateParams(n_modes=24, nonlinear=False, pulse_F=0.0, q0=(1e-5,) + (0.0,) * 23)
    predicted = LinearLoop(truth, make_controller("cppf", DESIGN), STEP).mode_damping()[0]
    model = PlateModel(truth)
    rates = {}
    for label, controller in (("cppf", make_controller("cppf", DESIGN)), ("open", None)):
        q = run_closed_loop(model, controller, 0.4, STEP).q[:, 0]
        peaks = np.flatnonzero((q[1:-1] > q[:-2]) & (q[1:-1] >= q[2:])) + 1
        late = peaks[peaks * STEP > 0.05]
        rates[label] = np.polyfit(late * STEP, np.log(q[late]), 1)[0]
    expected = -predicted.damping_closed * 2 * np.pi * predicted.frequency_closed_hz
    assert rates["cppf"] == pytest.approx(expected, rel=0.02)
    assert rates["cppf"] < 4 * rates["open"] < 0


@pytest.mark.slow  # builds plate FMUs
def test_a_truth_plate_is_built_once_and_again_after_a_rebuild(tmp_path: Path) -> None:
    from cosim.build import build_all

    fmus = tmp_path / "fmus"
    build_all(fmus, laws=[], log=lambda _m: None)
    first = truth_plate(fmus, 3, quiet=True)
    built = first.stat().st_mtime_ns
    assert truth_plate(fmus, 3, quiet=True).stat().st_mtime_ns == built  # cached
    assert truth_plate(fmus, None, quiet=True) == fmus / "Plate.fmu"
    build_all(fmus, laws=[], log=lambda _m: None)  # the folder's FMUs rebuilt
    assert truth_plate(fmus, 3, quiet=True).stat().st_mtime_ns > built


def test_a_controller_whose_model_neglects_the_patches_runs_against_a_plate_that_has_them(
        fmu_dir: Path) -> None:
    """The truth plate with laminate patches (100 mm, 4-7 % of the modal masses) and FAT-VVEC
    designed on ideal patches: the FMUs, the monolithic reference and the pure loop give the
    same run to 1e-9, and it is not the run against ideal patches.
    """
    patches = ["plate.patch_a=0.1", "plate.patch_b=0.1", "ctrl.patch_a=0.1", "ctrl.patch_b=0.1"]
    settings = [*patches, "plate.patch_model=1"]
    stop = 0.05
    run = CoSimulation(fmu_dir / "Plate.fmu", fmu_dir / "ControllerVVEC.fmu", settings,
                       leave_unconnected=["f_ext"]).run(stop, STEP)
    reference = run_reference("vvec", settings, stop, STEP)
    truth = PlateParams(patch_a=0.1, patch_b=0.1, patch_model=1)
    loop = run_closed_loop(PlateModel(truth),
                           make_controller("vvec", truth.with_(patch_model=0)), stop, STEP)
    for name in ("plate.q[1]", "plate.q[2]", "plate.w_probe", "ctrl.v_act[1]"):
        scale = float(np.abs(reference[name]).max())
        assert np.abs(run[name] - reference[name]).max() <= 1e-9 * scale, name
    assert np.abs(reference["plate.q[1]"] - loop.q[:, 0]).max() \
        <= 1e-9 * float(np.abs(loop.q[:, 0]).max())
    ideal = run_reference("vvec", patches, stop, STEP)
    difference = np.abs(ideal["plate.w_probe"] - reference["plate.w_probe"]).max()
    assert difference > 0.01 * float(np.abs(ideal["plate.w_probe"]).max())
