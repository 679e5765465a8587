"""The standalone controller FMUs with a C core (each law of cosim.build's STANDALONE_LAWS:
the law, the modal estimator and its discretization in C, no Python at run time) against their
Python FMUs:
closed loops through the master with the standalone plate, the controller alone with random
sensor voltages, changed step sizes and restored states, the same refusals."""

from __future__ import annotations

import json
import re
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from cosim.build import STANDALONE_LAWS
from cosim.fmi import FmuError, FmuInstance
from cosim.master import CoSimulation
from fmu_controller import CONTROLLERS
from fmu_runtime.parameters import declared

from helpers.standalone import RTOL, assert_runs_equal, outputs_of

LAWS = {"dvf": "ControllerDVF", "dob": "ControllerDOB", "vvec": "ControllerVVEC",
        "fbl": "ControllerFBL", "bsc": "ControllerBSC", "ppf": "ControllerPPF",
        "resonant": "ControllerResonant", "cppf": "ControllerCPPF", "lqg": "ControllerLQG",
        "fxlms": "ControllerFXLMS"}

# One xdist worker runs the standalone tests (--dist loadgroup): it builds the FMUs once.
pytestmark = pytest.mark.xdist_group("standalone")


def test_every_built_in_law_has_a_c_core(standalone_dir: Path) -> None:
    assert set(STANDALONE_LAWS) == set(LAWS) == set(CONTROLLERS)
    record = (standalone_dir / "standalone.txt").read_text()
    for identifier in LAWS.values():
        assert f"standalone/{identifier}.fmu\tstandalone FMI 2.0\t" in record
        md = read_model_description(str(standalone_dir / f"{identifier}.fmu"))
        assert "standalone" in md.generationTool
    assert "Python FMU, copied" not in record


