"""Controller studies on dask.distributed: sweeps, Monte Carlo robustness, scorecards.

A study is a set of independent co-simulation runs, the cartesian product of controllers x
scenarios x parameter samples (plus one open-loop run per scenario and sample, the reference of
the attenuation and settling metrics). ``run_sweep`` plans the runs, sends them to a dask
cluster (a ``LocalCluster`` of single-threaded worker processes by default, or any running
scheduler), and appends one row per run to ``OUT/runs.csv`` as runs finish:

* every run is keyed by a hash of everything that defines it (both FMUs' contents, scenario,
  parameter assignments, step, stop time, ordering, sensor path); rerunning the same study with
  the same output folder skips the keys already in ``runs.csv``;
* a run that fails is a row (``status`` = ``failed`` and the error), never a lost sweep; a task
  whose worker dies is retried on another worker by the scheduler;
* the FMUs travel with the tasks as bytes held by the scheduler (no shared file system); each
  worker process unpacks each FMU once, into its local directory, keyed by content hash.

``load_runs`` returns the table as a pandas DataFrame, ``summarize`` the median and 5th/95th
percentiles per controller and scenario, ``write_report`` the plots and ``report.html``, and
``score`` runs the fixed scorecard battery (``BATTERY_SCENARIOS`` x ``BATTERY_VARIATIONS``).
"""

from __future__ import annotations

import base64
import contextlib
import csv
import dataclasses
import hashlib
import html
import json
import math
import os
import queue
import re
import socket
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .locate import DEFAULT_FMUS, OPEN_LOOP, checked_names, ensure_fmus, run_labels
from .metrics import attenuation_db, settling_time, window_mask
from .plotting import pyplot
from .results import Results, divergence_text, run_metrics
from .scenarios import SCENARIOS, Scenario
from .system import (
    CTRL,
    GAUSS_SEIDEL,
    PLATE,
    Assignment,
    ConfigurationError,
    check_ordering,
    registered_law,
    resolve_assignments,
    variable_kinds,
)

__all__ = ["BATTERY_SCENARIOS", "BATTERY_VARIATIONS", "METRICS", "OPEN_LOOP", "RunSpec",
           "SweepResult", "SweepSpec", "Variation", "battery_scenarios", "connect",
           "execute_run", "load_runs", "plan", "run_sweep", "score", "score_spec", "scorecard",
           "study_metrics", "summarize", "unit_samples", "write_report"]

METRICS = ("attenuation_db", "settling_s", "peak_v", "rms_v")
"""The metrics of a study row: attenuation of the RMS modal amplitude against the open loop
(dB), settling time to 5 % of the open loop's peak (s, scenarios with a free decay), peak and
RMS actuator voltage (V)."""
REFERENCE_COLUMNS = ("rms_q_m", "window_peak_q_m")
STATUS_OK, STATUS_FAILED = "ok", "failed"
STATUS_DIVERGED = "diverged"  # left the physically meaningful range (results.divergence)
MAX_RUNS = 100_000  # the default bound of a plan (--max-runs): 10^5 runs are hours of work

# The scorecard battery: the disturbance library x a Monte Carlo of plant uncertainty. Only the
# plate's parameters vary (``plate.`` prefix): the controllers keep the nominal model, which is
# what model uncertainty means.
BATTERY_SCENARIOS = ("static-load", "slow-load", "sine", "periodic", "noise", "impulse",
                     "amplitude-0.5", "amplitude-1")
BATTERY_VARIATIONS = ("plate.E=10%", "plate.h=5%", "plate.zeta[1]=0.002:0.01",
                      "plate.zeta[2]=0.002:0.01", "plate.d31=10%", "plate.patch_x[1]=5%",
                      "plate.patch_x[2]=5%")
BATTERY_SAMPLES = 8
BATTERY_SEED = 2022


def battery_scenarios() -> list[str]:
    """The battery's scenarios that exist in this version (``periodic`` is optional)."""
    return [name for name in BATTERY_SCENARIOS if name in SCENARIOS]


# ---- the study definition ----
@dataclass(frozen=True)
class Variation:
    """``NAME=SPREAD``: ``plate.E=10%`` (uniform within +-10 % of the nominal value) or
    ``plate.zeta[1]=0.002:0.02`` (uniform in an absolute range)."""

    name: str
    relative: float | None = None
    low: float | None = None
    high: float | None = None

    @staticmethod
    def parse(text: str) -> Variation:
        if "=" not in text:
            raise ConfigurationError(f"--vary {text!r} must look like NAME=10% or NAME=LOW:HIGH")
        name, spread = (s.strip() for s in text.split("=", 1))
        Assignment.parse(f"{name}=0")  # the name follows the assignment rules
        try:
            if spread.endswith("%"):
                relative = float(spread[:-1]) / 100
            else:
                low, high = (float(s) for s in spread.split(":"))
        except ValueError:
            raise ConfigurationError(f"--vary {text!r}: SPREAD must be a percentage (10%) or "
                                     "an absolute range LOW:HIGH") from None
        if spread.endswith("%"):
            if not (math.isfinite(relative) and 0 < relative < 1):
                raise ConfigurationError(f"--vary {text!r}: the relative spread must be in "
                                         f"(0 %, 100 %) (got {spread})")
            return Variation(name, relative=relative)
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ConfigurationError(f"--vary {text!r}: the range needs finite LOW < HIGH")
        return Variation(name, low=low, high=high)

    def bounds(self, nominal: float) -> tuple[float, float]:
        """The range of the uniform distribution around ``nominal``."""
        if self.relative is None:
            return float(self.low), float(self.high)  # type: ignore[arg-type]
        if nominal == 0:
            raise ConfigurationError(f"--vary {self}: the nominal value is 0, so a relative "
                                     "spread is empty; give an absolute range LOW:HIGH")
        a, b = nominal * (1 - self.relative), nominal * (1 + self.relative)
        return min(a, b), max(a, b)

    def value(self, nominal: float, u: float) -> float:
        """The parameter value at the unit coordinate ``u`` in [0, 1]."""
        low, high = self.bounds(nominal)
        return low * (1.0 - u) + high * u  # exact at both ends

    def __str__(self) -> str:
        if self.relative is not None:
            return f"{self.name}={100 * self.relative:g}%"
        return f"{self.name}={self.low!r}:{self.high!r}"


