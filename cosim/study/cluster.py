"""Running a study on dask.distributed (on the client of ``client.connect``): the
runs sent and their rows collected as they finish (``run_sweep``), the watchdog for calls that
never return, and the scorecard (``score``).
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import math
import os
import queue
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from fmu_controller.registry import model_identifiers

from ..build import DEFAULT_FMUS
from ..locate import run_labels
from ..system import ConfigurationError, registered_law
from .client import connect
from .execute import RUN_STARTED, base_row, execute_run, fmu_payload, running_for
from .report import scorecard, summarize, write_report
from .spec import (
    BATTERY_SAMPLES,
    BATTERY_SEED,
    MAX_RUNS,
    Condition,
    RunSpec,
    SweepSpec,
    plan,
    score_spec,
)
from .table import (
    HUNG,
    NOT_RUN,
    STATUS_FAILED,
    STATUS_OK,
    RowWriter,
    columns_for,
    load_runs,
    no_result,
    one_line,
    put_in_plan_order,
    read_rows,
    sweep_lock,
    typed_row,
)


# ---- running a study ----
@dataclass
class SweepResult:
    """What ``run_sweep`` did; ``runs`` is the whole table (earlier runs included)."""

    out: Path
    runs: pd.DataFrame
    total: int
    skipped: int  # finished before this call (resumed)
    computed: int
    failed: int  # failed rows of this call
    wall_s: float
    varied: list[str]

    def summary(self) -> pd.DataFrame:
        return summarize(self.runs)


def run_sweep(spec: SweepSpec, out: Path | str, client: Any = None, workers: int | None = None,
              scheduler: str | None = None, progress: bool | None = None,
              report: bool = True) -> SweepResult:
    """Run every run of ``spec`` not yet in ``OUT/runs.csv``; rows are appended as runs finish.

    ``client``: an existing dask Client; otherwise ``scheduler`` or a LocalCluster of
    ``workers``. ``progress``: a tqdm bar (True), none (False), or only on a terminal (None).
    With ``report``, writes the plots and ``report.html`` into ``out`` at the end.
    """
    out = Path(out)
    runs, blobs = plan(spec)
    columns = columns_for(spec.varied_names,
                          truth_axis=spec.plate_modes is not None or spec.conditions is not None,
                          condition_axis=spec.conditions is not None)
    path = out / "runs.csv"
    with sweep_lock(out):  # (one sweep at a time into OUT)
        header, old_rows = read_rows(path)
        if header and header != columns:
            raise ConfigurationError(f"{path} holds a study with other columns ({header}); use "
                                     "another --out for a study with other varied parameters")
        done = {r["key"]: r for r in old_rows}  # (the last row of a key wins)
        # A run stopped by the wall-time limit has no result: a resumed study runs it again (with
        # the --run-timeout it is given now), and with an open loop the closed loops measured
        # against it.
        done = {key: r for key, r in done.items() if not no_result(r)}
        again = {r.key for r in runs if r.key not in done}
        todo = [r for r in runs if r.key in again or r.reference_key in again]
        start = time.perf_counter()
        computed = failed = 0
        if todo:
            with contextlib.ExitStack() as stack:
                if client is None:
                    client = stack.enter_context(connect(workers, scheduler))
                writer = RowWriter(path, columns)
                stack.callback(writer.close)
                computed, failed = _submit_and_collect(client, todo, blobs, done, writer,
                                                       len(runs), progress)
        order = {r.key: i for i, r in enumerate(runs)}  # the plan's order, not completion order
        if todo:
            put_in_plan_order(path, order)
        table = load_runs(out) if path.exists() else pd.DataFrame(columns=columns)
        # Only this plan's runs: a row of an edited FMU (same label, other content, other key)
        # stays in runs.csv as history but is no result of this study.
        table = table[table["key"].isin(order)]
        table = table.iloc[np.argsort([order[k] for k in table["key"]],
                                      kind="stable")].reset_index(drop=True)
    result = SweepResult(out, table, len(runs), len(runs) - len(todo), computed, failed,
                         time.perf_counter() - start, spec.varied_names)
    if report and len(table):
        write_report(table, out, spec.varied_names, title="Controller sweep",
                     definition=_definition(spec))
    return result


def _submit_and_collect(client: Any, todo: list[RunSpec], blobs: dict[str, bytes],
                        done: dict[str, dict], writer: RowWriter, total: int,
                        progress: bool | None) -> tuple[int, int]:
    from tqdm.auto import tqdm  # a widget in notebooks, a text bar in terminals

    payloads = {digest: client.submit(fmu_payload, data, key=f"fmu-{digest}", pure=False)
                for digest, data in blobs.items()}
    runs: dict[str, RunSpec] = {}  # future key -> run, while its row is not written
    submitted: dict[str, Any] = {}
    finished: queue.SimpleQueue[Any] = queue.SimpleQueue()
    for run in todo:  # open loops come first in the plan: their futures feed the others
        if run.reference_key is None:
            reference = None
        elif run.reference_key in submitted:
            reference = submitted[run.reference_key]
        else:
            reference = typed_row(done[run.reference_key])
        future = client.submit(execute_run, run, payloads[run.plate_digest],
                               payloads[run.controller_digest] if run.controller_digest
                               else None, reference, key=f"run-{run.key}", pure=False,
                               priority=1 if run.reference_key is None else 0)
        submitted[run.key] = future
        runs[future.key] = run
        # (a callback and a queue: one wait per finished run, whatever the number pending)
        future.add_done_callback(finished.put)
    computed = failed = 0
    bar = None if progress is False else tqdm(
        total=total, initial=total - len(todo), unit="run", desc="sweep", dynamic_ncols=True,
        disable=None if progress is None else False)
    timeout = next((r.timeout for r in todo if r.timeout is not None), None)
    watchdog = _HungRuns(client, timeout) if timeout is not None else None
    hung_references: set[str] = set()  # keys of open loops the watchdog stopped

    def record(run: RunSpec, row: dict[str, Any]) -> None:
        nonlocal computed, failed
        writer.write(row)
        computed += 1
        failed += row["status"] != STATUS_OK
        if bar is not None:
            bar.set_postfix(failed=failed, refresh=False)
            bar.update(1)

    def failed_row(run: RunSpec, error: str) -> dict[str, Any]:
        return {**base_row(run), "status": STATUS_FAILED, "wall_s": math.nan, "error": error}

    try:
        while runs:
            with contextlib.suppress(queue.Empty):
                future = finished.get(timeout=WATCH_INTERVAL)
                run = runs.pop(future.key, None)  # None: a hung run, written already
                if run is None:
                    pass
                elif future.cancelled():  # cancelled with the open loop it depends on
                    record(run, failed_row(run, f"{NOT_RUN}its open-loop reference run hung"
                                           if run.reference_key in hung_references else
                                           "cancelled"))
                else:
                    try:
                        row = future.result()
                    except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker after deaths
                        row = failed_row(run, one_line(f"{type(exc).__name__}: {exc}"))
                    record(run, row)
            restart: dict[str, None] = {}  # (ordered, once each)
            for worker, key in watchdog.hung() if watchdog is not None else ():
                if key is not None and key not in submitted:
                    continue  # a run of another client of the cluster
                future = submitted[key] if key is not None else None
                if future is not None and (future.done() or future.key not in runs):
                    continue  # it finished meanwhile
                if future is not None:
                    run = runs.pop(future.key)
                    if run.reference_key is None:
                        hung_references.add(run.key)
                    future.cancel()  # not retried elsewhere; its dependents go with it
                    record(run, failed_row(run, watchdog.message))
                restart[worker] = None  # (a hung worker's unknown run is rescheduled)
            for worker in restart:
                watchdog.restart(worker)
    finally:
        if watchdog is not None:
            watchdog.close()
        if bar is not None:
            bar.close()
    return computed, failed


WATCH_INTERVAL = 1.0  # s between looks at the runs in progress
HUNG_GRACE = 10.0  # s past a run's timeout before its worker is restarted
# A worker answers a look within milliseconds; one silent this long (and past the run limit)
# hangs as a whole.
SILENCE_LIMIT = 5.0  # s


class _HungRuns:
    """Runs that have been executing ``HUNG_GRACE`` s past their timeout: a call into an FMU
    that never returns, which the run's own timeout (checked between steps) cannot stop. Each
    is cancelled (with the runs that depend on it) and its worker restarted (a nanny starts a
    fresh process; a worker without a nanny is ended, and the cluster goes on without it).

    Each worker holding runs of this study is asked, on a thread of its own, for the runs it
    executes and for how long (``running_for``): a run waiting in a queue is not timed. A
    worker that has not answered for longer than the limit (and ``SILENCE_LIMIT``) is hung as
    a whole (a call that holds the GIL stops its event loop too): its run is the last one it
    announced to the scheduler as started (``RUN_STARTED`` events), which needs nothing of the
    worker.
    """

    def __init__(self, client: Any, timeout: float) -> None:
        self.client, self.limit = client, timeout + HUNG_GRACE
        self.message = (f"{HUNG}no result {self.limit:g} s after the run started (a call into "
                        "an FMU did not return); its worker was restarted")
        self.silence = max(self.limit, SILENCE_LIMIT)
        self.next_look = time.monotonic() + WATCH_INTERVAL
        self._threads = concurrent.futures.ThreadPoolExecutor(32, "study-watchdog")
        self._asked: dict[str, tuple[float, concurrent.futures.Future[Any]]] = {}

    def hung(self) -> list[tuple[str, str | None]]:
        """(worker, run key) of the runs found hung (key None: a worker that hangs with a run
        not known); at most one look per WATCH_INTERVAL.
        """
        now = time.monotonic()
        if now < self.next_look:
            return []
        self.next_look = now + WATCH_INTERVAL
        try:
            busy = [worker for worker, keys in self.client.processing().items() if keys]
        except Exception:  # noqa: BLE001 - the cluster is changing; the next look will do
            return []
        out: list[tuple[str, str | None]] = []
        for worker in busy:
            asked = self._asked.get(worker)
            if asked is None:
                self._asked[worker] = (now, self._threads.submit(self._ask, worker))
            elif asked[1].done():
                ages = asked[1].result()
                out += [(worker, key) for key, age in (ages or {}).items() if age > self.limit]
                self._asked[worker] = (now, self._threads.submit(self._ask, worker))
            elif now - asked[0] > self.silence:  # no answer: the worker itself hangs
                del self._asked[worker]
                out.append((worker, self._last_started(worker)))
        return out

    def _ask(self, worker: str) -> dict[str, float] | None:
        try:
            ages = self.client.run(running_for, workers=[worker], on_error="return")
        except Exception:  # noqa: BLE001 - gone meanwhile
            return None
        answer = ages.get(worker)
        return answer if isinstance(answer, dict) else None

    def _last_started(self, worker: str) -> str | None:
        try:
            events = self.client.get_events(RUN_STARTED)
        except Exception:  # noqa: BLE001
            return None
        mine = [msg["key"] for _, msg in events if msg.get("worker") == worker]
        return mine[-1] if mine else None

    def restart(self, worker: str) -> None:
        self._asked.pop(worker, None)
        try:
            self.client.restart_workers([worker], raise_for_error=True)
        except Exception:  # noqa: BLE001 - a worker without a nanny: end its process
            with contextlib.suppress(Exception):  # (it may be gone already)
                self.client.run(os._exit, 1, workers=[worker], wait=False)

    def close(self) -> None:
        self._threads.shutdown(wait=False, cancel_futures=True)


def _definition(spec: SweepSpec) -> dict[str, Any]:
    return {"controllers": list(spec.controllers), "scenarios": list(spec.scenarios),
            "fixed": list(spec.fixed), "vary": [str(v) for v in spec.vary],
            "samples": spec.samples, "seed": spec.seed, "grid": spec.grid,
            "stop_time": spec.stop_time if spec.stop_time is not None else "scenario's",
            "step": spec.step, "ordering": spec.ordering, "sensor_noise_V": spec.sensor_noise,
            "delay_steps": spec.delay,
            "plate_modes": list(spec.plate_modes) if spec.plate_modes is not None
            else "the FMUs' Plate.fmu",
            **({"conditions": "; ".join(c.describe() for c in spec.conditions)}
               if spec.conditions is not None else {})}


def _outside_controller(controller: str, spec: SweepSpec) -> tuple[str, Path] | None:
    """(label, path) of ``controller`` if it is an FMU built from none of the built-in laws."""
    if controller in model_identifiers():
        return None
    fmu_dir = Path(spec.fmu_dir) if spec.fmu_dir is not None else DEFAULT_FMUS
    label, path = run_labels([controller], fmu_dir)[0]
    return None if registered_law(path) is not None else (label, path)


def score(controller: str, out: Path | str, samples: int = BATTERY_SAMPLES,
          seed: int = BATTERY_SEED, baselines: Sequence[str] | None = None,
          stop_time: float | None = None, step: float = 1e-4, sensor_noise: float = 0.0,
          delay: int = 0, fmu_dir: Path | str | None = None, client: Any = None,
          workers: int | None = None, scheduler: str | None = None,
          progress: bool | None = None, scenarios: Sequence[str] | None = None,
          run_timeout: float | None = None, max_runs: int = MAX_RUNS,
          plate_modes: Sequence[int] | None = None,
          conditions: Sequence[Condition] | None = None, budget_peak_v: float = 0.0,
          budget_rms_v: float = 0.0, tune_generations: int = 4,
          tune_population: int = 4,
          params: Sequence[tuple[str, dict[str, Any]]] = (),
          controller_gains: Sequence[str] = ()) -> tuple[pd.DataFrame, SweepResult]:
    """The battery (or ``scenarios``) for ``controller`` (a law name or an FMU path) and the
    built-in baselines, against the FMUs' plate, against truth plates of ``plate_modes``
    modes each, or once per row of ``conditions`` (the robustness battery,
    ``ROBUSTNESS_BATTERY``): writes ``OUT/runs.csv``, ``OUT/scorecard.csv`` and
    ``OUT/report.html``.

    With ``budget_peak_v`` (and/or ``budget_rms_v``) every built-in law is first tuned to that
    budget on each scenario (``cosim.tune.tune_to_budget``: its ``tuning`` gains, a short
    search of ``tune_generations`` x ``tune_population`` per gain, on the nominal plate) and
    scored with its tuned gains and v_max at the budget: equal effort by construction. The
    scorecard gains the tuned attenuation and the share of the budget each law's peak uses
    (``budget_flag`` names the laws that cannot use it). A controller FMU from elsewhere drives
    the patches through rails at the peak budget (``SweepSpec.voltage_rails``), and is tuned
    the same way in ``controller_gains`` (its parameters, ``NAME`` or ``NAME=LOW:HIGH``; its
    co-simulation behind those rails, ``cosim.tune``), or scored at its own settings without
    them. ``params`` ((law, gains) of parameter files, ``cosim.tune.read_params``) set those
    laws' gains in every scenario instead (not with a budget, which tunes them).
    """
    from ..tune import tune_outside_to_budget, tune_to_budget

    spec = score_spec(controller, samples, seed, baselines, stop_time, step, sensor_noise,
                      delay, fmu_dir, scenarios, run_timeout, max_runs, plate_modes,
                      conditions)
    budget_rows: list[dict[str, Any]] = []
    given: dict[str, dict[str, Any]] = {}
    for law, gains in params:
        if law not in spec.controllers:
            raise ConfigurationError(f"a parameter file tunes {law}, which is not among the "
                                     f"scorecard's controllers ({', '.join(spec.controllers)})")
        given[law] = {**given.get(law, {}), **gains}
    if given and (budget_peak_v or budget_rms_v):
        raise ConfigurationError("--params with a budget: the budget tunes every law itself; "
                                 "give one of them")
    if given:
        spec.law_gains = {scenario: given for scenario in spec.scenarios}
    outside = _outside_controller(controller, spec)
    if controller_gains and (outside is None or not (budget_peak_v or budget_rms_v)):
        raise ConfigurationError("--controller-gains tunes a controller FMU from elsewhere at a "
                                 "budget (--budget-peak-v or --budget-rms-v); a built-in law "
                                 "is tuned in its own tuning gains")
    if outside is not None and budget_peak_v:
        spec.voltage_rails = {outside[0]: budget_peak_v}
    if budget_peak_v or budget_rms_v:
        laws = [name for name in spec.controllers if name in model_identifiers()]
        with (contextlib.nullcontext(client) if client is not None
              else connect(workers, scheduler)) as tuning_client:
            spec.law_gains, budget_rows = tune_to_budget(
                laws, spec.scenarios, out, budget_peak_v, budget_rms_v, tuning_client,
                tune_generations, tune_population, spec.seed, spec.step)
            if outside is not None:
                label, path = outside
                outside_gains, outside_rows = tune_outside_to_budget(
                    label, path, controller_gains, spec.scenarios, out, budget_peak_v,
                    budget_rms_v, tuning_client, tune_generations, tune_population, spec.seed,
                    spec.step, fmu_dir=spec.fmu_dir)
                for scenario, gains in outside_gains.items():
                    spec.law_gains.setdefault(scenario, {})[label] = gains
                budget_rows += outside_rows
            result = run_sweep(spec, out, client=tuning_client, progress=progress,
                               report=False)
    else:
        result = run_sweep(spec, out, client=client, workers=workers, scheduler=scheduler,
                           progress=progress, report=False)
    card = scorecard(result.runs)
    if budget_rows:
        card = card.merge(pd.DataFrame(budget_rows), on=["scenario", "controller"], how="left")
    out = Path(out)
    card.to_csv(out / "scorecard.csv", index=False, float_format="%.6g")
    write_report(result.runs, out, spec.varied_names, title=f"Scorecard: {controller}",
                 definition=_definition(spec))
    return card, result
