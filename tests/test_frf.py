"""Frequency responses: the analytic sampled-data model against stepped sines through the FMUs,
closed forms, and the margins against the closed loop's own poles."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from cosim import frf
from cosim.cli import main as cli
from fmu_controller import make_controller
from fmu_plate import PlateModel, PlateParams

STEP = 1e-4
# Shorter ring-up of the stepped sines: the same damping on the plate and the observer model.
DAMPED = ["zeta[1]=0.02", "zeta[2]=0.02"]


def near_peak(f: float, loop: frf.LinearLoop) -> bool:
    """Within 5 % of a (closed-loop) resonance."""
    return any(abs(f / r.frequency_closed_hz - 1) < 0.05 for r in loop.mode_damping())


def assert_agree(analytic: np.ndarray, measured: np.ndarray, freqs: list[float],
                 loop: frf.LinearLoop) -> None:
    """Magnitude within 2 % and phase within 2 degrees (5 % near a resonance peak)."""
    for a, m, f in zip(analytic, measured, freqs, strict=True):
        tolerance = 0.05 if near_peak(f, loop) else 0.02
        assert abs(abs(m) / abs(a) - 1) < tolerance, (f, abs(a), abs(m))
        assert abs(math.degrees(np.angle(m / a))) < 2.0, (f, a, m)


def test_plate_responses_match_a_stepped_sine_through_the_fmu(plate_fmu: Path) -> None:
    plate, _ = frf.pure_models(plate_fmu, None, DAMPED)
    loop = frf.LinearLoop(plate, None, STEP)
    freqs = [40.0, 104.0, 180.0, 700.0]
    plan = frf.StepPlan(settle=frf.default_settle(loop, plate))
    for input_name in ("f_ext", "v_act[1]"):
        outputs = ["w_probe", "v_sens[1]", "v_sens[2]"]
        measured = frf.measure(plate_fmu, None, input_name, outputs, freqs, plan, DAMPED, STEP)
        for output_name in outputs:
            analytic = loop.response(input_name, output_name, freqs)
            assert_agree(analytic, measured[output_name], freqs, loop)


def test_plate_model_against_closed_forms() -> None:
    """Static compliance sum phi_i^2 / k_i; the sample-and-hold is half a step of delay."""
    params = PlateParams(nonlinear=False)
    model = PlateModel(params)
    loop = frf.LinearLoop(params, None, STEP)
    static = float(np.sum(model.load_shape * model.probe_shape / model.stiffness))
    assert abs(loop.response("f_ext", "w_probe", [0.01])[0]) == pytest.approx(static, rel=1e-7)
    # Continuous transfer function times the zero-order hold's exp(-j w h / 2) sinc(w h / 2),
    # away from the resonances, for actuator 2 to sensor 1 (both modes contribute).
    f = 60.0
    w = 2 * math.pi * f
    modal = 1.0 / (model.stiffness - w * w * model.mass + 1j * w * model.damping)
    continuous = model.sensor[0] @ (modal * model.actuator[:, 1])
    hold = np.exp(-0.5j * w * STEP) * np.sinc(w * STEP / (2 * math.pi))
    got = loop.response("v_act[2]", "v_sens[1]", [f])[0]
    assert got == pytest.approx(continuous * hold, rel=2e-4)


@pytest.mark.parametrize("ordering", ["gauss-seidel", "jacobi"])
def test_dvf_closed_loop_matches_the_measured_compliance(fmu_dir: Path, plate_fmu: Path,
                                                         ordering: str) -> None:
    settings = ["G_v=200"]
    plate, controller = frf.pure_models(plate_fmu, fmu_dir / "ControllerDVF.fmu", settings)
    assert controller is not None and controller.gains.G_v == 200.0
    loop = frf.LinearLoop(plate, controller, STEP, ordering)
    freqs = [50.0, 103.0, 110.0, 250.0, 900.0]
    plan = frf.StepPlan(settle=frf.default_settle(loop, plate))
    measured = frf.measure(plate_fmu, fmu_dir / "ControllerDVF.fmu", "f_ext", ["w_probe"],
                           freqs, plan, settings, STEP, ordering)["w_probe"]
    analytic = loop.response("f_ext", "w_probe", freqs)
    assert_agree(analytic, measured, freqs, loop)
    # The ordering's extra step of delay is visible at this tolerance: the other ordering's
    # model does not fit the measurement.
    other = frf.LinearLoop(plate, controller, STEP,
                           "jacobi" if ordering == "gauss-seidel" else "gauss-seidel")
    wrong = other.response("f_ext", "w_probe", freqs)
    assert np.max(np.abs(np.abs(measured / wrong) - 1)) > 0.05 \
        or np.max(np.abs(np.degrees(np.angle(measured / wrong)))) > 2.0


def test_dvf_damping_is_the_modal_closed_form() -> None:
    """u = -G_v q' on each mode (P = N: B B^+ = I) adds zeta = G_v / (2 m omega)."""
    params = PlateParams(nonlinear=False)
    model = PlateModel(params)
    loop = frf.LinearLoop(params, make_controller("dvf", params, G_v=120.0), STEP)
    for i, row in enumerate(loop.mode_damping()):
        expected = model.zeta[i] + 120.0 / (2 * model.mass[i] * model.omega[i])
        assert row.damping_closed == pytest.approx(expected, rel=0.03), (i, row)
        assert row.frequency_closed_hz == pytest.approx(model.omega[i] / (2 * math.pi),
                                                        rel=0.03)