def unit_samples(n_params: int, samples: int, seed: int, grid: bool = False) -> np.ndarray:
    """(S, n_params) coordinates in [0, 1]: seeded uniform samples, or a full factorial of
    ``samples`` evenly spaced levels per parameter (S = samples ** n_params) with ``grid``.

    Drawn on the client from numpy's PCG64 of ``seed``: the same seed gives the same samples
    on any cluster."""
    if samples < 1:
        raise ConfigurationError(f"--samples must be >= 1 (got {samples})")
    if n_params == 0:
        return np.zeros((samples if not grid else 1, 0))
    if grid:
        levels = np.linspace(0.0, 1.0, samples) if samples > 1 else np.array([0.5])
        mesh = np.meshgrid(*([levels] * n_params), indexing="ij")
        return np.column_stack([m.ravel() for m in mesh])
    return np.random.default_rng(seed).random((samples, n_params))


def _entries(value: str | Sequence[str]) -> list[str]:
    """An option's entries: a comma-separated text (the command line) or a list, whose
    entries are kept whole (a path may hold a comma)."""
    return value.split(",") if isinstance(value, str) else list(value)


@dataclass
class SweepSpec:
    """Everything that defines a study (the options of ``cosim sweep``)."""

    controllers: Sequence[str]  # law names or .fmu paths (a list, or one comma-separated text)
    scenarios: Sequence[str] = ("paper",)
    fixed: Sequence[str] = ()  # NAME=VALUE, as --set
    vary: Sequence[Variation | str] = ()
    samples: int = 1
    seed: int = 0
    grid: bool = False
    stop_time: float | None = None  # None: each scenario's own
    step: float = 1e-4
    ordering: str = GAUSS_SEIDEL
    sensor_noise: float = 0.0  # V RMS
    delay: int = 0  # communication steps
    fmu_dir: Path | str | None = None  # None: the project's fmus/ (built if missing)
    run_timeout: float | None = None  # s of wall time per run (None: no limit)
    max_runs: int = MAX_RUNS  # a plan larger than this is refused before it is built

    def __post_init__(self) -> None:
        self.vary = [v if isinstance(v, Variation) else Variation.parse(v) for v in self.vary]
        names = [v.name for v in self.vary]
        if len(set(names)) != len(names):
            raise ConfigurationError(f"--vary: a parameter is varied twice in {names}")
        self.scenarios = checked_names("--scenarios", _entries(self.scenarios))
        unknown = [s for s in self.scenarios if s not in SCENARIOS]
        if unknown:
            raise ConfigurationError(f"--scenarios: unknown {unknown}; choose "
                                     f"from {sorted(SCENARIOS)}")
        self.controllers = checked_names("--controllers", _entries(self.controllers))
        check_ordering(self.ordering)
        if self.run_timeout is not None and not (math.isfinite(self.run_timeout)
                                                 and self.run_timeout > 0):
            raise ConfigurationError(f"--run-timeout must be > 0 s (got {self.run_timeout})")
        runs = self.run_count
        if runs > self.max_runs:
            raise ConfigurationError(f"the study has {runs:,} runs, more than --max-runs "
                                     f"{self.max_runs:,}; raise --max-runs to run it")
        if not (math.isfinite(self.step) and self.step > 0):
            raise ConfigurationError(f"--step must be > 0 s (got {self.step})")
        if self.stop_time is not None and not (math.isfinite(self.stop_time)
                                               and self.stop_time > 0):
            raise ConfigurationError(f"--stop-time must be > 0 s (got {self.stop_time})")
        for text in self.fixed:
            Assignment.parse(text)
        from .sensing import SensorPath

        try:
            SensorPath(self.sensor_noise, self.delay)
        except ValueError as exc:
            raise ConfigurationError(str(exc)) from None
        self.check_delay()

    @property
    def run_count(self) -> int:
        """How many runs the plan has (open loops included), computed before it is built."""
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) \
                or self.samples < 1:
            raise ConfigurationError(f"--samples must be a whole number >= 1 (got "
                                     f"{self.samples!r})")
        n_vary = len(self.vary)
        per_scenario = (self.samples ** n_vary if n_vary else 1) if self.grid else self.samples
        return len(self.scenarios) * per_scenario * (1 + len(self.controllers))

    def check_delay(self) -> None:
        """The measurement delay is shorter than every run of the study."""
        for name in self.scenarios:
            stop = self.stop_time if self.stop_time is not None else SCENARIOS[name].stop_time
            steps = round(stop / self.step)
            if self.delay >= steps:
                raise ConfigurationError(f"--delay {self.delay} steps is not shorter than the "
                                         f"runs of {name!r} ({steps} steps)")

    @property
    def variations(self) -> list[Variation]:
        """``vary`` parsed (``__post_init__`` turns every text into a Variation)."""
        return [v if isinstance(v, Variation) else Variation.parse(v) for v in self.vary]

    @property
    def varied_names(self) -> list[str]:
        return [v.name for v in self.variations]


