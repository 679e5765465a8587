"""One run of a study, on a worker: the FMUs from their bytes, the co-simulation, the row
(``execute_run``), and the runs this worker process is executing (``running_for``, which the
watchdog asks for).
"""

from __future__ import annotations

import hashlib
import math
import os
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from ..master import CoSimulation, CoSimulationError
from ..metrics import attenuation_db, settling_time, window_mask
from ..results import Results, divergence, divergence_text, run_metrics, runaway
from ..scenarios import SCENARIOS, Scenario
from ..sensing import SensorPath
from ..system import (
    PLATE,
    ConfigurationError,
)
from .spec import RunSpec
from .table import STATUS_DIVERGED, STATUS_FAILED, STATUS_OK, one_line

# ---- one run, on a worker ----
_unpacked: dict[str, Path] = {}


def _fmu_file(digest: str, label: str, data: bytes) -> Path:
    """The FMU of this content hash as a file on this worker, written once per process."""
    if digest in _unpacked and _unpacked[digest].exists():
        return _unpacked[digest]
    try:
        from distributed import get_worker

        root = Path(get_worker().local_directory)
    except ValueError:  # not on a dask worker
        root = Path(tempfile.gettempdir())
    folder = root / "cosim-fmus" / digest
    path = folder / f"{label}.fmu"
    if not path.exists():
        if hashlib.sha256(data).hexdigest() != digest:
            raise ConfigurationError(f"the bytes of {label}.fmu do not match their hash")
        folder.mkdir(parents=True, exist_ok=True)
        partial = folder / f".{label}.{os.getpid()}.part"
        partial.write_bytes(data)
        os.replace(partial, path)  # atomic: another process may be writing the same file
    _unpacked[digest] = path
    return path


def fmu_payload(data: bytes) -> bytes:
    """A task that holds the FMU's bytes: recomputed from the scheduler if its worker dies."""
    return data


def study_metrics(results: Results, reference: dict[str, Any] | None,
                  scenario: Scenario) -> dict[str, float]:
    """The row metrics of a run; ``reference`` is the open-loop row of the same scenario and
    sample (None for the open loop itself). Same definitions as ``results.run_metrics`` (the
    voltages are what the patches got).
    """
    base = run_metrics(results, None, scenario)
    if base.get("diverged"):
        raise Diverged(base["diverged"])
    start = base["window_start_s"]
    q = results.matrix(PLATE, "q")
    mask = window_mask(results.time, start)
    own_peak = float(np.abs(q[mask]).max()) if q.size and mask.any() else 0.0
    out = {"rms_q_m": base["rms_q_m"], "window_peak_q_m": own_peak,
           "peak_v": base["peak_voltage_V"], "rms_v": base["rms_voltage_V"]}
    if reference is None:
        ref_rms, ref_peak = out["rms_q_m"], own_peak
    elif reference.get("status") == STATUS_OK:
        ref_rms, ref_peak = float(reference["rms_q_m"]), float(reference["window_peak_q_m"])
    else:
        ref_rms = ref_peak = math.nan
    out["attenuation_db"] = attenuation_db(out["rms_q_m"], ref_rms) \
        if math.isfinite(ref_rms) else math.nan
    ran_away = runaway(results, out["attenuation_db"])
    if ran_away is not None:
        raise Diverged(ran_away)
    out["settling_s"] = settling_time(results.time, q, 0.05 * ref_peak, start) \
        if scenario.settles and math.isfinite(ref_peak) else math.nan
    return out


class Diverged(RuntimeError):
    """A run that left the physically meaningful range: a ``diverged`` row."""


def base_row(run: RunSpec) -> dict[str, Any]:
    return {"key": run.key, "controller": run.controller, "scenario": run.scenario,
            "plate_modes": run.plate_modes, "condition": run.condition, "sample": run.sample,
            **run.values}


# The runs this worker process is executing (key -> time.monotonic() at its start): the
# watchdog asks every worker for them, so only a run that is executing is timed, never one
# that waits in a worker's queue.
_running: dict[str, float] = {}


def running_for() -> dict[str, float]:
    """Seconds each run in this worker process has been executing (run on each worker)."""
    now = time.monotonic()
    return {key: now - started for key, started in list(_running.items())}


RUN_STARTED = "smartplate-run-started"  # the topic of the scheduler's events of run starts


def _announce(key: str) -> None:
    """Tell the scheduler this worker starts the run (the watchdog's record of which run a
    worker that stopped answering executes); nothing outside a dask worker.
    """
    try:
        from distributed import get_worker

        worker = get_worker()
    except (ImportError, ValueError):
        return
    worker.log_event(RUN_STARTED, {"key": key, "worker": worker.address})


def execute_run(run: RunSpec, plate_fmu: bytes, controller_fmu: bytes | None,
                reference: dict[str, Any] | None) -> dict[str, Any]:
    """Run one co-simulation and return its row; any failure becomes a ``failed`` row."""
    _announce(run.key)
    _running[run.key] = time.monotonic()
    try:
        return _execute_run(run, plate_fmu, controller_fmu, reference)
    finally:
        _running.pop(run.key, None)


def _execute_run(run: RunSpec, plate_fmu: bytes, controller_fmu: bytes | None,
                 reference: dict[str, Any] | None) -> dict[str, Any]:
    start = time.perf_counter()
    row = base_row(run)
    try:
        with threadpool_limits(limits=1, user_api="blas"):  # one core per worker process
            plate = _fmu_file(run.plate_digest, "Plate", plate_fmu)
            ctrl = None
            if run.controller_digest is not None and controller_fmu is not None:
                ctrl = _fmu_file(run.controller_digest, run.controller, controller_fmu)
            scenario = SCENARIOS[run.scenario].mismatched(**dict(run.scenario_changes))
            sim = CoSimulation(plate, ctrl, list(run.assignments), f_ext=scenario.f_ext(),
                               leave_unconnected=["f_ext"], skip_foreign_parameters=ctrl is None,
                               sensor=SensorPath(run.sensor_noise, run.delay, run.noise_seed),
                               amplifier=run.amplifier)
            results = sim.run(run.stop_time, run.step, run.ordering, progress=False,
                              timeout=run.timeout)
            row.update(study_metrics(results, reference, scenario))
        row.update(status=STATUS_OK, error="")
    except Diverged as exc:
        row.update(status=STATUS_DIVERGED, error=divergence_text(run.controller, exc.args[0]))
    except CoSimulationError as exc:
        # A loop the plate's guards stopped on its way out of range (a discarded step, as
        # spillover on a truth plate ends) is that law's result, as in `cosim run`.
        diverged = divergence(exc.results) if exc.results is not None else None
        if diverged is not None:
            row.update(status=STATUS_DIVERGED,
                       error=one_line(f"{divergence_text(run.controller, diverged)}; then {exc}"))
        else:
            row.update(status=STATUS_FAILED, error=one_line(f"{type(exc).__name__}: {exc}"))
    except Exception as exc:  # noqa: BLE001 - a run that fails is a row, never a lost sweep
        row.update(status=STATUS_FAILED, error=one_line(f"{type(exc).__name__}: {exc}"))
    row["wall_s"] = time.perf_counter() - start
    return row