SETTINGS = {
    "default": [],
    "limits": ["ctrl.v_max=150", "ctrl.slew_rate=3e5", "ctrl.E_max=9e5", "plate.pulse_F=40"],
    "design": ["ctrl.est_bandwidth=4000", "ctrl.est_damping=0.9",
               "zeta[1]=0.02", "patch_x[1]=0.12", "patch_y[2]=0.15", "patch_model=1",
               "plate.pulse_F=60", "plate.pulse_T=0.02"],
}
LAW_SETTINGS = {
    "dvf": {"gains": ["ctrl.G_v=150"], "zeta_add": ["ctrl.zeta_add=0.08", "patch_model=1"],
            # the roll-off estimator behind the sensor low-pass
            "roll-off": ["ctrl.sensor_lowpass_hz=2000"],
            "roll-off, 8th order": ["ctrl.sensor_lowpass_hz=4000", "ctrl.sensor_lowpass_order=8",
                                    "patch_model=1"]},
    "dob": {"gains": ["ctrl.dob_share=0.7", "ctrl.dob_bandwidth=300"],
            "zeta_add": ["ctrl.zeta_add=0.08", "zeta[2]=0.02"]},
    "vvec": {"gains": ["ctrl.Q_eta=500", "ctrl.Q_M=0.1", "ctrl.kappa=0.2", "ctrl.Lambda=40"],
             "adapt_time": ["ctrl.adapt_time=1", "ctrl.fat_window=0.05", "ctrl.fat_n=9"],
             # the restarted window's gains: the sampled basis's spectrum
             "adapt_time, restart": ["ctrl.adapt_time=1", "ctrl.fat_window=0.05",
                                     "ctrl.fat_mapping=1"],
             "adapt_time, period": ["ctrl.period=0.01", "ctrl.adapt_time=0.5", "ctrl.fat_n=5"],
             "zeta_add": ["ctrl.zeta_add=0.08", "patch_model=1"],
             "sigma, period": ["ctrl.drift=2", "ctrl.sigma_leak=2", "ctrl.period=0.01",
                               "ctrl.fat_n=5"],
             "augmented": ["ctrl.v_max=30", "ctrl.saturation_adaptation=1",
                           "plate.pulse_F=100"],
             "roll-off": ["ctrl.sensor_lowpass_hz=600", "ctrl.sensor_lowpass_order=3"]},
    "fbl": {"gains": ["ctrl.K_p=5000", "ctrl.K_d=60", "ctrl.Theta=2", "ctrl.Q_eta=300"],
            "augmented": ["ctrl.v_max=30", "ctrl.saturation_adaptation=1",
                          "plate.pulse_F=100"]},
    "ppf": {"gains": ["ctrl.g=0.8", "ctrl.zeta_f=0.1", "ctrl.filter_ratio=1.2"],
            "slow filters": ["ctrl.filter_ratio=0.6", "ctrl.zeta_f=0.9", "patch_model=1"],
            # the filters' H-infinity tuning (a Nelder-Mead search per mode)
            "H-infinity": ["ctrl.zeta_f=0", "ctrl.filter_ratio=0", "ctrl.g=0.8",
                           "zeta[1]=0.02"],
            "H-infinity ratio": ["ctrl.filter_ratio=0", "ctrl.g=0.3"]},
    # 50 harmonics: an augmented matrix of 204 (scipy's expm changes its norm estimates at 200)
    "resonant": {"gains": ["ctrl.G_v=200", "ctrl.period=0.01", "ctrl.K_r=1e5",
                           "ctrl.n_harmonics=3"],
                 "damped": ["ctrl.period=0.004", "ctrl.zeta_r=0.05", "patch_model=1"],
                 "50 harmonics": ["ctrl.period=0.002", "ctrl.n_harmonics=50", "ctrl.K_r=1e3"]},
    "cppf": {"gains": ["ctrl.g=0.7", "ctrl.zeta_f=0.2", "ctrl.filter_ratio=1.1"],
             "roll-off": ["ctrl.sensor_lowpass_hz=2000"]},
    "fxlms": {"gains": ["ctrl.period=0.01", "ctrl.n_harmonics=3", "ctrl.adapt_time=0.05"],
              "laminate, strong feedback": ["ctrl.period=0.01", "ctrl.n_harmonics=4",
                                            "ctrl.adapt_time=0.05", "ctrl.G_v=500",
                                            "patch_model=1"]},
    # the weights' extremes: there scipy's Riccati solution alone is 1e-10 off
    "lqg": {"gains": ["ctrl.lqr_deflection=2e-5", "ctrl.kf_noise=3e-3"],
            "cheap voltage": ["ctrl.lqr_voltage=1e5"],
            "quiet plate": ["ctrl.kf_force=0.01", "patch_model=1"]},
    "bsc": {"gains": ["ctrl.c1=30", "ctrl.Q_eta=300", "ctrl.m_min_ratio=0.5"],
            "default c2, adapt_time": ["ctrl.c2=0", "ctrl.adapt_time=1", "ctrl.fat_window=0.05"],
            "adapt_time, period": ["ctrl.period=0.01", "ctrl.adapt_time=0.5"],
            "sigma, period": ["ctrl.drift=2", "ctrl.period=0.01", "ctrl.fat_n=5"]},
}
ALL_CASES = [(law, name, [*SETTINGS[name], *LAW_SETTINGS[law]["gains"]])
             for law in sorted(LAWS) for name in sorted(SETTINGS)]
ALL_CASES += [(law, name, settings) for law in sorted(LAWS)
              for name, settings in LAW_SETTINGS[law].items() if name != "gains"]
CASES = [case for case in ALL_CASES if case[0] != "lqg"]
LQG_CASES = [case[1:] for case in ALL_CASES if case[0] == "lqg"]


def standalone_loop(standalone_dir: Path, law: str, settings: list[str]) -> dict:
    results = CoSimulation(standalone_dir / "Plate.fmu", standalone_dir / f"{LAWS[law]}.fmu",
                           settings, leave_unconnected=["f_ext"]).run(0.06, 1e-4)
    return dict(results.columns)


@pytest.mark.parametrize(("law", "case", "settings"), CASES,
                         ids=[f"{law}-{case}" for law, case, _ in CASES])