@dataclass(frozen=True)
class RunSpec:
    """One run of a study: what a worker needs besides the FMUs' bytes."""

    key: str
    controller: str  # label: law name, FMU stem or OPEN_LOOP
    scenario: str
    sample: int
    values: dict[str, float]  # varied parameter -> value (nan where it does not apply)
    assignments: tuple[str, ...]
    stop_time: float
    step: float
    ordering: str
    sensor_noise: float
    delay: int
    noise_seed: int
    plate_digest: str
    controller_digest: str | None
    reference_key: str | None  # the open-loop run of the same scenario and sample
    timeout: float | None = None  # s of wall time (not part of the key: it defines no result)


@dataclass
class _Fmu:
    label: str
    path: Path | None
    digest: str | None = None
    data: bytes | None = None
    starts: dict[str, tuple[str, float | None]] = field(default_factory=dict)
    law: str | None = None  # the built-in law it was built from (a scenario's law_changes)
    kinds: dict[str, tuple[str, str, dict[str, int]]] = field(default_factory=dict)


def _read_fmu(label: str, path: Path | None) -> _Fmu:
    if path is None:
        return _Fmu(label, None)
    from .fmi import model_description

    data = path.read_bytes()
    md = model_description(path)
    starts = {}
    for v in md.modelVariables:
        if v.causality in ("parameter", "input"):
            try:
                start = float(v.start) if v.start is not None and v.type == "Real" else None
            except ValueError:
                start = None
            starts[v.name] = (v.type, start)
    return _Fmu(label, path, hashlib.sha256(data).hexdigest(), data, starts,
                registered_law(path), variable_kinds(md.modelVariables))


def _nominal(variation: Variation, fmus: dict[str, _Fmu],
             assignments: Sequence[Assignment]) -> float | None:
    """The value the varied parameter has without the variation, in every FMU the variation
    reaches, by the master's assignment rule (None: no FMU of the run has it, as ctrl.NAME in
    an open-loop run)."""
    target = Assignment.parse(f"{variation.name}=0")
    present = {key: fmu for key, fmu in fmus.items() if fmu.path is not None}
    kinds = {key: fmu.kinds for key, fmu in present.items()}
    for key in [target.target] if target.target else list(present):
        kind, causality, _items = kinds.get(key, {}).get(target.name, ("", "", {}))
        if causality in ("parameter", "input") and kind != "Real":
            raise ConfigurationError(f"--vary {variation}: {key}.{target.name} is {kind}; only "
                                     "Real parameters can be varied")
    reached = [key for key, _name, _value in resolve_assignments([target], kinds,
                                                                 skip_foreign=True)]
    nominal = {key: present[key].starts[target.name][1] for key in reached}
    same_name = [a for a in assignments if a.name == target.name]
    for key, _name, value in resolve_assignments(same_name, kinds, skip_foreign=True):
        if key in nominal:  # in order: the last assignment that reaches an FMU wins
            nominal[key] = value
    for key, value in nominal.items():
        if value is None:
            raise ConfigurationError(f"--vary {variation}: {key}.{target.name} has no start "
                                     "value to vary around; give an absolute range LOW:HIGH")
    if len(set(nominal.values())) > 1:
        held = " and ".join(f"{key}.{target.name} = {value!r}" for key, value in nominal.items())
        raise ConfigurationError(f"--vary {variation} sets {target.name} on every FMU, which "
                                 f"hold different values without it ({held}); vary "
                                 f"plate.{target.name} or ctrl.{target.name}")
    return next(iter(nominal.values()), None)