@pytest.mark.parametrize("law", ["dvf", "ppf", "vvec"])
def test_gain_margin_is_where_the_loop_goes_unstable(law: str) -> None:
    """Scaling actuator 1's plant gain by the gain margin puts a closed-loop pole on the unit
    circle at the phase-crossover frequency."""
    params = PlateParams(nonlinear=False)
    controller = make_controller(law, params)
    loop = frf.LinearLoop(params, controller, STEP)
    margin = loop.margins()[0]
    assert loop.stable and math.isfinite(margin.gain_margin_db) and margin.gain_margin_db > 0

    def largest_pole(factor: float) -> complex:
        poles = frf.LinearLoop(params, controller, STEP, actuator_gain=(factor, 1.0)).poles()
        return poles[np.argmax(np.abs(poles))]

    factor = 10 ** (margin.gain_margin_db / 20)
    assert abs(largest_pole(factor * 0.99)) < 1.0 < abs(largest_pole(factor * 1.01))
    at = largest_pole(factor)
    assert abs(np.angle(at)) / (2 * math.pi * STEP) == pytest.approx(margin.gain_margin_hz,
                                                                     rel=0.01)


def test_a_hand_written_linear_controller_closes_the_same_loop() -> None:
    """A DiscreteController given directly (here: DVF's own model) gives the same loop."""
    params = PlateParams(nonlinear=False)
    controller = make_controller("dvf", params)
    model = frf.controller_model(controller, STEP)
    assert model is not None
    a = frf.LinearLoop(params, controller, STEP).response("f_ext", "w_probe", [80.0, 300.0])
    b = frf.LinearLoop(params, model, STEP).response("f_ext", "w_probe", [80.0, 300.0])
    assert np.array_equal(a, b)