def test_closed_loops_equal_the_python_fmus(fmu_dir: Path, standalone_dir: Path, law: str,
                                           case: str, settings: list[str]) -> None:
    """To 1e-12 of each quantity's range; with the augmented error at the voltage limit to
    1e-11: there the weights integrate the shortfall filter over every clipped step, and the
    filter's input column (an exponential's entry of order h^2, formed by cancellation) differs
    from scipy's by 2e-14 of itself, as two roundings of the same formula do."""
    python = dict(CoSimulation(fmu_dir / "Plate.fmu", fmu_dir / f"{LAWS[law]}.fmu", settings,
                               leave_unconnected=["f_ext"]).run(0.06, 1e-4).columns)
    assert np.abs(python["ctrl.v_act[1]"]).max() > 1.0  # the law acted
    assert_runs_equal(python, standalone_loop(standalone_dir, law, settings),
                      1e-11 if case == "augmented" else RTOL)


@pytest.mark.parametrize(("case", "settings"), LQG_CASES, ids=[c for c, _ in LQG_CASES])
def test_lqg_equals_the_python_fmu_at_the_weights_extremes(
        fmu_dir: Path, standalone_dir: Path, case: str, settings: list[str]) -> None:
    """The standalone LQG solves its Riccati equations by doubling, the Python law by scipy's
    Schur method refined by Newton's method (lqg.stabilising_riccati): both reach the
    solution to rounding, where scipy's alone is 1e-10 off, so the loops agree to 1e-12."""
    standalone = standalone_loop(standalone_dir, "lqg", settings)
    python = dict(CoSimulation(fmu_dir / "Plate.fmu", fmu_dir / "ControllerLQG.fmu", settings,
                               leave_unconnected=["f_ext"]).run(0.06, 1e-4).columns)
    assert np.abs(python["ctrl.v_act[1]"]).max() > 1.0  # the law acted
    assert_runs_equal(python, standalone)


OBSERVER_LOOPS = {
    "dvf": ["ctrl.observer_modes=6"],
    "dvf, low-pass, laminate": ["ctrl.observer_modes=6", "ctrl.sensor_lowpass_hz=2000",
                                "patch_model=1", "patch_y[2]=0.15"],
    "vvec": ["ctrl.observer_modes=6", "zeta[1]=0.02"],
    "lqg": ["ctrl.observer_modes=6"]}


@pytest.mark.parametrize("case", sorted(OBSERVER_LOOPS))
def test_the_residual_mode_observer_equals_the_python_fmus_on_a_truer_plate(
        fmu_dir: Path, standalone_dir: Path, case: str) -> None:
    """A 2-mode law with the residual-mode observer (``observer_modes = 6``: its Kalman filter
    models four residual modes and tells them apart) on the 6-mode truth plate (where DVF
    without it is unstable): both folders' loops to 1e-12."""
    from cosim.locate import truth_plate

    law, settings = case.split(",")[0], OBSERVER_LOOPS[case]
    runs = [dict(CoSimulation(truth_plate(folder, 6, quiet=True),
                              folder / f"{LAWS[law]}.fmu", settings,
                              leave_unconnected=["f_ext"]).run(0.06, 1e-4).columns)
            for folder in (fmu_dir, standalone_dir)]
    python, standalone = runs
    assert np.abs(python["ctrl.v_act[1]"]).max() > 1.0  # the law acted
    assert np.abs(python["plate.q[1]"]).max() < 1e-3  # and the loop is stable
    assert_runs_equal(python, standalone)


ALONE = {"dob": ("dob", {"G_v": 120.0, "dob_share": 0.5, "slew_rate": 4e5}),
         # (a low-pass below the Nyquist frequency of both step sizes)
         "dvf": ("dvf", {"G_v": 150.0, "sensor_lowpass_hz": 1500.0, "sensor_lowpass_order": 3}),
         "ppf": ("ppf", {"g": 0.7, "zeta_f": 0.2, "filter_ratio": 0.9, "slew_rate": 4e5}),
         "resonant": ("resonant", {"period": 0.005, "n_harmonics": 4, "zeta_r": 0.01,
                                   "slew_rate": 4e5}),
         "cppf": ("cppf", {"g": 0.6, "zeta_f": 0.3, "filter_ratio": 0.8, "v_max": 80.0}),
         "lqg": ("lqg", {"lqr_voltage": 30.0, "kf_force": 10.0}),
         "fxlms": ("fxlms", {"period": 0.004, "n_harmonics": 2, "adapt_time": 0.02,
                             "G_v": 200.0}),
         # the residual-mode observer: its model's plate, Kalman gain and sensor low-pass
         "dvf, observer": ("dvf", {"observer_modes": 8, "sensor_lowpass_hz": 1500.0,
                                   "sensor_lowpass_order": 3, "patch_model": 1,
                                   "zeta[2]": 0.02}),
         "vvec, observer": ("vvec", {"observer_modes": 16, "est_bandwidth": 3000.0}),
         "lqg, observer": ("lqg", {"observer_modes": 2, "patch_model": 1})}