def _key(payload: dict[str, Any]) -> str:
    text = json.dumps(payload, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _controller_files(spec: SweepSpec, fmu_dir: Path) -> list[tuple[str, Path]]:
    return run_labels(spec.controllers, fmu_dir)


def plan(spec: SweepSpec) -> tuple[list[RunSpec], dict[str, bytes]]:
    """Every run of the study (open loops first) and the FMUs' bytes by content hash."""
    fmu_dir = Path(spec.fmu_dir) if spec.fmu_dir is not None else DEFAULT_FMUS
    ensure_fmus(fmu_dir, quiet=True)
    plate = _read_fmu(PLATE, fmu_dir / "Plate.fmu")
    controllers = [_read_fmu(label, path) for label, path in _controller_files(spec, fmu_dir)]
    blobs = {f.digest: f.data for f in [plate, *controllers] if f.digest and f.data}
    variations = spec.variations
    units = unit_samples(len(variations), spec.samples, spec.seed, spec.grid)
    fixed = [Assignment.parse(a) for a in spec.fixed]
    runs: list[RunSpec] = []
    for scenario_name in spec.scenarios:
        scenario = SCENARIOS[scenario_name]
        stop_time = spec.stop_time if spec.stop_time is not None else scenario.stop_time
        scenario_def = dataclasses.asdict(scenario)
        for sample, u in enumerate(units):
            noise_seed = int(np.random.default_rng([spec.seed, sample]).integers(2**31))
            reference_key = None
            for ctrl in [_Fmu(OPEN_LOOP, None), *controllers]:
                fmus = {PLATE: plate, CTRL: ctrl}
                # a varied window, like a set one, keeps the periodic scenario's window off
                chosen = [*spec.fixed, *(v.name for v in variations)]
                base = [*(Assignment.parse(a) for a in scenario.assignments(ctrl.law, chosen)),
                        *fixed]
                values: dict[str, float] = {}
                varied: list[str] = []
                for variation, coordinate in zip(variations, u, strict=True):
                    nominal = _nominal(variation, fmus, base)
                    if nominal is None:
                        values[variation.name] = math.nan
                        continue
                    value = variation.value(nominal, float(coordinate))
                    values[variation.name] = value
                    varied.append(f"{variation.name}={value!r}")
                assignments = (*(str(a) for a in base), *varied)
                closed = ctrl.path is not None
                payload = {"plate": plate.digest, "controller": ctrl.digest,
                           "label": ctrl.label, "scenario": scenario_def, "sample": sample,
                           "assignments": assignments, "stop_time": stop_time,
                           "step": spec.step, "ordering": spec.ordering,
                           "sensor": [spec.sensor_noise, spec.delay, noise_seed] if closed
                           else None}
                run = RunSpec(_key(payload), ctrl.label, scenario_name, sample, values,
                              assignments, stop_time, spec.step, spec.ordering,
                              spec.sensor_noise if closed else 0.0,
                              spec.delay if closed else 0, noise_seed, str(plate.digest),
                              ctrl.digest, reference_key, spec.run_timeout)
                if not closed:
                    reference_key = run.key
                runs.append(run)
    for variation in variations:
        if all(math.isnan(r.values[variation.name]) for r in runs):
            raise ConfigurationError(f"--vary {variation}: no FMU of this study has a parameter "
                                     f"{Assignment.parse(variation.name + '=0').name!r}")
    return runs, blobs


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


def _fmu_payload(data: bytes) -> bytes:
    """A task that holds the FMU's bytes: recomputed from the scheduler if its worker dies."""
    return data


def study_metrics(results: Results, reference: dict[str, Any] | None,
                  scenario: Scenario) -> dict[str, float]:
    """The row metrics of a run; ``reference`` is the open-loop row of the same scenario and
    sample (None for the open loop itself). Same definitions as ``results.run_metrics``."""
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
    out["settling_s"] = settling_time(results.time, q, 0.05 * ref_peak, start) \
        if scenario.settles and math.isfinite(ref_peak) else math.nan
    return out


class Diverged(RuntimeError):
    """A run that left the physically meaningful range: a ``diverged`` row."""


def _base_row(run: RunSpec) -> dict[str, Any]:
    return {"key": run.key, "controller": run.controller, "scenario": run.scenario,
            "sample": run.sample, **run.values}


# The runs this worker process is executing (key -> time.monotonic() at its start): the
# watchdog asks every worker for them, so only a run that is executing is timed, never one
# that waits in a worker's queue.
_running: dict[str, float] = {}


def running_for() -> dict[str, float]:
    """Seconds each run in this worker process has been executing (run on each worker)."""
    now = time.monotonic()
    return {key: now - started for key, started in list(_running.items())}


def execute_run(run: RunSpec, plate_fmu: bytes, controller_fmu: bytes | None,
                reference: dict[str, Any] | None) -> dict[str, Any]:
    """Run one co-simulation and return its row; any failure becomes a ``failed`` row."""
    _running[run.key] = time.monotonic()
    try:
        return _execute_run(run, plate_fmu, controller_fmu, reference)
    finally:
        _running.pop(run.key, None)


def _execute_run(run: RunSpec, plate_fmu: bytes, controller_fmu: bytes | None,
                 reference: dict[str, Any] | None) -> dict[str, Any]:
    from threadpoolctl import threadpool_limits

    from .master import CoSimulation
    from .sensing import SensorPath

    start = time.perf_counter()
    row = _base_row(run)
    try:
        with threadpool_limits(limits=1, user_api="blas"):  # one core per worker process
            plate = _fmu_file(run.plate_digest, "Plate", plate_fmu)
            ctrl = None
            if run.controller_digest is not None and controller_fmu is not None:
                ctrl = _fmu_file(run.controller_digest, run.controller, controller_fmu)
            scenario = SCENARIOS[run.scenario]
            sim = CoSimulation(plate, ctrl, list(run.assignments), f_ext=scenario.f_ext(),
                               leave_unconnected=["f_ext"], skip_foreign_parameters=ctrl is None,
                               sensor=SensorPath(run.sensor_noise, run.delay, run.noise_seed))
            results = sim.run(run.stop_time, run.step, run.ordering, progress=False,
                              timeout=run.timeout)
            row.update(study_metrics(results, reference, scenario))
        row.update(status=STATUS_OK, error="")
    except Diverged as exc:
        row.update(status=STATUS_DIVERGED, error=divergence_text(run.controller, exc.args[0]))
    except Exception as exc:  # noqa: BLE001 - a run that fails is a row, never a lost sweep
        row.update(status=STATUS_FAILED, error=_one_line(f"{type(exc).__name__}: {exc}"))
    row["wall_s"] = time.perf_counter() - start
    return row


TIMED_OUT = "timed out: "  # how the master's wall-time limit starts its error
HUNG = "hung: "  # how the watchdog's row starts its error


def stopped_by_time_limit(row: dict[str, Any]) -> bool:
    """A failed row of a run that --run-timeout or the watchdog stopped (not a result)."""
    error = str(row.get("error", ""))
    return row.get("status") == STATUS_FAILED and (
        error.startswith(HUNG) or f"CoSimulationError: {TIMED_OUT}" in error)


def _one_line(text: str) -> str:
    return re.sub(r"\s*\n\s*", " | ", text.strip())


# ---- the table on disk ----
def columns_for(varied: Sequence[str]) -> list[str]:
    """The columns of runs.csv for these varied parameters."""
    return ["key", "controller", "scenario", "sample", *varied, "status", "error", *METRICS,
            *REFERENCE_COLUMNS, "wall_s"]


def _read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """Header and complete rows of a runs.csv (a line cut by a crash is skipped)."""
    if not path.exists():
        return [], []
    try:
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, [])
            if header and not {"key", "status", "sample"} <= set(header):
                raise ConfigurationError(f"{path} is not a study's runs table (its header has "
                                         "no key, status and sample columns); use another "
                                         "--out")
            rows = [dict(zip(header, r, strict=True)) for r in reader
                    if len(r) == len(header) and r[header.index("status")] in (
                        STATUS_OK, STATUS_FAILED, STATUS_DIVERGED)
                    and r[header.index("sample")].isdigit()]
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ConfigurationError(f"{path} is not a readable runs table ({exc}); use another "
                                 "--out") from None
    return header, rows