def test_cli_single_channel_form_writes_exactly_the_columns(fmu_dir: Path, tmp_path: Path,
                                                            capsys: pytest.CaptureFixture
                                                            ) -> None:
    out = tmp_path / "frf"
    assert cli(["frf", "--controller", "dvf", "--input", "f_ext", "--output", "w_probe",
                "--frequencies", "60,300", "--set", "zeta[1]=0.03", "--fmus", str(fmu_dir),
                "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "gain margin" in printed and "zeta closed" in printed
    with (out / "frf.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == frf.SINGLE_CHANNEL_COLUMNS
    table = np.array(rows[1:], dtype=float)
    assert table[:, 0].tolist() == [60.0, 300.0]
    assert np.all(np.isfinite(table)) and np.all(table[:, [1, 3]] > 0)
    assert np.all((table[:, [2, 4]] > -180) & (table[:, [2, 4]] <= 180))
    assert np.allclose(table[:, 3], table[:, 1], rtol=0.02)
    assert (out / "bode.png").stat().st_size > 0 and (out / "analysis.json").exists()


def test_cli_refuses_bad_channels_and_frequencies(fmu_dir: Path, tmp_path: Path,
                                                  capsys: pytest.CaptureFixture) -> None:
    base = ["frf", "--fmus", str(fmu_dir), "--out", str(tmp_path), "--quiet"]
    cases = [(["--controller", "dvf", "--input", "v_act[1]", "--frequencies", "50"],
              "driven by it"),
             (["--input", "v_act[3]", "--frequencies", "50"], "index must be in 1..2"),
             (["--output", "speed", "--frequencies", "50"], "unknown output 'speed'"),
             (["--frequencies", "50,abc"], "comma-separated list"),
             (["--frequencies", "6000"], "Nyquist")]
    for extra, message in cases:
        assert cli(base + extra) == 2, extra
        assert message in capsys.readouterr().err, extra


def test_a_third_party_controller_fmu_is_measured(plate_fmu: Path, tmp_path: Path) -> None:
    """A user's FMU (a rate feedback v_k = c (y_k - y_{k-1}), c = 1e3 gain / h, no linear
    model known to the project): measured, and equal to the hand-written model of that law."""
    from helpers.outside_fmus import THIRD_PARTY, build_outside_fmu

    fmu = build_outside_fmu(THIRD_PARTY, tmp_path)
    settings = ["ctrl.gain=3e-3"]  # not the FMU's default (2e-3)
    plate, controller = frf.pure_models(plate_fmu, fmu, settings)
    assert controller is None
    c = 1e3 * 3e-3 / STEP
    eye = np.eye(2)  # state z_k = y_{k-1}: v_k = c y_k - c z_k
    model = frf.DiscreteController(np.zeros((2, 2)), eye, -c * eye, c * eye, exact=True)
    loop = frf.LinearLoop(plate, model, STEP)
    assert loop.stable, np.abs(loop.poles()).max()
    freqs = [60.0, 107.0, 400.0]
    measured = frf.measure(plate_fmu, fmu, "f_ext", ["w_probe"], freqs,
                           frf.StepPlan(settle=frf.default_settle(loop, plate)), settings,
                           STEP)["w_probe"]
    assert_agree(loop.response("f_ext", "w_probe", freqs), measured, freqs, loop)
    open_loop = frf.LinearLoop(plate, None, STEP).response("f_ext", "w_probe", [107.0])
    assert abs(measured[1]) < 0.5 * abs(open_loop[0]), "the controller acts"
    out = tmp_path / "cli"
    assert cli(["frf", "--controller", str(fmu), "--frequencies", "60", "--set",
                settings[0], "--fmus", str(plate_fmu.parent), "--out", str(out),
                "--quiet"]) == 0
    row = (out / "frf.csv").read_text().splitlines()[1].split(",")
    assert row[1] == "nan" and float(row[3]) == pytest.approx(abs(measured[0]), rel=1e-3)


def test_basis_harmonics_are_the_average_kernel() -> None:
    """fold: c_0 = 1, c_k = 1/2 at k pi / T; restart, a whole number of samples per window: the
    weights sum to the mean of |phi|^2 over a window (Parseval) and reproduce the averaged
    kernel sum_k phi_k(t) phi_k(t - d) at every lag."""
    from fmu_controller.basis import FOLD, RESTART, ChebyshevBasis

    omega, weights = ChebyshevBasis(15, 2.0, FOLD).harmonics(STEP)
    assert np.allclose(omega, np.arange(15) * math.pi / 2.0)
    assert weights[0] == 1.0 and np.all(weights[1:] == 0.5)
    basis = ChebyshevBasis(15, 0.0096, RESTART)
    omega, weights = basis.harmonics(STEP)
    samples = np.array([basis(j * STEP) for j in range(96)])
    assert weights.sum() == pytest.approx(np.mean(np.sum(samples**2, axis=1)), rel=1e-9)
    for lag in (1, 7, 40):
        direct = np.mean(np.sum(samples * np.roll(samples, lag, axis=0), axis=1))
        assert np.sum(weights * np.cos(omega * lag * STEP)) == pytest.approx(direct, abs=1e-9)
    assert basis.harmonics(STEP)[0].max() <= math.pi / STEP * (1 + 1e-12)


def test_vvec_linear_equivalent_matches_the_adapting_fmu(fmu_dir: Path, plate_fmu: Path) -> None:
    """Q_eta = 1e4, where the adaptation adds stiffness: the linear equivalent (PD + integral +
    resonator bank) is within 5 % and 5 degrees of the measured compliance."""
    settings = ["Q_eta=1e4"]
    ctrl = fmu_dir / "ControllerVVEC.fmu"
    plate, controller = frf.pure_models(plate_fmu, ctrl, settings)
    loop = frf.LinearLoop(plate, controller, STEP)
    assert not loop.exact and loop.stable
    freqs = [50.0, 104.0, 180.0]
    measured = frf.measure(plate_fmu, ctrl, "f_ext", ["w_probe"], freqs,
                           frf.StepPlan(settle=0.3), settings, STEP)["w_probe"]
    analytic = loop.response("f_ext", "w_probe", freqs)
    assert np.all(np.abs(np.abs(measured / analytic) - 1) < 0.05)
    assert np.all(np.abs(np.degrees(np.angle(measured / analytic))) < 5.0)
    # ... and the adaptation's share is visible: the PD part alone (Q_eta = 0) is further off.
    pd = frf.LinearLoop(plate, make_controller("vvec", plate, Q_eta=0.0), STEP)
    assert np.max(np.abs(np.abs(measured / pd.response("f_ext", "w_probe", freqs)) - 1)) > 0.1


@pytest.mark.parametrize(("option", "message"), [
    (["--set", "bogus=1"], "unknown parameter 'bogus'"),
    (["--set", "plate.zetaa[1]=0.1"], "zetaa[1]"),
    (["--settle", "nan"], "--settle nan: must be in [0, 60] s"),
    (["--settle", "1e9"], "--settle 1000000000.0: must be in [0, 60] s"),
    (["--frequencies", "1e-9"], "frequency 1e-09 Hz must be in [0.1, 5000) Hz"),
])
def test_frf_refuses_what_it_cannot_use_in_one_line(
        fmu_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], option: list[str],
        message: str) -> None:
    code = cli(["frf", "--controller", "dvf", *option, "--fmus", str(fmu_dir),
                "--out", str(tmp_path), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2 and message in err and len(err.strip().splitlines()) == 1, err


def test_the_bode_phase_line_breaks_where_the_phase_wraps() -> None:
    f = np.array([10.0, 20.0, 30.0, 40.0])
    h = np.exp(1j * np.deg2rad([170.0, 179.0, -179.0, -170.0]))  # wraps between 20 and 30 Hz
    fl, pl = frf.phase_line(f, h)
    assert np.isnan(fl[2]) and np.isnan(pl[2]) and len(fl) == 5
    assert pl[[0, 1, 3, 4]] == pytest.approx([170.0, 179.0, -179.0, -170.0])
    smooth = np.exp(1j * np.deg2rad([10.0, 50.0, 90.0, 130.0]))
    assert not np.isnan(frf.phase_line(f, smooth)[1]).any()


def test_without_a_model_the_overview_measures_around_every_mode() -> None:
    modes = [57.0, 121.0]
    modelled = frf.overview_frequencies(modes, STEP, modelled=True)
    measured_only = frf.overview_frequencies(modes, STEP, modelled=False)
    assert len(modelled) == 8 and len(measured_only) >= 24
    for f0 in modes:
        near = [f for f in measured_only if 0.79 * f0 <= f <= 1.26 * f0]
        assert len(near) >= 7 and min(abs(f - f0) for f in near) < 1e-3
    assert max(frf.overview_frequencies([4000.0], STEP, modelled=False)) < 0.5 / STEP