@pytest.mark.parametrize("case", sorted(ALONE))
def test_the_controller_alone_with_step_changes_and_states(fmu_dir: Path,
                                                           standalone_dir: Path,
                                                           case: str) -> None:
    """Random sensor voltages, a step size that changes (the estimator and the law's filters
    are discretized again), a state serialized at step 8 and restored in a fresh instance."""
    law, parameters = ALONE[case]
    rng = np.random.default_rng(3)
    sensed = rng.normal(0.0, 0.5, (16, 2))
    steps = [1e-4] * 6 + [2.5e-4] * 6 + [1e-4] * 4
    runs = []
    for folder in (fmu_dir, standalone_dir):
        path = folder / f"{LAWS[law]}.fmu"
        with FmuInstance(path) as fmu, FmuInstance(path) as other:
            fmu.initialize(parameters=parameters)
            refs = [fmu.vr("v_sens[1]"), fmu.vr("v_sens[2]")]
            rows, t, data = [outputs_of(fmu)], 0.0, b""
            for k, h in enumerate(steps):
                if k == 8:
                    data = fmu.serialize_state(fmu.get_state())
                fmu.set_reals(refs, list(sensed[k]))
                fmu.do_step(t, h)
                t += h
                rows.append(outputs_of(fmu))
            other.set_state(other.deserialize_state(data))
            again, t = [], sum(steps[:8])
            for k in range(8, len(steps)):
                other.set_reals(refs, list(sensed[k]))
                other.do_step(t, steps[k])
                t += steps[k]
                again.append(outputs_of(other))
            assert np.array_equal(np.array(rows[9:]), np.array(again))
            runs.append(np.array(rows))
    python, standalone = runs
    for cols in (slice(0, 2), slice(2, 4), slice(4, 6)):  # v_act, q_hat, qd_hat
        assert (np.abs(standalone[:, cols] - python[:, cols]).max()
                <= RTOL * np.abs(python[:, cols]).max())


def randomised_gains(law: str) -> dict[str, float]:
    """Every scalar Real gain of the law with a nonzero default (a zero asks for a design the
    value then replaces) scaled by a random factor in [0.7, 1.4], kept within its bounds; a
    load period of about 10 ms for the laws that take one."""
    rng = np.random.default_rng(sum(map(ord, law)))
    gains_type = CONTROLLERS[law].gains_type
    defaults = gains_type()
    settings = {}
    for parameter in declared(gains_type):
        value = getattr(defaults, parameter.name)
        if parameter.name == "period":
            value = 0.01
        if parameter.kind != "Real" or parameter.per or not value:
            continue
        factor = rng.uniform(0.7, 1.4)
        high = parameter.high
        if high is not None and value * factor >= high:
            factor = rng.uniform(0.7, 1.0)
        settings[parameter.name] = float(value * factor)
    return settings