class RowWriter:
    """Appends rows to runs.csv, one flushed line each, so a crash loses no finished run."""

    def __init__(self, path: Path, columns: list[str]) -> None:
        self.path, self.columns = path, columns
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists() and path.stat().st_size:
            data = path.read_bytes()
            if not data.endswith(b"\n"):  # a line cut by a crash: drop it before appending
                with path.open("r+b") as fh:
                    fh.truncate(data.rfind(b"\n") + 1)
        new = not path.exists() or path.stat().st_size == 0
        self._fh = path.open("a", newline="")
        self._writer = csv.DictWriter(self._fh, columns, extrasaction="ignore")
        if new:
            self._writer.writeheader()
            self._flush()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow({k: _cell(row.get(k, "")) for k in self.columns})
        self._flush()

    def _flush(self) -> None:
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def _cell(value: Any) -> Any:
    if isinstance(value, float | np.floating):
        return repr(float(value))  # full precision, inf and nan included
    if isinstance(value, str):
        return _one_line(value)  # one line per row: a cut line is then a whole row
    return value


def load_runs(out: Path | str) -> pd.DataFrame:
    """``OUT/runs.csv`` as a DataFrame, one row per run (the last row of a key wins)."""
    path = Path(out) / "runs.csv"
    if not path.exists():
        raise FileNotFoundError(f"no study results at {path}")
    header, rows = _read_rows(path)
    frame = pd.DataFrame(rows, columns=header)
    for name in header:
        if name not in ("key", "controller", "scenario", "status", "error"):
            frame[name] = pd.to_numeric(frame[name], errors="coerce")
    frame["sample"] = frame["sample"].astype(int)
    frame["error"] = frame["error"].fillna("")
    return frame.drop_duplicates("key", keep="last").reset_index(drop=True)


# ---- running a study ----
@contextlib.contextmanager
def connect(workers: int | None = None, scheduler: str | None = None) -> Iterator[Any]:
    """A dask Client: on ``scheduler`` (tcp://HOST:PORT) or on a LocalCluster of ``workers``
    single-threaded worker processes (default: the number of cores)."""
    from distributed import Client, LocalCluster

    if scheduler:
        probe_scheduler(scheduler)
        try:
            client = Client(scheduler, timeout=30)
        except (OSError, TimeoutError) as exc:
            raise ConfigurationError(f"--scheduler {scheduler}: could not connect ({exc})") \
                from None
        try:
            yield client
        finally:
            client.close()
        return
    n = workers if workers is not None else (os.cpu_count() or 1)
    if n < 1:
        raise ConfigurationError(f"--workers must be >= 1 (got {n})")
    # Single-threaded BLAS in the workers (the nanny sets these before numpy is imported).
    env = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    with LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                      dashboard_address=":0", env=env) as cluster, Client(cluster) as client:
        yield client


SCHEDULER_HANDSHAKE_WAIT = 5.0  # s


