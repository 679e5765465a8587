"""Controller studies on dask.distributed: sweeps, resume, failures, worker loss, scorecard.

The clusters are real: a LocalCluster of worker processes, and a scheduler and workers started
here as subprocesses (``dask scheduler``, ``dask worker``) on localhost and stopped after."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from cosim.actuation import Amplifier
from cosim.cli import main as cli
from cosim.locate import OPEN_LOOP
from cosim.master import CoSimulation
from cosim.results import run_metrics
from cosim.scenarios import SCENARIOS
from cosim.study import (
    METRICS,
    Condition,
    SweepSpec,
    Variation,
    battery_scenarios,
    load_runs,
    plan,
    run_sweep,
    score,
    score_spec,
    study_metrics,
    summarize,
    unit_samples,
)
from cosim.system import ConfigurationError
from fmu_plate import PlateParams

from helpers.outside_fmus import build_outside_fmu

BIN = Path(sys.executable).parent
WORKER_ENV = {**os.environ, "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1"}


# ---- the study definition (no cluster) ------------------------------------------------------
def test_variations_parse_and_say_what_is_wrong() -> None:
    rel = Variation.parse("plate.E=10%")
    assert rel.bounds(200e9) == pytest.approx((180e9, 220e9))
    assert rel.value(200e9, 0.25) == pytest.approx(190e9)
    absolute = Variation.parse("plate.zeta[1]=0.002:0.02")
    assert absolute.bounds(0.005) == (0.002, 0.02) and absolute.value(0.005, 1.0) == 0.02
    for text, message in [("plate.E", "must look like NAME=10% or NAME=LOW:HIGH"),
                          ("plate.E=150%", r"relative spread must be in \(0 %, 100 %\)"),
                          ("plate.E=0%", r"relative spread must be in \(0 %, 100 %\)"),
                          ("plate.E=3:1", "finite LOW < HIGH"),
                          ("plate.E=wide", "SPREAD must be a percentage")]:
        with pytest.raises(ConfigurationError, match=message):
            Variation.parse(text)
    with pytest.raises(ConfigurationError, match="the nominal value is 0"):
        Variation.parse("plate.pulse_t0=10%").bounds(0.0)


def test_samples_are_seeded_and_the_grid_is_a_full_factorial() -> None:
    first = unit_samples(3, 5, seed=11)
    assert first.shape == (5, 3) and np.all((first >= 0) & (first < 1))
    assert np.array_equal(first, np.random.default_rng(11).random((5, 3)))
    assert not np.array_equal(first, unit_samples(3, 5, seed=12))
    grid = unit_samples(2, 3, seed=0, grid=True)
    assert grid.shape == (9, 2)
    assert {tuple(row) for row in grid} == {(a, b) for a in (0, 0.5, 1) for b in (0, 0.5, 1)}
    with pytest.raises(ConfigurationError, match="--samples must be >= 1"):
        unit_samples(1, 0, seed=0)


def test_the_plan_keys_runs_by_what_defines_them(fmu_dir: Path) -> None:
    spec = SweepSpec(controllers=["dvf", "ppf"], scenarios=["impulse", "sine"],
                     vary=["plate.E=10%", "ctrl.G_v=100:200"], samples=3, seed=5,
                     stop_time=0.05, fmu_dir=fmu_dir)
    runs, blobs = plan(spec)
    assert len(runs) == 2 * 3 * 3 and len({r.key for r in runs}) == len(runs)
    assert len(blobs) == 3  # the plate and two controllers, by content hash
    u = np.random.default_rng(5).random((3, 2))
    dvf = [r for r in runs if r.controller == "dvf" and r.scenario == "impulse"]
    assert [r.values["plate.E"] for r in dvf] == pytest.approx(210e9 * (0.9 + 0.2 * u[:, 0]))
    assert [r.values["ctrl.G_v"] for r in dvf] == pytest.approx(100 + 100 * u[:, 1])
    assert f"plate.E={dvf[1].values['plate.E']!r}" in dvf[1].assignments
    open_loop = [r for r in runs if r.controller == OPEN_LOOP]
    assert all(math.isnan(r.values["ctrl.G_v"]) for r in open_loop)  # no controller to vary
    assert {r.reference_key for r in dvf} <= {r.key for r in open_loop}
    # The same definition gives the same keys; any change of it gives new ones.
    assert [r.key for r in plan(spec)[0]] == [r.key for r in runs]
    spec.step = 5e-5
    assert not {r.key for r in plan(spec)[0]} & {r.key for r in runs}
    with pytest.raises(ConfigurationError, match="unknown"):
        SweepSpec(controllers=["dvf"], scenarios=["bogus"])
    with pytest.raises(ConfigurationError, match="no FMU of this study has a parameter 'Gv'"):
        plan(SweepSpec(controllers=["dvf"], vary=["ctrl.Gv=1:2"], fmu_dir=fmu_dir))
    with pytest.raises(ConfigurationError, match="only Real parameters can be varied"):
        plan(SweepSpec(controllers=["dvf"], vary=["plate.inplane=0:1"], fmu_dir=fmu_dir))


def test_the_nominal_of_a_variation_is_the_value_the_fmus_get(fmu_dir: Path) -> None:
    """The nominal follows the master's assignment rule (resolve_assignments): per FMU, the
    last assignment that reaches it. A variation of NAME sets it on both FMUs, so it is refused
    when they hold different values without it."""
    default = PlateParams().zeta
    assert default != 0.02

    def varied(fixed: list[str], vary: str) -> list[float]:
        spec = SweepSpec(controllers=["dvf"], scenarios=["impulse"], fixed=fixed, vary=[vary],
                         samples=3, seed=4, fmu_dir=fmu_dir)
        return [r.values[vary.split("=")[0]] for r in plan(spec)[0] if r.controller == "dvf"]

    u = np.random.default_rng(4).random((3, 1))[:, 0]
    spread = 0.9 + 0.2 * u
    assert varied(["ctrl.zeta[1]=0.02"], "ctrl.zeta[1]=10%") == pytest.approx(0.02 * spread)
    assert varied(["ctrl.zeta[1]=0.02"], "plate.zeta[1]=10%") == pytest.approx(default * spread)
    assert varied(["ctrl.zeta[1]=0.02", "zeta[1]=0.03"], "zeta[1]=10%") == \
        pytest.approx(0.03 * spread)
    # Before, the plate's value served as the controller's nominal too.
    for fixed in (["ctrl.zeta[1]=0.02"], ["zeta[1]=0.03", "ctrl.zeta[1]=0.02"]):
        with pytest.raises(ConfigurationError) as err:
            varied(fixed, "zeta[1]=10%")
        assert "ctrl.zeta[1] = 0.02" in str(err.value) and "vary plate.zeta[1]" in str(err.value)
    # The value is typed by the master's rule: a bad number is a configuration error.
    with pytest.raises(ConfigurationError, match="plate.E is Real: 'abc' is not a number"):
        varied(["plate.E=abc"], "plate.E=10%")


def test_row_metrics_equal_the_run_metrics(fmu_dir: Path) -> None:
    scenario = SCENARIOS["impulse"]
    settings = scenario.assignments()

    def run(ctrl: str | None):  # noqa: ANN202
        return CoSimulation(fmu_dir / "Plate.fmu", fmu_dir / ctrl if ctrl else None, settings,
                            leave_unconnected=["f_ext"],
                            skip_foreign_parameters=ctrl is None).run(0.1, 1e-4)

    open_loop, controlled = run(None), run("ControllerDVF.fmu")
    reference = {"status": "ok", **study_metrics(open_loop, None, scenario)}
    got = study_metrics(controlled, reference, scenario)
    expected = run_metrics(controlled, open_loop, scenario)
    assert got["attenuation_db"] == expected["attenuation_dB"] < -5
    assert got["settling_s"] == expected["settling_time_s"]
    assert got["peak_v"] == expected["peak_voltage_V"] > 0
    assert got["rms_v"] == expected["rms_voltage_V"]
    assert reference["attenuation_db"] == 0.0
    assert reference["settling_s"] == expected["open_loop_settling_time_s"]


def test_a_line_cut_by_a_crash_is_dropped_and_appending_goes_on(tmp_path: Path) -> None:
    from cosim.study import RowWriter, columns_for

    columns = columns_for(["plate.E"])
    writer = RowWriter(tmp_path / "runs.csv", columns)
    writer.write({"key": "a", "controller": "dvf", "scenario": "impulse", "sample": 0,
                  "plate.E": 2.1e11, "status": "ok", "error": "", "attenuation_db": -12.5,
                  "settling_s": math.inf, "wall_s": 0.25})
    writer.close()
    with (tmp_path / "runs.csv").open("a") as fh:
        fh.write("b,dvf,impulse,1,2.2e11,o")  # the client died in the middle of a row
    writer = RowWriter(tmp_path / "runs.csv", columns)
    writer.write({"key": "c", "controller": "ppf", "scenario": "sine", "sample": 0,
                  "plate.E": 1.9e11, "status": "failed", "error": "CoSimulationError: x\ny"})
    writer.close()
    runs = load_runs(tmp_path)
    assert runs["key"].tolist() == ["a", "c"]
    assert runs.loc[0, "settling_s"] == math.inf and runs.loc[0, "plate.E"] == 2.1e11
    assert runs.loc[1, "status"] == "failed" and math.isnan(runs.loc[1, "attenuation_db"])
    assert runs.loc[1, "error"] == "CoSimulationError: x | y"  # one line per row
    assert len((tmp_path / "runs.csv").read_text().splitlines()) == 3


def test_a_finished_sweeps_table_is_in_the_plans_order_with_its_history_kept(
        tmp_path: Path) -> None:
    from cosim.study import RowWriter, columns_for
    from cosim.study.table import put_in_plan_order

    columns = columns_for([])
    writer = RowWriter(tmp_path / "runs.csv", columns)
    finished = [("c", "ok", -3.0), ("old", "ok", -9.0), ("a", "failed", math.nan),
                ("b", "ok", -1.0), ("a", "ok", -2.0)]  # the order runs came back in
    for key, status, attenuation in finished:
        writer.write({"key": key, "controller": "dvf", "scenario": "impulse", "sample": 0,
                      "status": status, "attenuation_db": attenuation})
    writer.close()
    put_in_plan_order(tmp_path / "runs.csv", {"a": 0, "b": 1, "c": 2})
    lines = (tmp_path / "runs.csv").read_text().splitlines()
    assert [line.split(",")[0] for line in lines] == ["key", "a", "a", "b", "c", "old"]
    runs = load_runs(tmp_path)
    assert runs["key"].tolist() == ["a", "b", "c", "old"]
    assert runs.loc[0, "status"] == "ok" and runs.loc[0, "attenuation_db"] == -2.0  # last wins
    assert not (tmp_path / "runs.csv.sorting").exists()


def test_a_second_sweep_into_the_same_folder_is_refused_while_the_first_runs(
        fmu_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Its rows would go to a file the first sweep's final rewrite replaces."""
    from cosim.study.table import sweep_lock

    out = tmp_path / "shared"
    arguments = ["sweep", "--controllers", "dvf", "--scenarios", "impulse", "--stop-time",
                 "0.01", "--fmus", str(fmu_dir), "--out", str(out), "--quiet"]
    with sweep_lock(out):  # (the first sweep)
        assert cli(arguments) == 2
        assert "another sweep is writing to" in capsys.readouterr().err
        assert not (out / "runs.csv").exists()
    with sweep_lock(out):  # released: the next one may run
        pass