@pytest.mark.parametrize("law", sorted(LAWS))
def test_randomised_gains_step_as_in_the_python_fmu(fmu_dir: Path, standalone_dir: Path,
                                                   law: str) -> None:
    """The controller alone with randomised gains (``randomised_gains``) on random sensor
    voltages, the step size changed midway: the Python FMU's outputs to 1e-12 of their range."""
    settings = randomised_gains(law)
    assert len(settings) >= 3  # the law's own gains and the estimator's
    sensed = np.random.default_rng(11).normal(0.0, 0.3, (12, 2))
    steps = [1e-4] * 6 + [2e-4] * 6
    runs = []
    for folder in (fmu_dir, standalone_dir):
        with FmuInstance(folder / f"{LAWS[law]}.fmu") as fmu:
            fmu.initialize(parameters=settings)
            refs = [fmu.vr("v_sens[1]"), fmu.vr("v_sens[2]")]
            rows, t = [], 0.0
            for k, h in enumerate(steps):
                fmu.set_reals(refs, list(sensed[k]))
                fmu.do_step(t, h)
                t += h
                rows.append(outputs_of(fmu))
            runs.append(np.array(rows))
    python, standalone = runs
    for cols in (slice(0, 2), slice(2, 4), slice(4, 6)):  # v_act, q_hat, qd_hat
        assert (np.abs(standalone[:, cols] - python[:, cols]).max()
                <= RTOL * np.abs(python[:, cols]).max()), (cols, settings)


def test_compare_runs_the_laws_from_the_standalone_folder(fmu_dir: Path, standalone_dir: Path,
                                                          tmp_path: Path) -> None:
    """`cosim compare --fmus fmus/standalone` on the periodic scenario, whose period reaches the
    resonant law, FxLMS and the FAT laws' restarted window: the laws' metrics are those of the
    Python FMUs' folder."""
    from cosim.cli import main as cli

    laws = ["vvec", "resonant", "fxlms", "lqg"]
    metrics = {}
    for name, folder in (("python", fmu_dir), ("standalone", standalone_dir)):
        assert cli(["compare", "--fmus", str(folder), "--scenario", "periodic",
                    "--controllers", ",".join(laws), "--stop-time", "0.04", "--quiet",
                    "--out", str(tmp_path / name)]) == 0
        metrics[name] = json.loads((tmp_path / name / "metrics.json").read_text())["metrics"]
    assert set(metrics["standalone"]) == {"open-loop", *laws}
    for run, expected in metrics["python"].items():
        got = metrics["standalone"][run]
        for key in ("rms_q_m", "peak_q_m", "peak_voltage_V", "rms_voltage_V"):
            assert got[key] == pytest.approx(expected[key], rel=1e-12, abs=1e-300), (run, key)


def refusal(path: Path, action: str) -> str:
    with FmuInstance(path) as fmu:
        try:
            if action == "G_v":
                fmu.set(G_v=-1.0)
            elif action == "est_damping":
                fmu.set(est_damping=1.5)
            elif action == "layout":  # both patches on one line x = 0.2: mode shapes alike
                fmu.enter_initialization()
                fmu.set_values({"patch_x[1]": 0.2, "patch_x[2]": 0.2, "patch_y[1]": 0.1,
                                "patch_y[2]": 0.25})
                fmu.exit_initialization()
            elif action == "overlap":
                fmu.enter_initialization()
                fmu.set_values({"patch_x[2]": 0.11})
                fmu.exit_initialization()
            elif action == "long step":
                fmu.initialize()
                fmu.do_step(0.0, 2.0)
            elif action == "observer_modes":  # fewer than the modes it controls
                fmu.enter_initialization()
                fmu.set_values({"observer_modes": 1})
                fmu.exit_initialization()
        except FmuError as exc:
            return "; ".join(m.message for m in exc.messages)
    raise AssertionError(f"{action} was accepted")


@pytest.mark.parametrize("action", ["G_v", "est_damping", "layout", "overlap", "long step",
                                    "observer_modes"])
def test_refusals_are_the_python_fmus_in_its_words(fmu_dir: Path, standalone_dir: Path,
                                                   action: str) -> None:
    expected = refusal(fmu_dir / "ControllerDVF.fmu", action)
    words = refusal(standalone_dir / "ControllerDVF.fmu", action)
    if action == "layout":  # the condition number of a singular matrix is rounding noise
        number = r"condition number [^ ]+ >"
        assert re.sub(number, "#", words) == re.sub(number, "#", expected)
    else:
        assert words == expected