def probe_scheduler(address: str, wait: float = SCHEDULER_HANDSHAKE_WAIT) -> None:
    """ConfigurationError unless a dask scheduler answers at a tcp://HOST:PORT address. A
    scheduler sends its handshake as soon as a connection opens; another server (an HTTP one)
    sends nothing, and dask's client would wait for it without end. Other protocols (tls://,
    ucx://) are left to dask."""
    match = re.fullmatch(r"(?:tcp://)?(\[[^\]/\s]+\]|[^:/\s\[\]]+):(\d{1,5})", address)
    if "://" in address and not address.startswith("tcp://"):
        return
    if match is None or not 0 < int(match.group(2)) < 65536:
        raise ConfigurationError(f"--scheduler {address!r}: not an address of the form "
                                 "tcp://HOST:PORT")
    host, port = match.group(1).strip("[]"), int(match.group(2))
    try:
        conn = socket.create_connection((host, port), timeout=wait)
    except TimeoutError:
        raise ConfigurationError(f"--scheduler {address}: no connection within {wait:g} s "
                                 "(a host that does not answer, or a firewall)") from None
    except OSError as exc:
        raise ConfigurationError(f"--scheduler {address}: no dask scheduler answers "
                                 f"({exc.strerror or exc})") from None
    try:
        with conn:
            conn.settimeout(wait)
            first = conn.recv(1)
    except TimeoutError:
        raise ConfigurationError(f"--scheduler {address}: the server there sent no dask "
                                 f"handshake within {wait:g} s (another kind of server?)") \
            from None
    except OSError as exc:
        raise ConfigurationError(f"--scheduler {address}: no dask scheduler answers "
                                 f"({exc.strerror or exc})") from None
    if not first:
        raise ConfigurationError(f"--scheduler {address}: the server closed the connection "
                                 "without a dask handshake")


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
    With ``report``, writes the plots and ``report.html`` into ``out`` at the end."""
    out = Path(out)
    runs, blobs = plan(spec)
    columns = columns_for(spec.varied_names)
    path = out / "runs.csv"
    header, old_rows = _read_rows(path)
    if header and header != columns:
        raise ConfigurationError(f"{path} holds a study with other columns ({header}); use "
                                 "another --out for a study with other varied parameters")
    done = {r["key"]: r for r in old_rows}  # (the last row of a key wins)
    # A run stopped by the wall-time limit has no result: a resumed study runs it again
    # (with the --run-timeout it is given now).
    done = {key: r for key, r in done.items() if not stopped_by_time_limit(r)}
    todo = [r for r in runs if r.key not in done]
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
    table = load_runs(out) if path.exists() else pd.DataFrame(columns=columns)
    order = {r.key: i for i, r in enumerate(runs)}  # the plan's order, not completion order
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

    payloads = {digest: client.submit(_fmu_payload, data, key=f"fmu-{digest}", pure=False)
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
            reference = _typed_row(done[run.reference_key])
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
        return {**_base_row(run), "status": STATUS_FAILED, "wall_s": math.nan, "error": error}

    try:
        while runs:
            with contextlib.suppress(queue.Empty):
                future = finished.get(timeout=WATCH_INTERVAL)
                run = runs.pop(future.key, None)  # None: a hung run, written already
                if run is None:
                    pass
                elif future.cancelled():  # cancelled with the open loop it depends on
                    record(run, failed_row(run, "not run: its open-loop reference run hung"
                                           if run.reference_key in hung_references else
                                           "cancelled"))
                else:
                    try:
                        row = future.result()
                    except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker after deaths
                        row = failed_row(run, _one_line(f"{type(exc).__name__}: {exc}"))
                    record(run, row)
            restart: dict[str, None] = {}  # (ordered, once each)
            for worker, key in watchdog.hung() if watchdog is not None else ():
                run = runs.pop(f"run-{key}", None)
                if run is None:  # it finished meanwhile, or is another client's
                    continue
                if run.reference_key is None:
                    hung_references.add(run.key)
                submitted[key].cancel()  # not retried elsewhere; its dependents go with it
                record(run, failed_row(run, watchdog.message))
                restart[worker] = None
            for worker in restart:
                watchdog.restart(worker)
    finally:
        if bar is not None:
            bar.close()
    return computed, failed


WATCH_INTERVAL = 1.0  # s between looks at the runs in progress
HUNG_GRACE = 10.0  # s past a run's timeout before its worker is restarted


class _HungRuns:
    """Runs that have been executing ``HUNG_GRACE`` s past their timeout: a call into an FMU
    that never returns, which the run's own timeout (checked between steps) cannot stop. Each
    is cancelled (with the runs that depend on it) and its worker restarted (a nanny starts a
    fresh process; a worker without a nanny is ended, and the cluster goes on without it).
    The time is the worker's own (``running_for``): a run waiting in a queue is not timed."""

    def __init__(self, client: Any, timeout: float) -> None:
        self.client, self.limit = client, timeout + HUNG_GRACE
        self.message = (f"{HUNG}no result {self.limit:g} s after the run started (a call into "
                        "an FMU did not return); its worker was restarted")
        self.next_look = time.monotonic() + WATCH_INTERVAL

    def hung(self) -> list[tuple[str, str]]:
        """(worker, run key) of the runs found hung (at most one look per WATCH_INTERVAL)."""
        now = time.monotonic()
        if now < self.next_look:
            return []
        self.next_look = now + WATCH_INTERVAL
        try:
            running = self.client.run(running_for, on_error="return")
        except Exception:  # noqa: BLE001 - the cluster is changing; the next look will do
            return []
        return [(worker, key) for worker, ages in running.items()
                if isinstance(ages, dict)  # (a worker that failed to answer: next time)
                for key, age in ages.items() if age > self.limit]

    def restart(self, worker: str) -> None:
        try:
            self.client.restart_workers([worker], raise_for_error=True)
        except Exception:  # noqa: BLE001 - a worker without a nanny: end its process
            with contextlib.suppress(Exception):  # (it may be gone already)
                self.client.run(os._exit, 1, workers=[worker], wait=False)


def _typed_row(row: dict[str, str]) -> dict[str, Any]:
    """A row read back from runs.csv with its reference numbers as floats."""
    typed: dict[str, Any] = dict(row)
    for name in REFERENCE_COLUMNS:
        try:
            typed[name] = float(row.get(name, "nan") or "nan")
        except ValueError:
            typed[name] = math.nan
    return typed


def _definition(spec: SweepSpec) -> dict[str, Any]:
    return {"controllers": list(spec.controllers), "scenarios": list(spec.scenarios),
            "fixed": list(spec.fixed), "vary": [str(v) for v in spec.vary],
            "samples": spec.samples, "seed": spec.seed, "grid": spec.grid,
            "stop_time": spec.stop_time if spec.stop_time is not None else "scenario's",
            "step": spec.step, "ordering": spec.ordering, "sensor_noise_V": spec.sensor_noise,
            "delay_steps": spec.delay}


# ---- tables ----
def summarize(runs: pd.DataFrame, metrics: Sequence[str] = METRICS) -> pd.DataFrame:
    """Per controller and scenario: runs, failures, median and 5th/95th percentile of each
    metric over the runs that succeeded."""
    rows = []  # ordered as the runs first appear (run_sweep orders them as planned)
    for (scenario, controller), group in runs.groupby(["scenario", "controller"], sort=False):
        ok = group[group["status"] == STATUS_OK]
        row: dict[str, Any] = {"controller": controller, "scenario": scenario,
                               "runs": len(group), "failed": int((group["status"]
                                                                  != STATUS_OK).sum())}
        for metric in metrics:
            values = ok[metric].to_numpy(dtype=float)
            values = values[~np.isnan(values)]
            for label, q in (("median", 50), ("p05", 5), ("p95", 95)):
                row[f"{metric}_{label}"] = _percentile(values, q)
        rows.append(row)
    table = pd.DataFrame(rows)
    if table.empty:
        return table
    scenario_rank = {name: i for i, name in enumerate(dict.fromkeys(runs["scenario"]))}
    controller_rank = {name: i for i, name in enumerate(dict.fromkeys(runs["controller"]))}
    controller_rank[OPEN_LOOP] = -1
    rank = [(scenario_rank[s], controller_rank[c])
            for s, c in zip(table["scenario"], table["controller"], strict=True)]
    return table.iloc[sorted(range(len(rank)), key=rank.__getitem__)].reset_index(drop=True)