def test_the_disturbance_library() -> None:
    assert {"static-load", "slow-load", "sine", "noise", "impulse", "amplitude-0.5",
            "amplitude-1"} <= set(battery_scenarios())
    assert score_spec("dvf").scenarios == battery_scenarios()  # what a scorecard runs
    noise = SCENARIOS["noise"].f_ext()
    samples = np.array([noise(k * 1e-3) for k in range(20000)])
    assert np.sqrt(np.mean(samples**2)) == pytest.approx(1.0, rel=0.03)
    assert noise(0.0123) == noise(0.0125) != noise(0.0131)  # held over 1 ms
    assert SCENARIOS["noise"].f_ext()(3.7) == noise(3.7)  # seeded: the same force every run
    spectrum = np.abs(np.fft.rfft(samples)) ** 2
    frequencies = np.fft.rfftfreq(samples.size, 1e-3)
    low = spectrum[(frequencies > 50) & (frequencies < 150)].mean()
    high = spectrum[(frequencies > 200) & (frequencies < 300)].mean()
    assert 0.8 < high / low < 1.25  # flat across both modes (white)


# ---- clusters ---------------------------------------------------------------------------------
def _stop(processes: list[subprocess.Popen]) -> None:
    """Stop the workers, then the scheduler (a worker stopping after its scheduler would wait
    for it to come back)."""
    for p in reversed(processes):
        if p.poll() is None:
            p.terminate()
        try:
            p.wait(timeout=20)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def _start_cluster(folder: Path, n_workers: int) -> tuple[str, list[subprocess.Popen]]:
    """``dask scheduler`` and ``dask worker`` processes on localhost; (address, processes)."""
    folder.mkdir(parents=True, exist_ok=True)
    scheduler_file = folder / "scheduler.json"
    log = (folder / "cluster.log").open("w")
    processes = [subprocess.Popen(
        [str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
         "--no-dashboard", "--scheduler-file", str(scheduler_file)],
        stdout=log, stderr=subprocess.STDOUT, env=WORKER_ENV)]
    try:
        deadline = time.monotonic() + 60
        while not scheduler_file.exists() or not scheduler_file.read_text().strip():
            assert time.monotonic() < deadline, "the scheduler did not start"
            time.sleep(0.1)
        time.sleep(0.2)
        address = json.loads(scheduler_file.read_text())["address"]
        for k in range(n_workers):
            processes.append(subprocess.Popen(
                [str(BIN / "dask"), "worker", address, "--nthreads", "1", "--no-nanny",
                 "--no-dashboard", "--name", f"w{k}", "--local-directory",
                 str(folder / f"w{k}")], stdout=log, stderr=subprocess.STDOUT, env=WORKER_ENV))
        from distributed import Client

        with Client(address, timeout=60) as client:
            client.wait_for_workers(n_workers, timeout=90)
    except BaseException:
        _stop(processes)
        raise
    return address, processes