def test_a_low_pass_above_the_nyquist_frequency_discards_the_step_in_the_python_fmus_words(
        fmu_dir: Path, standalone_dir: Path) -> None:
    """At the first step, whose size sets the Nyquist frequency, both FMUs discard the step in
    the same words, nothing changed: the state from before it, restored, steps at a shorter
    size as a fresh instance does."""
    words, outputs = [], []
    for folder in (fmu_dir, standalone_dir):
        path = folder / "ControllerDVF.fmu"
        with FmuInstance(path) as fmu, FmuInstance(path) as fresh:
            for instance in (fmu, fresh):
                instance.initialize(parameters={"sensor_lowpass_hz": 6000.0})
                instance.set(**{"v_sens[1]": 0.3, "v_sens[2]": -0.1})
            before = fmu.get_state()
            with pytest.raises(FmuError) as caught:
                fmu.do_step(0.0, 1e-4)
            assert caught.value.discard, caught.value
            words.append("; ".join(m.message for m in caught.value.messages))
            fmu.set_state(before)
            fmu.do_step(0.0, 5e-5)
            fresh.do_step(0.0, 5e-5)
            assert np.array_equal(outputs_of(fmu), outputs_of(fresh))
            outputs.append(outputs_of(fmu))  # (v_act, q_hat, qd_hat)
    assert words[0] == words[1] == (
        "parameter 'sensor_lowpass_hz' = 6000 Hz must be below the Nyquist frequency "
        "1 / (2 h) = 5000 Hz of the step h = 0.0001 s; lower it or shorten the step"), words
    assert all(np.abs(o[2:4]).max() > 0 for o in outputs)  # (the estimates moved)


def test_fxlms_refuses_a_short_adapt_time_in_the_python_fmus_words(fmu_dir: Path,
                                                                  standalone_dir: Path) -> None:
    words = []
    for folder in (fmu_dir, standalone_dir):
        with FmuInstance(folder / "ControllerFXLMS.fmu") as fmu:
            fmu.enter_initialization()
            fmu.set_values({"period": 0.01, "adapt_time": 0.04})
            with pytest.raises(FmuError) as caught:
                fmu.exit_initialization()
            words.append("; ".join(m.message for m in caught.value.messages))
    assert "parameter 'adapt_time' = 0.04 s is shorter than 5 periods (0.05 s)" in words[0]
    assert words[1] == words[0]


def test_the_controllers_need_only_the_c_library(standalone_dir: Path, tmp_path: Path) -> None:
    for identifier in LAWS.values():
        with zipfile.ZipFile(standalone_dir / f"{identifier}.fmu") as archive:
            archive.extractall(tmp_path / identifier)
            assert not [n for n in archive.namelist() if n.startswith("resources/")]
        needed = subprocess.run(["readelf", "-d", str(tmp_path / identifier / "binaries" /
                                                      "linux64" / f"{identifier}.so")],
                                capture_output=True, text=True, check=True).stdout
        assert {line.split("[")[1].rstrip("]") for line in needed.splitlines()
                if "(NEEDED)" in line} == {"libc.so.6", "libm.so.6"}


@pytest.mark.parametrize("settings", [
    {"zeta_add": 0.08, "kappa": 2.0},  # the robust term alone adds more damping
    {"adapt_time": 0.5},  # shorter than 5 periods of the basis (fat_window 2 s)
    {"adapt_time": 0.04, "fat_window": 0.001},  # shorter than the sliding surface's 1/Lambda
], ids=["zeta_add", "adapt_time-basis", "adapt_time-surface"])
def test_vvec_refuses_its_gains_in_the_python_fmus_words(fmu_dir: Path, standalone_dir: Path,
                                                         settings: dict) -> None:
    words = []
    for folder in (fmu_dir, standalone_dir):
        with FmuInstance(folder / "ControllerVVEC.fmu") as fmu:
            fmu.enter_initialization()
            fmu.set_values(settings)
            with pytest.raises(FmuError) as caught:
                fmu.exit_initialization()
            words.append("; ".join(m.message for m in caught.value.messages))
    assert words[0] == words[1]
    assert "invalid parameters: parameter '" in words[0]