def _percentile(values: np.ndarray, q: float) -> float:
    """Linear-interpolation percentile that keeps inf (a run that never settles) meaningful."""
    if not values.size:
        return math.nan
    if np.isfinite(values).all():
        return float(np.percentile(values, q))
    low = float(np.percentile(values, q, method="lower"))
    high = float(np.percentile(values, q, method="higher"))
    if low == high or math.isfinite(low) and math.isfinite(high):
        return float(np.percentile(values, q)) if math.isfinite(low + high) else low
    return high if math.isinf(high) and high > 0 else low


def summary_text(summary: pd.DataFrame) -> str:
    """A compact fixed-width summary: medians with the 5-95 % range of the attenuation."""
    if summary.empty:
        return "no runs"
    view = pd.DataFrame({
        "scenario": summary["scenario"], "controller": summary["controller"],
        "runs": summary["runs"], "failed": summary["failed"],
        "atten. dB (median)": summary["attenuation_db_median"].round(1),
        "atten. dB (5-95 %)": [f"{a:.1f} .. {b:.1f}" for a, b in
                               zip(summary["attenuation_db_p05"], summary["attenuation_db_p95"],
                                   strict=True)],
        "settling s": summary["settling_s_median"].round(3),
        "peak V": summary["peak_v_median"].round(0),
        "RMS V": summary["rms_v_median"].round(1)})
    return view.to_string(index=False)


# ---- plots and the report ----
_LABELS = {"attenuation_db": "attenuation [dB]", "settling_s": "settling time [s]",
           "peak_v": "peak actuator voltage [V]", "rms_v": "RMS actuator voltage [V]"}


def _plot_distributions(runs: pd.DataFrame, out: Path) -> list[Path]:
    plt = pyplot()

    ok = runs[runs["status"] == STATUS_OK]
    scenarios = list(dict.fromkeys(runs["scenario"]))
    controllers = [c for c in dict.fromkeys(runs["controller"]) if c != OPEN_LOOP]
    written = []
    for metric in METRICS:
        panels = [s for s in scenarios
                  if np.isfinite(ok[ok["scenario"] == s][metric].to_numpy(float)).any()]
        if not panels or not controllers:
            continue
        cols = min(4, len(panels))
        rows = math.ceil(len(panels) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols + 0.4, 2.7 * rows + 0.5),
                                 squeeze=False)
        _margins(fig, left=0.55, bottom=0.65, top=0.55, wspace=0.3, hspace=0.55)
        for ax, scenario in zip(axes.flat, panels, strict=False):
            data, names = [], []
            for c in controllers:
                values = ok[(ok["scenario"] == scenario) & (ok["controller"] == c)][metric]
                values = values.to_numpy(float)
                values = values[np.isfinite(values)]
                if values.size:
                    data.append(values)
                    names.append(c)
            if data:
                ax.boxplot(data, showfliers=True, widths=0.6)
                ax.set_xticks(range(1, len(names) + 1), names, rotation=30, fontsize=8)
            ax.set_title(scenario, fontsize=9)
            ax.grid(True, axis="y", alpha=0.3)
            ax.tick_params(axis="y", labelsize=8)
        for ax in list(axes.flat)[len(panels):]:
            ax.set_visible(False)
        fig.suptitle(f"{_LABELS[metric]} per controller and scenario", fontsize=10)
        path = out / f"box_{metric}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def _plot_against_parameters(runs: pd.DataFrame, out: Path, varied: Sequence[str]) -> list[Path]:
    plt = pyplot()

    ok = runs[runs["status"] == STATUS_OK]
    controllers = [c for c in dict.fromkeys(runs["controller"]) if c != OPEN_LOOP]
    scenarios = list(dict.fromkeys(runs["scenario"]))
    written = []
    for name in varied:
        if name not in ok or not np.isfinite(ok[name].to_numpy(float)).any() or not controllers:
            continue
        metrics = ["attenuation_db", "peak_v"]
        fig, axes = plt.subplots(len(metrics), len(scenarios),
                                 figsize=(3.0 * len(scenarios) + 1.2, 2.5 * len(metrics) + 0.5),
                                 squeeze=False, sharex=True)
        _margins(fig, left=0.9, bottom=0.6, top=0.55, wspace=0.35, hspace=0.25)
        for j, scenario in enumerate(scenarios):
            part = ok[ok["scenario"] == scenario]
            for i, metric in enumerate(metrics):
                ax = axes[i, j]
                for c in controllers:
                    sel = part[part["controller"] == c]
                    ax.plot(sel[name], sel[metric], "o", ms=3, alpha=0.75, label=c)
                if i == 0:
                    ax.set_title(scenario, fontsize=9)
                if j == 0:
                    ax.set_ylabel(_LABELS[metric], fontsize=8)
                if i == len(metrics) - 1:
                    ax.set_xlabel(name, fontsize=8)
                ax.grid(True, alpha=0.3)
                ax.tick_params(labelsize=7)
        axes[0, -1].legend(fontsize=7, loc="best")
        fig.suptitle(f"metrics against {name}", fontsize=10)
        path = out / f"vs_{_safe(name)}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def _margins(fig: Any, left: float, bottom: float, top: float, wspace: float,
             hspace: float) -> None:
    """Fixed margins in inches (a layout engine costs seconds on figures with many axes)."""
    width, height = fig.get_size_inches()
    fig.subplots_adjust(left=left / width, right=1 - 0.15 / width, bottom=bottom / height,
                        top=1 - top / height, wspace=wspace, hspace=hspace)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")