@pytest.fixture(scope="module")
def cluster(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A scheduler and two workers started as subprocesses; yields the scheduler address."""
    address, processes = _start_cluster(tmp_path_factory.mktemp("cluster"), 2)
    yield address
    _stop(processes)


def _rows(frame: pd.DataFrame) -> list[dict]:
    """Rows without the wall time, sorted by key, for row-for-row comparisons."""
    return frame.drop(columns=["wall_s"]).sort_values("key").to_dict("records")


def _equal_rows(a: list[dict], b: list[dict]) -> bool:
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        for name in x:
            u, v = x[name], y[name]
            same = (isinstance(u, float) and isinstance(v, float) and math.isnan(u)
                    and math.isnan(v)) or u == v
            assert same, f"{x['key']} {x['controller']} {x['scenario']} {name}: {u!r} != {v!r}"
    return True


SWEEP = ["--controllers", "dvf,ppf", "--scenarios", "impulse,sine", "--vary", "plate.E=10%",
         "--vary", "plate.zeta[1]=0.002:0.02", "--samples", "2", "--seed", "3",
         "--stop-time", "0.05", "--quiet"]


@pytest.mark.slow
def test_a_sweep_on_a_local_cluster_equals_the_same_sweep_on_a_separate_cluster(
        fmu_dir: Path, tmp_path: Path, cluster: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    local, remote = tmp_path / "local", tmp_path / "remote"
    assert cli(["sweep", *SWEEP, "--fmus", str(fmu_dir), "--out", str(local),
                "--workers", "2"]) == 0
    printed = capsys.readouterr().out
    assert "12 runs computed, 0 already done, 0 failed" in printed and "impulse" in printed
    assert cli(["sweep", *SWEEP, "--fmus", str(fmu_dir), "--out", str(remote),
                "--scheduler", cluster]) == 0
    a, b = load_runs(local), load_runs(remote)
    assert len(a) == 12 and (a["status"] == "ok").all()
    assert _equal_rows(_rows(a), _rows(b))
    # One row per run: 2 controllers and the open loop x 2 scenarios x 2 samples.
    assert set(a.groupby(["controller", "scenario", "sample"]).size()) == {1}
    u = np.random.default_rng(3).random((2, 2))
    ol = a[(a["controller"] == OPEN_LOOP) & (a["scenario"] == "impulse")].sort_values("sample")
    assert ol["plate.E"].tolist() == pytest.approx(210e9 * (0.9 + 0.2 * u[:, 0]))
    assert ol["plate.zeta[1]"].tolist() == pytest.approx(0.002 + 0.018 * u[:, 1])
    assert ol["rms_q_m"].iloc[0] != ol["rms_q_m"].iloc[1]  # the samples are different plates
    controlled = a[a["controller"] != OPEN_LOOP]
    assert (controlled["attenuation_db"] < -3).all() and (controlled["peak_v"] > 0).all()
    assert controlled[controlled["scenario"] == "impulse"]["settling_s"].notna().all()
    assert controlled[controlled["scenario"] == "sine"]["settling_s"].isna().all()
    summary = summarize(a).set_index(["controller", "scenario"])
    values = controlled[(controlled["controller"] == "ppf")
                        & (controlled["scenario"] == "sine")]["peak_v"].to_numpy()
    assert summary.loc[("ppf", "sine"), "peak_v_median"] == pytest.approx(values.mean())
    assert summary.loc[("ppf", "sine"), "peak_v_p95"] == pytest.approx(
        values.min() + 0.95 * (values.max() - values.min()))  # two samples: linear in between
    assert summary.loc[(OPEN_LOOP, "impulse"), "runs"] == 2
    for name in ("box_attenuation_db.png", "box_peak_v.png", "vs_plate.E.png",
                 "vs_plate.zeta_1.png"):
        assert (local / name).stat().st_size > 1000, name
    page = (local / "report.html").read_text()
    assert page.count("<img") >= 5 and "data:image/png;base64," in page and "dvf" in page
    parquet = pd.read_parquet(local / "runs.parquet")
    assert _equal_rows(_rows(parquet), _rows(a))
    # Rerunning the same command computes nothing.
    assert cli(["sweep", *SWEEP, "--fmus", str(fmu_dir), "--out", str(remote),
                "--scheduler", cluster]) == 0
    assert "0 runs computed, 12 already done" in capsys.readouterr().out


@pytest.mark.slow
def test_an_interrupted_sweep_resumes_without_recomputing_finished_runs(
        fmu_dir: Path, tmp_path: Path, cluster: str) -> None:
    out = tmp_path / "sweep"
    args = ["--controllers", "dvf,vvec", "--scenarios", "impulse", "--vary", "plate.h=5%",
            "--samples", "8", "--stop-time", "0.1", "--quiet", "--fmus", str(fmu_dir)]
    client = subprocess.Popen([str(BIN / "cosim"), "sweep", *args, "--out", str(out),
                               "--scheduler", cluster], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    csv = out / "runs.csv"
    try:
        deadline = time.monotonic() + 120
        while not csv.exists() or len(csv.read_text().splitlines()) < 1 + 4:
            assert client.poll() is None, "the sweep ended before it could be interrupted"
            assert time.monotonic() < deadline
            time.sleep(0.02)
        client.send_signal(signal.SIGKILL)  # the client dies mid-sweep
    finally:
        client.wait(timeout=30)
    before = load_runs(out)
    assert 4 <= len(before) < 24
    spec = SweepSpec(controllers=["dvf", "vvec"], scenarios=["impulse"], vary=["plate.h=5%"],
                     samples=8, stop_time=0.1, fmu_dir=fmu_dir)
    result = run_sweep(spec, out, scheduler=cluster, progress=False)
    assert result.skipped == len(before) and result.computed == 24 - len(before)
    after = load_runs(out)
    lines = csv.read_text().splitlines()
    assert len(lines) == 1 + 24 and len(after) == 24, "no run lost or written twice"
    assert set(after["key"]) == {r.key for r in plan(spec)[0]}
    kept = after.set_index("key").loc[before["key"]]
    assert kept["wall_s"].tolist() == before["wall_s"].tolist()  # finished runs not redone
    assert (after["status"] == "ok").all()


@pytest.mark.slow
def test_a_failing_run_is_a_row(fmu_dir: Path, tmp_path: Path, cluster: str) -> None:
    not_a_controller = tmp_path / "fmus" / "NotAController.fmu"
    not_a_controller.parent.mkdir()
    shutil.copy2(fmu_dir / "Plate.fmu", not_a_controller)
    spec = SweepSpec(controllers=["dvf", str(not_a_controller)], scenarios=["paper"],
                     fixed=["plate.pulse_t0=0.005"], vary=["plate.pulse_F=1:1e9"], samples=2,
                     grid=True, stop_time=0.02, step=1e-3, fmu_dir=fmu_dir)
    result = run_sweep(spec, tmp_path, scheduler=cluster, progress=False)
    runs = result.runs.set_index(["controller", "sample"])
    assert len(runs) == 6 and result.failed == 4
    assert runs.loc[("dvf", 0), "status"] == "ok" and runs.loc[(OPEN_LOOP, 0), "status"] == "ok"
    for who in (OPEN_LOOP, "dvf"):  # 1e9 N (the bound) blows the plate up
        assert runs.loc[(who, 1), "status"] == "failed"
        assert "blow-up" in runs.loc[(who, 1), "error"]
        assert "failed at t = 0.005" in runs.loc[(who, 1), "error"]
    for sample in (0, 1):  # a plate FMU is no controller: refused before it runs
        row = runs.loc[("NotAController", sample)]
        assert "ConfigurationError" in row["error"] and "v_sens inputs" in row["error"]
        assert all(math.isnan(row[m]) for m in METRICS)
    page = (tmp_path / "report.html").read_text()
    assert "blow-up" in page  # the failures table


@pytest.mark.slow
def test_a_killed_worker_loses_no_run(fmu_dir: Path, tmp_path: Path) -> None:
    from distributed import Client

    address, processes = _start_cluster(tmp_path / "cluster", 2)
    try:
        spec = SweepSpec(controllers=["vvec", "dvf"], scenarios=["impulse"],
                         vary=["plate.E=10%"], samples=6, stop_time=0.15, fmu_dir=fmu_dir)
        out = tmp_path / "sweep"
        outcome: dict = {}
        sweep = threading.Thread(target=lambda: outcome.update(
            result=run_sweep(spec, out, scheduler=address, progress=False)))
        sweep.start()
        killed = None
        with Client(address, timeout=30) as observer:
            deadline = time.monotonic() + 120
            while killed is None:
                assert time.monotonic() < deadline and sweep.is_alive()
                csv = out / "runs.csv"
                done = len(csv.read_text().splitlines()) - 1 if csv.exists() else 0
                busy = [w for w, tasks in observer.processing().items()
                        if any(str(t).startswith("run-") for t in tasks)]
                if done >= 2 and busy:
                    pids = observer.run(os.getpid)  # {worker address: pid}
                    ours = {p.pid for p in processes[1:]}
                    victim = pids[busy[0]]
                    assert victim in ours
                    os.kill(victim, signal.SIGKILL)  # the worker dies with a run in flight
                    killed = victim
                time.sleep(0.02)
        sweep.join(timeout=300)
        assert not sweep.is_alive()
        runs = load_runs(out)
        assert outcome["result"].computed == 18 and outcome["result"].failed == 0
        assert len((out / "runs.csv").read_text().splitlines()) == 1 + 18
        assert sorted(runs["key"]) == sorted(r.key for r in plan(spec)[0])
        assert (runs["status"] == "ok").all()
        assert next(p for p in processes if p.pid == killed).wait(timeout=10) != 0
    finally:
        _stop(processes)


# ---- the scorecard ------------------------------------------------------------------------------
THIRD_PARTY_DAMPER = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real


class ThirdPartyRateDamper(Fmi2Slave):
    """Written without this project's code: v_act = gain * d(v_sens)/dt on each patch pair."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.gain = 1.0
        self.v_sens = [0.0, 0.0]
        self.previous = None
        self.v_act = [0.0, 0.0]
        self.register_variable(Real("gain", causality=Fmi2Causality.parameter,
                                    variability=Fmi2Variability.tunable))
        for k in range(2):
            self.register_variable(Real(f"v_sens[{k + 1}]", causality=Fmi2Causality.input,
                                        variability=Fmi2Variability.continuous,
                                        getter=lambda k=k: self.v_sens[k],
                                        setter=lambda v, k=k: self.v_sens.__setitem__(k, v)))
            self.register_variable(Real(f"v_act[{k + 1}]", causality=Fmi2Causality.output,
                                        variability=Fmi2Variability.continuous,
                                        getter=lambda k=k: self.v_act[k]))

    def do_step(self, t, h):
        previous = self.previous or list(self.v_sens)
        self.v_act = [self.gain * (v - p) / h for v, p in zip(self.v_sens, previous)]
        self.previous = list(self.v_sens)
        return True
'''


@pytest.mark.slow  # builds an FMU with pythonfmu's own tool chain
def test_score_a_controller_fmu_from_another_tool(fmu_dir: Path, tmp_path: Path,
                                                  cluster: str) -> None:
    fmu = build_outside_fmu(THIRD_PARTY_DAMPER, tmp_path)
    out = tmp_path / "score"
    scenarios = ["impulse", "sine"]  # two of the battery's (its whole list: above)
    assert set(scenarios) <= set(battery_scenarios())
    assert cli(["score", "--controller", str(fmu), "--fmus", str(fmu_dir), "--out", str(out),
                "--samples", "2", "--stop-time", "0.03", "--scenarios", ",".join(scenarios),
                "--scheduler", cluster, "--quiet"]) == 0
    card = pd.read_csv(out / "scorecard.csv")
    label = fmu.stem
    from fmu_controller.registry import model_identifiers

    expected = {(c, s) for c in [OPEN_LOOP, label, *model_identifiers()]  # every built-in law
                for s in scenarios}
    assert set(zip(card["controller"], card["scenario"], strict=True)) == expected
    assert (card["runs"] == 2).all() and (card["failed"] == 0).all()
    for column in ("attenuation_db_median", "attenuation_db_p05", "attenuation_db_p95",
                   "peak_v_median", "rms_v_p95", "settling_s_median"):
        assert column in card
    mine = card[card["controller"] == label].set_index("scenario")
    assert (mine["peak_v_median"] > 0).all()  # it acted on the plate
    assert (mine["attenuation_db_median"] < 0).all()  # and damped it
    assert (mine["attenuation_db_p05"] <= mine["attenuation_db_median"]).all()
    assert (mine["attenuation_db_median"] <= mine["attenuation_db_p95"]).all()
    runs = load_runs(out)
    assert len(runs) == len(expected) * 2
    assert {"plate.E", "plate.h", "plate.d31", "plate.zeta[1]", "plate.patch_x[1]"} <= set(runs)
    assert (out / "report.html").read_text().count("<img") >= 4


def test_study_commands_have_help() -> None:
    for command in ("sweep", "score"):
        result = subprocess.run([sys.executable, "-m", "cosim", command, "--help"],
                                capture_output=True, text=True, timeout=60)
        assert result.returncode == 0 and "--scheduler" in result.stdout, command
        assert "--workers" in result.stdout and "--sensor-noise" in result.stdout


def test_sweep_refuses_bad_options(fmu_dir: Path, tmp_path: Path,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    for args, message in [(["--vary", "plate.E=200%"], "relative spread must be in"),
                          (["--scenarios", "nowhere"], "unknown ['nowhere']"),
                          (["--delay", "-1"], "measurement delay must be a whole number"),
                          (["--controllers", "lqr"], "not one of"),
                          (["--controllers", ""], "without empty entries"),
                          (["--controllers", "dvf,,ppf"], "without empty entries"),
                          (["--scenarios", "impulse,impulse"], "impulse is given twice"),
                          (["--controllers", "dvf,DVF"], "would both be labelled")]:
        assert cli(["sweep", "--fmus", str(fmu_dir), "--out", str(tmp_path), *args]) == 2
        assert message in capsys.readouterr().err, args


# ---- bad plans, bad addresses, bad files: refused in one line, before any work ----------------
def test_plans_too_large_and_delays_longer_than_the_run_are_refused_before_planning() -> None:
    start = time.perf_counter()
    with pytest.raises(ConfigurationError, match="1,000,002 runs, more than --max-runs 100,000"):
        SweepSpec(controllers=["dvf"], vary=["plate.E=10%"], samples=10**6 // 2 + 1)
    with pytest.raises(ConfigurationError, match="2,000,000,000 runs"):  # a 1e9 grid
        SweepSpec(controllers=["dvf"], vary=["plate.E=10%", "plate.h=10%", "plate.rho=10%"],
                  samples=1000, grid=True)
    assert SweepSpec(controllers=["dvf"], vary=["plate.E=10%"], samples=10**6,
                     max_runs=2 * 10**6).run_count == 2 * 10**6  # a user may raise the bound
    with pytest.raises(ConfigurationError, match="--delay 100000000 steps is not shorter"):
        SweepSpec(controllers=["dvf"], delay=10**8)
    assert time.perf_counter() - start < 5.0


def test_a_scheduler_address_that_is_no_scheduler_is_refused_in_seconds() -> None:
    import http.server
    import socket

    server = http.server.HTTPServer(("127.0.0.1", 0), http.server.SimpleHTTPRequestHandler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    from cosim.study import probe_scheduler

    try:
        start = time.perf_counter()
        with pytest.raises(ConfigurationError, match="sent no dask handshake within 1 s"):
            probe_scheduler(f"tcp://127.0.0.1:{server.server_port}", wait=1.0)
        assert time.perf_counter() - start < 5.0
    finally:
        server.shutdown()
        server.server_close()
    with socket.socket() as unused:
        unused.bind(("127.0.0.1", 0))
        port = unused.getsockname()[1]
    for free in (f"tcp://127.0.0.1:{port}", f"[::ffff:127.0.0.1]:{port}", f"[::1]:{port}"):
        with pytest.raises(ConfigurationError, match="no dask scheduler answers"):
            probe_scheduler(free, wait=1.0)  # (IPv6 forms are addresses too)
    for bad in ("tcp://nohost", "tcp://host:99999", "host port", ""):
        with pytest.raises(ConfigurationError, match="not an address of the form"):
            probe_scheduler(bad)


def test_a_malformed_runs_table_is_a_one_line_error(fmu_dir: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    for content in (b"\xff\xfe\x00garbage", b"just,some,columns\n1,2,3\n"):
        (tmp_path / "runs.csv").write_bytes(content)
        assert cli(["sweep", "--controllers", "dvf", "--fmus", str(fmu_dir), "--out",
                    str(tmp_path), "--stop-time", "0.01", "--quiet"]) == 2
        err = capsys.readouterr().err
        assert "runs.csv is not a" in err and len(err.strip().splitlines()) == 1, err


SLOW_STEPPER = THIRD_PARTY_DAMPER.replace("class ThirdPartyRateDamper", "class SlowStepper") \
    .replace("    def do_step(self, t, h):\n", "    def do_step(self, t, h):\n"
             "        import time\n        time.sleep(0.05)\n")


@pytest.mark.slow  # builds an FMU with pythonfmu's own tool chain
def test_a_run_past_its_timeout_is_a_failed_row_and_the_sweep_goes_on(
        fmu_dir: Path, tmp_path: Path, cluster: str) -> None:
    slow = build_outside_fmu(SLOW_STEPPER, tmp_path)
    start = time.perf_counter()
    result = run_sweep(SweepSpec(controllers=["dvf", str(slow)], stop_time=1.0, step=1e-3,
                                 fmu_dir=fmu_dir, run_timeout=1.0),
                       tmp_path / "out", scheduler=cluster, progress=False)
    assert time.perf_counter() - start < 30  # 1000 steps of 50 ms would be 50 s
    rows = result.runs.set_index("controller")
    assert rows.loc["SlowStepper", "status"] == "failed"
    assert "timed out: 1 s of wall time reached at t = " in rows.loc["SlowStepper", "error"]
    assert rows.loc["dvf", "status"] == "ok" and rows.loc[OPEN_LOOP, "status"] == "ok"
    # A timed-out run has no result: resuming runs it again (the others are done).
    again = run_sweep(SweepSpec(controllers=["dvf", str(slow)], stop_time=1.0, step=1e-3,
                                fmu_dir=fmu_dir, run_timeout=0.5),
                      tmp_path / "out", scheduler=cluster, progress=False)
    assert (again.skipped, again.computed) == (2, 1)
    assert "timed out: 0.5 s of wall time" in \
        again.runs.set_index("controller").loc["SlowStepper", "error"]


@pytest.mark.slow  # builds an FMU with pythonfmu's own tool chain
def test_runs_waiting_in_a_workers_queue_are_not_timed_as_hung(
        fmu_dir: Path, tmp_path: Path, cluster: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """Every run is sent to a worker at once; only the one it executes is timed. Here each
    run takes about 0.5 s, and a worker's queue about 4 s, past the watchdog's limit."""
    import cosim.study.cluster

    monkeypatch.setattr(cosim.study.cluster, "HUNG_GRACE", -0.5)  # the limit: 2.5 s of execution
    slow = build_outside_fmu(SLOW_STEPPER, tmp_path)
    result = run_sweep(SweepSpec(controllers=[str(slow)], stop_time=0.01, step=1e-3,
                                 vary=["plate.zeta[1]=0.004:0.006"], samples=16,
                                 fmu_dir=fmu_dir, run_timeout=3.0),
                       tmp_path / "out", scheduler=cluster, progress=False)
    assert result.runs["status"].tolist() == ["ok"] * 32, result.runs["error"].tolist()


def test_resuming_runs_again_a_hung_open_loop_and_the_closed_loops_measured_against_it(
        fmu_dir: Path, tmp_path: Path, cluster: str) -> None:
    spec = SweepSpec(controllers=["dvf", "ppf"], scenarios=["impulse", "sine"], stop_time=0.02,
                     step=1e-3, fmu_dir=fmu_dir)
    first = run_sweep(spec, tmp_path / "out", scheduler=cluster, progress=False)
    assert first.computed == 6
    table = tmp_path / "out" / "runs.csv"
    lines = table.read_text().splitlines()
    header = lines[0].split(",")
    status, error = header.index("status"), header.index("error")
    for k, line in enumerate(lines[1:], 1):  # the watchdog stopped the impulse's open loop
        cells = line.split(",")
        if cells[header.index("controller")] == OPEN_LOOP and "impulse" in cells:
            cells[status], cells[error] = "failed", "hung: no result 11 s after the run started"
            lines[k] = ",".join(cells)
        elif "impulse" in cells:
            cells[status], cells[error] = "failed", "not run: its open-loop reference run hung"
            lines[k] = ",".join(cells)
    table.write_text("\n".join(lines) + "\n")
    again = run_sweep(spec, tmp_path / "out", scheduler=cluster, progress=False)
    assert (again.skipped, again.computed) == (3, 3)  # the sine's runs stand
    assert again.runs["status"].tolist() == ["ok"] * 6


HOLDING_THE_GIL = THIRD_PARTY_DAMPER.replace("class ThirdPartyRateDamper", "class GilHolder") \
    .replace("    def do_step(self, t, h):\n", "    def do_step(self, t, h):\n"
             "        import ctypes\n        if t >= 0.005:\n"
             "            ctypes.PyDLL(None).sleep(3600)  # libc's sleep, the GIL held\n")


@pytest.mark.slow  # builds an FMU, starts a LocalCluster whose worker is restarted
def test_a_worker_hung_with_the_gil_held_is_found_without_its_answer(
        fmu_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A call that holds the GIL stops the worker's event loop as well: the watchdog learns
    its run from the scheduler's record of run starts, not from the worker."""
    import cosim.study.cluster

    monkeypatch.setattr(cosim.study.cluster, "HUNG_GRACE", 1.0)
    holder = build_outside_fmu(HOLDING_THE_GIL, tmp_path)
    start = time.perf_counter()
    result = run_sweep(SweepSpec(controllers=[str(holder), "dvf"], stop_time=0.05, step=1e-3,
                                 fmu_dir=fmu_dir, run_timeout=1.0),
                       tmp_path / "out", workers=2, progress=False)
    assert time.perf_counter() - start < 90
    rows = result.runs.set_index("controller")
    assert rows.loc["GilHolder", "status"] == "failed"
    assert rows.loc["GilHolder", "error"].startswith("hung: no result 2 s after the run")
    assert rows.loc["dvf", "status"] == "ok" and rows.loc[OPEN_LOOP, "status"] == "ok"


@pytest.mark.slow  # starts a LocalCluster whose worker is restarted
def test_a_hung_open_loop_fails_the_runs_that_need_it_and_the_sweep_completes(
        fmu_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The watchdog stops an open loop (here one of about 10 s of wall time, with the limit
    set to 0.5 s): the closed loops that take it as their reference are failed rows, not a
    lost sweep."""
    import cosim.study.cluster

    monkeypatch.setattr(cosim.study.cluster, "HUNG_GRACE", -59.5)
    result = run_sweep(SweepSpec(controllers=["dvf", "ppf"], stop_time=60.0, step=1e-4,
                                 fixed=["plate.max_phase_step=0.001"],  # fine RK4 substeps
                                 fmu_dir=fmu_dir, run_timeout=60.0),
                       tmp_path / "out", workers=2, progress=False)
    rows = result.runs.set_index("controller")
    assert rows["status"].tolist() == ["failed"] * 3
    assert rows.loc[OPEN_LOOP, "error"].startswith("hung: no result 0.5 s after the run")
    for law in ("dvf", "ppf"):
        assert rows.loc[law, "error"] == "not run: its open-loop reference run hung"


def test_resuming_after_an_fmu_was_edited_reports_only_the_new_runs(
        fmu_dir: Path, tmp_path: Path, cluster: str) -> None:
    mine = tmp_path / "fmus" / "mine.fmu"
    mine.parent.mkdir()
    shutil.copy2(fmu_dir / "ControllerDVF.fmu", mine)
    spec = dict(controllers=[str(mine)], stop_time=0.02, step=1e-3, fmu_dir=fmu_dir)
    first = run_sweep(SweepSpec(**spec), tmp_path / "out", scheduler=cluster, progress=False)
    assert first.computed == 2
    shutil.copy2(fmu_dir / "ControllerPPF.fmu", mine)  # same name, other content
    second = run_sweep(SweepSpec(**spec), tmp_path / "out", scheduler=cluster, progress=False)
    assert (second.skipped, second.computed) == (1, 1)  # the open loop is the same run
    assert len(second.runs) == 2 and list(second.runs["controller"]) == [OPEN_LOOP, "mine"]
    assert len(load_runs(tmp_path / "out")) == 3  # runs.csv keeps the older row as history
    assert second.summary()["runs"].tolist() == [1, 1]


HANGING = THIRD_PARTY_DAMPER.replace("class ThirdPartyRateDamper", "class Hanging") \
    .replace("    def do_step(self, t, h):\n", "    def do_step(self, t, h):\n"
             "        import time\n        if t >= 0.005:\n            time.sleep(3600)\n")


@pytest.mark.slow  # builds an FMU, starts a LocalCluster and waits out a hung call
def test_a_hung_controller_is_a_failed_row_and_its_worker_is_restarted(
        fmu_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A do_step that never returns cannot be stopped between steps: HUNG_GRACE after the run
    timeout its worker is restarted and the run is a failed row; the sweep completes. (The
    grace shortened from 10 s to 2 s: the same path, 8 s sooner.)"""
    import cosim.study.cluster

    monkeypatch.setattr(cosim.study.cluster, "HUNG_GRACE", 2.0)
    hanging = build_outside_fmu(HANGING, tmp_path)
    start = time.perf_counter()
    result = run_sweep(SweepSpec(controllers=[str(hanging), "dvf"], stop_time=0.05, step=1e-3,
                                 fmu_dir=fmu_dir, run_timeout=1.0),
                       tmp_path / "out", workers=2, progress=False)
    assert time.perf_counter() - start < 1.0 + 2.0 + 60
    rows = result.runs.set_index("controller")
    assert rows.loc["Hanging", "status"] == "failed"
    assert rows.loc["Hanging", "error"].startswith("hung: no result 3 s after the run started")
    assert rows.loc["dvf", "status"] == "ok" and rows.loc[OPEN_LOOP, "status"] == "ok"


@pytest.mark.slow  # builds a 6-mode plate FMU
def test_a_sweep_judges_controllers_against_several_truth_plates(
        fmu_dir: Path, tmp_path: Path, cluster: str,
        capsys: pytest.CaptureFixture[str]) -> None:
    """--plate-modes 2,6: every case against the FMUs' 2-mode plate and a 6-mode truth; each
    closed loop is measured against the open loop of its own plate, the rows and the summary
    say which plate, and DVF's default gain, unstable against 6 modes, is a diverged row."""
    spec = SweepSpec(controllers=["dvf"], scenarios=["impulse"], plate_modes=[2, 6],
                     stop_time=0.05, fmu_dir=fmu_dir)
    runs, _blobs = plan(spec)
    assert [r.plate_modes for r in runs] == [2, 2, 6, 6]
    by_key = {r.key: r for r in runs}
    for run in runs:
        if run.reference_key is not None:
            reference = by_key[run.reference_key]
            assert reference.plate_modes == run.plate_modes
            assert reference.plate_digest == run.plate_digest
    out = tmp_path / "truths"
    assert cli(["sweep", "--controllers", "dvf", "--scenarios", "impulse", "--plate-modes",
                "2,6", "--stop-time", "0.05", "--fmus", str(fmu_dir), "--out", str(out),
                "--scheduler", cluster, "--quiet"]) == 0
    assert "plate modes" in capsys.readouterr().out
    table = load_runs(out)
    rows = table.set_index(["controller", "plate_modes"])
    assert rows.loc[("dvf", 2), "status"] == "ok" and rows.loc[("dvf", 2), "attenuation_db"] < 0
    assert rows.loc[("dvf", 6), "status"] == "diverged"
    summary = summarize(table)
    assert list(summary["plate_modes"]) == [2, 2, 6, 6]
    with pytest.raises(ConfigurationError, match="--plate-modes"):
        SweepSpec(controllers=["dvf"], plate_modes=[6, 6], fmu_dir=fmu_dir)


@pytest.mark.slow  # builds a 6-mode plate FMU
def test_the_robustness_battery_runs_every_law_once_per_departure_from_its_design_model(
        fmu_dir: Path, tmp_path: Path, cluster: str) -> None:
    """Rows of the battery: the design model, a truth plate of 6 modes, laminate patches, a
    real amplifier and 10 mV of sensor noise; each row has its own open loop and says which law
    diverged; a second call resumes without computing anything."""
    battery = [Condition("design model"), Condition("6 modes", plate_modes=6),
               Condition("laminate patches", plate_settings=("plate.patch_model=1",)),
               Condition("amplifier", amplifier=Amplifier(bandwidth=300.0, field_max=2e6,
                                                          field_min=-0.1e6)),
               Condition("10 mV noise", sensor_noise=1e-2)]
    out = tmp_path / "battery"
    arguments = dict(baselines=["dvf"], samples=1, scenarios=["impulse"], stop_time=0.05,
                     fmu_dir=fmu_dir, scheduler=cluster, progress=False, conditions=battery)
    card, result = score("cppf", out, **arguments)
    assert result.total == 5 * 3 and result.failed == 1
    assert list(dict.fromkeys(card["condition"])) == [c.name for c in battery]
    rows = card.set_index(["condition", "controller"])
    assert (rows.xs(OPEN_LOOP, level="controller")["failed"] == 0).all()
    assert rows.loc[("6 modes", "dvf"), "diverged"] == 1  # spillover
    assert (rows.xs("cppf", level="controller")["diverged"] == 0).all()
    runs = load_runs(out).set_index(["condition", "controller"])
    assert runs.loc[("6 modes", "dvf"), "plate_modes"] == 6
    design, laminate = runs.loc[("design model", OPEN_LOOP)], runs.loc[("laminate patches",
                                                                        OPEN_LOOP)]
    assert laminate["rms_q_m"] != pytest.approx(design["rms_q_m"], rel=1e-3)
    # the drive and the noise act on the closed loops only
    for condition in ("amplifier", "10 mV noise"):
        assert runs.loc[(condition, OPEN_LOOP), "rms_q_m"] == design["rms_q_m"]
    as_designed = runs.loc[("design model", "dvf")]
    assert runs.loc[("amplifier", "dvf"), "attenuation_db"] > as_designed["attenuation_db"] + 0.5
    assert runs.loc[("10 mV noise", "dvf"), "rms_v"] > 1.05 * as_designed["rms_v"]
    again = score("cppf", out, **arguments)[1]
    assert again.computed == 0 and again.skipped == again.total
    with pytest.raises(ConfigurationError, match="neither --plate-modes nor --sensor-noise"):
        SweepSpec(controllers=["dvf"], plate_modes=[6], conditions=battery, fmu_dir=fmu_dir)
    assert cli(["score", "--controller", "dvf", "--robustness", "--sensor-noise", "0.001",
                "--fmus", str(fmu_dir), "--out", str(tmp_path / "refused"), "--quiet"]) == 2


@pytest.mark.slow  # builds a 6-mode plate FMU
def test_a_scorecard_against_a_truth_plate_says_which_laws_stay_stable(
        fmu_dir: Path, tmp_path: Path, cluster: str) -> None:
    out = tmp_path / "robust"
    assert cli(["score", "--controller", "cppf", "--plate-modes", "6", "--scenarios", "impulse",
                "--samples", "1", "--stop-time", "0.05", "--fmus", str(fmu_dir), "--out",
                str(out), "--scheduler", cluster, "--quiet"]) == 0
    card = pd.read_csv(out / "scorecard.csv").set_index("controller")
    assert (card["plate_modes"] == 6).all()
    assert card.loc["cppf", "failed"] == 0 and card.loc["cppf", "attenuation_db_median"] < 0
    assert card.loc["dvf", "failed"] == 1  # diverged against the modes it does not model
    runs = load_runs(out).set_index("controller")
    assert runs.loc["dvf", "status"] == "diverged"


def test_a_scorecard_at_a_voltage_budget_tunes_every_law_to_it_first(
        fmu_dir: Path, tmp_path: Path, cluster: str) -> None:
    """Equal effort by construction: each law tuned to the budget on the scenario, then scored
    with its tuned gains and v_max at the budget; a law that cannot spend the budget (CPPF's
    gain is a fraction of a static limit: about 340 V at most on `sine`) is flagged; a second
    call computes nothing."""
    arguments = dict(baselines=["cppf"], scenarios=["sine"], samples=1, fmu_dir=fmu_dir,
                     scheduler=cluster, progress=False, budget_peak_v=1000.0,
                     tune_generations=1, tune_population=2)
    card, result = score("dvf", tmp_path, **arguments)
    rows = card.set_index("controller")
    for law in ("dvf", "cppf"):
        assert rows.loc[law, "peak_v_median"] <= 1000.0 + 1e-9
        tuned = json.loads(rows.loc[law, "tuned_gains"])
        assert set(tuned) == {"dvf": {"G_v"}, "cppf": {"g", "zeta_f"}}[law]
    assert rows.loc["cppf", "budget_use"] < 0.5 and "uses" in rows.loc["cppf", "budget_flag"]
    assert (tmp_path / "tuning" / "dvf-sine" / "tuned.json").exists()
    again = score("dvf", tmp_path, **arguments)[1]
    assert again.computed == 0


@pytest.mark.slow  # builds an FMU with pythonfmu's own tool chain
def test_a_scorecard_at_a_budget_holds_an_fmu_from_elsewhere_to_it_and_tunes_its_gains(
        fmu_dir: Path, tmp_path: Path, cluster: str) -> None:
    """An FMU with no v_max the budget could set: its patches are held within the budget in
    every run (the drive's rails), and --controller-gains tunes it as the built-in laws are
    tuned; without them it runs at its own settings, and the scorecard says so."""
    from helpers.outside_fmus import THIRD_PARTY, build_outside_fmu

    fmu = build_outside_fmu(THIRD_PARTY, tmp_path)
    label, budget = "ThirdPartyRateFeedback", 250.0
    arguments = dict(baselines=[], scenarios=["sine"], samples=1, fmu_dir=fmu_dir,
                     scheduler=cluster, progress=False, budget_peak_v=budget,
                     tune_generations=2, tune_population=3)
    tuned, _ = score(str(fmu), tmp_path / "tuned", controller_gains=["gain=1e-4:1e-1"],
                     **arguments)
    plain, _ = score(str(fmu), tmp_path / "plain", **arguments)
    for out in ("tuned", "plain"):
        runs = load_runs(tmp_path / out)
        outside = runs[runs["controller"] == label]
        assert len(outside) == 1 and (outside["status"] == "ok").all()
        assert (outside["peak_v"] <= budget + 1e-9).all(), out
    row = tuned.set_index("controller").loc[label]
    plain_row = plain.set_index("controller").loc[label]
    assert set(json.loads(row["tuned_gains"])) == {"gain"} and row["tuned_peak_v"] <= budget
    assert "not tuned" in plain_row["budget_flag"]
    # its own gain (2e-3) leaves attenuation the tuned one takes
    assert row["attenuation_db_median"] < plain_row["attenuation_db_median"] - 3.0
    with pytest.raises(ConfigurationError, match="--controller-gains tunes a controller FMU"):
        score("dvf", tmp_path / "refused", controller_gains=["G_v"], **arguments)