def test_the_ssp_export_packages_the_standalone_fmus(standalone_dir: Path,
                                                    tmp_path: Path) -> None:
    """``cosim export`` of the standalone folder: fmpy's SSP runner (Jacobi, the values from
    the packaged SSV) gives the master's result with the same FMUs."""
    from fmpy.ssp.simulation import simulate_ssp
    from fmpy.ssp.ssd import read_ssv

    from cosim.export import export_ssp

    settings = ["plate.pulse_F=20", "plate.pulse_T=0.02", "K_ds=200", "zeta[1]=0.01",
                "plate.inplane=movable"]
    plate, ctrl = standalone_dir / "Plate.fmu", standalone_dir / "ControllerVVEC.fmu"
    ssp = export_ssp(tmp_path / "standalone.ssp", plate, ctrl, settings, 1e-4, 0.01)
    with zipfile.ZipFile(ssp) as archive:  # (the export's copies: Enumerations as Integers)
        for name in ("Plate", "ControllerVVEC"):
            packaged = tmp_path / f"{name}.fmu"
            packaged.write_bytes(archive.read(f"resources/{name}.fmu"))
            assert "standalone" in read_model_description(str(packaged)).generationTool
    reference = CoSimulation(plate, ctrl, settings, leave_unconnected=["f_ext"]).run(
        0.01, 1e-4, "jacobi")
    expected = reference["plate.v_sens[1]"][1:]
    values = read_ssv(str(ssp), resource="resources/parameters.ssv")
    got = simulate_ssp(str(ssp), stop_time=0.01, step_size=1e-4,
                       parameter_set=values)["plate.v_sens[1]"][: len(expected)]
    assert len(got) == len(expected)
    assert np.abs(got - expected).max() <= 1e-12 * np.abs(expected).max()


@pytest.mark.parametrize("law, settings", [
    ("fbl", {"adapt_time": 200.0, "fat_window": 0.05, "K_p": 5000.0, "K_d": 60.0}),
    ("fbl", {"adapt_time": 30.0, "fat_window": 0.05}),  # its default K_p, K_d
    ("fbl", {"adapt_time": 200.0, "period": 0.01, "K_p": 5000.0, "K_d": 60.0}),
    ("bsc", {"adapt_time": 1.0, "fat_window": 0.05, "c2": 0.0}),
    ("bsc", {"adapt_time": 1.0, "fat_window": 0.05, "fat_mapping": 1, "c2": 0.0}),
], ids=["fbl-gains", "fbl-defaults", "fbl-period", "bsc", "bsc-restart"])
def test_adapt_time_sets_the_same_gains(fmu_dir: Path, standalone_dir: Path, law: str,
                                        settings: dict) -> None:
    """The controller alone, a few steps of random sensor voltages: adapt_time's gains (with
    FBL's Lyapunov-matrix driver, whose gains are in the 1e8 and whose loop with the plate
    runs at hundreds of kV, too far from any real drive to compare in a loop). With FBL's
    default K_p, K_d to 1e-11: scipy's Schur-method solution of the Lyapunov equation (the
    reference) is off the closed form the C code uses by 5e-13 in P's coupling entry, and the
    gains of 1e8 carry that into the voltages. FBL on the restarted window to 1e-11 too: the
    basis's spectrum comes from another FFT than numpy's (1e-16 apart), and the same gains
    carry it."""
    sensed = np.random.default_rng(5).normal(0.0, 0.2, (8, 2))
    runs = []
    for folder in (fmu_dir, standalone_dir):
        with FmuInstance(folder / f"{LAWS[law]}.fmu") as fmu:
            fmu.initialize(parameters=settings)
            refs = [fmu.vr("v_sens[1]"), fmu.vr("v_sens[2]")]
            rows = []
            for k in range(len(sensed)):
                fmu.set_reals(refs, list(sensed[k]))
                fmu.do_step(k * 1e-4, 1e-4)
                rows.append(outputs_of(fmu))
            runs.append(np.array(rows))
    python, standalone = runs
    rtol = 1e-11 if law == "fbl" and ("K_p" not in settings or "period" in settings) else RTOL
    for cols in (slice(0, 2), slice(2, 4), slice(4, 6)):  # v_act, q_hat, qd_hat
        assert (np.abs(standalone[:, cols] - python[:, cols]).max()
                <= rtol * np.abs(python[:, cols]).max())