def write_report(runs: pd.DataFrame, out: Path | str, varied: Sequence[str],
                 title: str = "Controller study", definition: dict[str, Any] | None = None,
                 extra_tables: dict[str, pd.DataFrame] | None = None) -> Path:
    """Box plots per metric, metrics against each varied parameter, and ``report.html``: one
    self-contained page (images inlined) with the plots, the summary and the failures."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _write_parquet(runs, out)
    images = _plot_distributions(runs, out) + _plot_against_parameters(runs, out, varied)
    summary = summarize(runs)
    failures = runs[runs["status"] != STATUS_OK][["controller", "scenario", "sample", "error"]]
    parts = [f"<h1>{html.escape(title)}</h1>",
             f"<p>{len(runs)} runs, {int((runs['status'] != STATUS_OK).sum())} failed. Metrics: "
             "attenuation of the RMS modal amplitude against the open loop of the same "
             "scenario and sample (dB, negative is better), settling time to 5 % of the open "
             "loop's peak (free-decay scenarios), peak and RMS actuator voltage.</p>"]
    if definition:
        parts.append("<h2>Definition</h2><table>" + "".join(
            f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>"
            for k, v in definition.items()) + "</table>")
    for name, table in (extra_tables or {}).items():
        parts.append(f"<h2>{html.escape(name)}</h2>" + table.to_html(index=False,
                                                                      float_format=_fmt))
    parts.append("<h2>Summary (median, 5th and 95th percentile)</h2>"
                 + summary.to_html(index=False, float_format=_fmt))
    for image in images:
        encoded = base64.b64encode(image.read_bytes()).decode()
        parts.append(f'<h2>{html.escape(image.stem)}</h2><img alt="{html.escape(image.stem)}" '
                     f'src="data:image/png;base64,{encoded}">')
    parts.append("<h2>Failures</h2>" + (failures.to_html(index=False) if len(failures)
                                          else "<p>none</p>"))
    page = ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>" + html.escape(title)
            + "</title><style>body{font-family:sans-serif;margin:2em;max-width:1400px}"
            "table{border-collapse:collapse;font-size:12px;margin-bottom:1em}"
            "td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}"
            "img{max-width:100%}</style></head><body>" + "\n".join(parts) + "</body></html>")
    path = out / "report.html"
    path.write_text(page)
    return path


def _fmt(value: float) -> str:
    return f"{value:.4g}"


def _write_parquet(runs: pd.DataFrame, out: Path) -> Path | None:
    """``runs.parquet`` beside runs.csv when pyarrow is installed."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return None
    path = out / "runs.parquet"
    runs.to_parquet(path, index=False)
    return path


# ---- the scorecard ----
def scorecard(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per controller and scenario: runs, failures, median and 5th/95th percentiles."""
    return summarize(runs)


def score_spec(controller: str, samples: int = BATTERY_SAMPLES, seed: int = BATTERY_SEED,
               baselines: Sequence[str] | None = None, stop_time: float | None = None,
               step: float = 1e-4, sensor_noise: float = 0.0, delay: int = 0,
               fmu_dir: Path | str | None = None,
               scenarios: Sequence[str] | None = None, run_timeout: float | None = None,
               max_runs: int = MAX_RUNS) -> SweepSpec:
    """The study a scorecard runs: ``controller`` and the baselines (default: every built-in
    law) on ``scenarios`` (default: the battery) x the battery's plant variations."""
    from fmu_controller.registry import model_identifiers

    names = [controller, *(baselines if baselines is not None else model_identifiers())]
    return SweepSpec(controllers=list(dict.fromkeys(names)),
                     scenarios=list(scenarios) if scenarios is not None else battery_scenarios(),
                     vary=list(BATTERY_VARIATIONS), samples=samples, seed=seed,
                     stop_time=stop_time, step=step, sensor_noise=sensor_noise, delay=delay,
                     fmu_dir=fmu_dir, run_timeout=run_timeout, max_runs=max_runs)


def score(controller: str, out: Path | str, samples: int = BATTERY_SAMPLES,
          seed: int = BATTERY_SEED, baselines: Sequence[str] | None = None,
          stop_time: float | None = None, step: float = 1e-4, sensor_noise: float = 0.0,
          delay: int = 0, fmu_dir: Path | str | None = None, client: Any = None,
          workers: int | None = None, scheduler: str | None = None,
          progress: bool | None = None, scenarios: Sequence[str] | None = None,
          run_timeout: float | None = None,
          max_runs: int = MAX_RUNS) -> tuple[pd.DataFrame, SweepResult]:
    """The battery (or ``scenarios``) for ``controller`` (a law name or an FMU path) and the
    built-in baselines: writes ``OUT/runs.csv``, ``OUT/scorecard.csv`` and
    ``OUT/report.html``."""
    spec = score_spec(controller, samples, seed, baselines, stop_time, step, sensor_noise,
                      delay, fmu_dir, scenarios, run_timeout, max_runs)
    result = run_sweep(spec, out, client=client, workers=workers, scheduler=scheduler,
                       progress=progress, report=False)
    card = scorecard(result.runs)
    out = Path(out)
    card.to_csv(out / "scorecard.csv", index=False, float_format="%.6g")
    write_report(result.runs, out, spec.varied_names, title=f"Scorecard: {controller}",
                 definition=_definition(spec))
    return card, result



