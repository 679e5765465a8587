"""Tuning a built-in law's gains on a scenario (``cosim tune``): the same optimiser for every
law, at the same voltage budget; and a controller FMU from elsewhere, in the parameters it
declares (see "A controller FMU from elsewhere" below).

What is minimised: the attenuation (dB) of the RMS modal amplitude in the scenario's window, of
the pure closed loop (``fmu_controller.run_closed_loop``, identical to the co-simulation of the
FMUs: tested elsewhere), so an evaluation takes a fraction of a second. The budget:

* ``budget_peak_v`` (V): every evaluation runs with ``v_max`` at the budget, so no evaluation
  ever asks the patches for more (equal peak effort by construction; the tuned gains carry it);
* ``budget_rms_v`` (V): the RMS voltage over the run must stay within it (a penalty);
* ``plate_modes``: the loop must be stable against a truth plate of that many modes (the
  linear analysis, ``cosim.frf.LinearLoop``) before it is simulated.

The optimiser is scipy's differential evolution: it needs no gradients (the metric of a run is
not smooth in the gains), handles bounds and integer gains, takes an evaluation map (so a
generation runs on dask workers in parallel), and with a seed its sequence of candidates is
deterministic. That makes resuming exact: every evaluation is appended to ``evaluations.csv``
as it finishes, and a second call with the same definition replays the search, reading the
evaluations it already has instead of running them. Optuna was the alternative (its TPE sampler
and storage resume as well); it would add a database layer and a dependency tree for what
scipy does here.

Gains are searched in unit coordinates: log-uniform between bounds a decade or more apart, and
linear otherwise. A gain's range is given (``G_v=30:3e4``) or defaults to a decade either side
of its default, within its declared bounds.

A controller FMU from elsewhere (``law`` a path to a ``.fmu``) is tuned in its Real or Integer
parameters (fixed or tunable), their ranges within the ``min`` and ``max`` it declares and
around its ``start``. An evaluation co-simulates it with the plate FMU (``fmu_dir``'s
Plate.fmu, the project's by default) on the scenario; the metric and the open loop are the
built-in laws'. Such an FMU has no ``v_max`` the budget could set (or, if it declares one, no
promise what it does), so the peak budget is enforced on the patches: a drive whose rails are
at +-budget (``budget_rails``, the amplifier model's field limits) clips what the FMU commands,
and the peak reported is what the patches got. It has no linear model either, so
``plate_modes`` is refused for it.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np

from fmu_controller import run_closed_loop
from fmu_controller.registry import law_named
from fmu_plate import PlateModel
from fmu_plate.model import AmplitudeBlowUp
from fmu_runtime.parameters import declared

from .locate import MAX_TRUTH_MODES
from .metrics import attenuation_db, rms, window_mask
from .scenarios import SCENARIOS
from .system import ConfigurationError

PENALTY = 1e3  # dB added to an unstable or diverging evaluation (worse than any attenuation)
RMS_PENALTY = 100.0  # dB per unit of relative excess over the RMS budget, plus 10 dB
EVALUATIONS = "evaluations.csv"
TUNED = "tuned.json"
DEFINITION = "tune.json"
PARAMS_FORMAT = "smartplate-params/1"


@dataclass(frozen=True)
class GainRange:
    """A gain to tune and its search range (``NAME`` or ``NAME=LOW:HIGH``)."""

    name: str
    low: float
    high: float
    integer: bool = False

    @property
    def logarithmic(self) -> bool:
        return self.low > 0 and self.high / self.low >= 10

    def value(self, u: float) -> float | int:
        """The gain at the unit coordinate u in [0, 1]."""
        u = min(max(float(u), 0.0), 1.0)
        if self.logarithmic:
            x = self.low * (self.high / self.low) ** u
        else:
            x = self.low + (self.high - self.low) * u
        return int(round(x)) if self.integer else float(x)

    def unit(self, value: float) -> float:
        """The unit coordinate of a gain value (clipped into the range)."""
        value = min(max(float(value), self.low), self.high)
        if self.logarithmic:
            return math.log(value / self.low) / math.log(self.high / self.low)
        return (value - self.low) / (self.high - self.low)


@dataclass(frozen=True)
class _Tunable:
    """What a gain's range is checked against: its kind, default and bounds."""

    kind: str
    default: float
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    option: bool = False  # a choice among options, not a number to tune
    bounds: str = ""  # the allowed values in words (a law's own text)

    def allowed(self) -> str:
        parts = [f"{op} {bound:g}" for op, bound in ((">=", self.ge), (">", self.gt),
                                                     ("<=", self.le), ("<", self.lt))
                 if bound is not None]
        return self.bounds or " and ".join(parts) or "any value"


def _law_tunables(law: str) -> dict[str, _Tunable]:
    defaults = law_named(law).gains_type()
    return {p.name: _Tunable(p.kind, float(getattr(defaults, p.name))
                             if p.kind in ("Real", "Integer") and not p.items else math.nan,
                             p.ge, p.gt, p.le, p.lt,
                             option=p.kind not in ("Real", "Integer") or bool(p.items),
                             bounds=p.allowed())
            for p in declared(law_named(law).gains_type)}


def _fmu_tunables(path: str) -> dict[str, _Tunable]:
    def number(text: Any) -> float | None:  # noqa: ANN401
        try:
            return float(text) if text is not None else None
        except ValueError:
            return None

    out = {}
    for name, v in fmu_parameters(path).items():
        start = number(v.start)
        out[name] = _Tunable(v.type, start if start is not None else math.nan,
                             ge=number(v.min), le=number(v.max))
    return out


def gain_ranges(law: str, texts: Sequence[str]) -> list[GainRange]:
    """The ranges of ``texts`` (``NAME`` or ``NAME=LOW:HIGH``) for a built-in law's gains,
    checked against the gains' declared bounds, or for an FMU's parameters (``law`` its path),
    within the min and max it declares.
    """
    declarations = _fmu_tunables(law) if is_fmu(law) else _law_tunables(law)
    ranges = []
    for text in texts:
        name, _, spread = (part.strip() for part in text.partition("="))
        if name not in declarations:
            raise ConfigurationError(f"--gains {text!r}: {law} has no gain {name!r}; its gains "
                                     f"are {sorted(declarations)}")
        p = declarations[name]
        if p.option:
            raise ConfigurationError(f"--gains {text!r}: {name} is an option, not a number to "
                                     "tune")
        if spread:
            try:
                low, high = (float(s) for s in spread.split(":"))
            except ValueError:
                raise ConfigurationError(f"--gains {text!r}: the range must be LOW:HIGH") \
                    from None
        else:
            default = p.default
            if not default > 0:
                what = (f"{name}'s default is {default:g}" if math.isfinite(default)
                        else f"{name} has no start value")
                raise ConfigurationError(f"--gains {text!r}: {what}; give its range, "
                                         f"{name}=LOW:HIGH")
            low, high = default / 10, default * 10
            # within the declared bounds (an open bound a thousandth of the range inside it)
            if p.ge is not None:
                low = max(low, p.ge)
            if p.gt is not None and low <= p.gt:
                low = p.gt + 1e-3 * (high - p.gt)
            if p.le is not None:
                high = min(high, p.le)
            if p.lt is not None and high >= p.lt:
                high = p.lt - 1e-3 * (p.lt - low)
        inside = ((p.ge is None or low >= p.ge) and (p.gt is None or low > p.gt)
                  and (p.le is None or high <= p.le) and (p.lt is None or high < p.lt))
        if not (math.isfinite(low) and math.isfinite(high) and low < high and inside):
            raise ConfigurationError(f"--gains {text!r}: the range must be finite, LOW < HIGH "
                                     f"and within {name}'s bounds ({p.allowed()})")
        ranges.append(GainRange(name, low, high, integer=p.kind == "Integer"))
    if not ranges:
        raise ConfigurationError("--gains: name at least one gain to tune")
    if len({r.name for r in ranges}) != len(ranges):
        raise ConfigurationError("--gains: a gain is named twice")
    return ranges


@dataclass
class TuneSpec:
    """Everything that defines a tuning (the options of ``cosim tune``)."""

    law: str
    gains: Sequence[str | GainRange]
    scenario: str = "sine"
    fixed: dict[str, float] = field(default_factory=dict)  # gains held (not tuned)
    start: dict[str, float] = field(default_factory=dict)  # a starting point to include
    budget_peak_v: float = 0.0  # V; 0: none
    budget_rms_v: float = 0.0  # V; 0: none
    plate_modes: int | None = None  # the truth plate the loop must be stable against
    period_error: float = 0.0  # the load's, unknown to the law
    generations: int = 8
    population: int = 8  # candidates per gain per generation
    seed: int = 0
    step: float = 1e-4
    fmu_dir: str | None = None  # the plate FMU's folder, for a controller FMU (None: fmus/)

    def __post_init__(self) -> None:
        if is_fmu(self.law):
            path = Path(self.law).resolve()
            if not path.is_file():
                raise ConfigurationError(f"--controller {self.law}: no such FMU")
            self.law = str(path)
            from .locate import ensure_fmus

            ensure_fmus(self.plate_fmu.parent, quiet=True)  # here, not in an evaluation
            names = set(fmu_parameters(path))
        else:
            self.law = law_named(self.law).name
            names = {p.name for p in declared(law_named(self.law).gains_type)}
        texts = [g for g in self.gains if isinstance(g, str)]
        given = [g for g in self.gains if isinstance(g, GainRange)]
        self.gains = given + (gain_ranges(self.law, texts) if texts else [])
        if self.scenario not in SCENARIOS:
            raise ConfigurationError(f"--scenario {self.scenario!r}: choose from "
                                     f"{sorted(SCENARIOS)}")
        tuned = {g.name for g in self.ranges}
        for label, values in (("--set", self.fixed), ("--start", self.start)):
            unknown = sorted(set(values) - names)
            if unknown:
                raise ConfigurationError(f"{label}: {self.law} has no gain(s) {unknown}")
        if set(self.fixed) & tuned:
            raise ConfigurationError(f"--set fixes {sorted(set(self.fixed) & tuned)}, which "
                                     "--gains tunes")
        if set(self.start) - tuned:
            raise ConfigurationError(f"--start gives {sorted(set(self.start) - tuned)}, which "
                                     "--gains does not tune")
        for label, value in (("--budget-peak-v", self.budget_peak_v),
                             ("--budget-rms-v", self.budget_rms_v)):
            if not (math.isfinite(value) and value >= 0):
                raise ConfigurationError(f"{label} must be >= 0 V (got {value})")
        if self.budget_peak_v and "v_max" in {*self.fixed, *tuned}:
            raise ConfigurationError("--budget-peak-v sets v_max; do not set or tune it too")
        if self.plate_modes is not None and self.is_fmu:
            raise ConfigurationError("--plate-modes: the stability check needs the law's linear "
                                     "model, which a controller FMU from elsewhere does not give")
        if self.plate_modes is not None and not 1 <= self.plate_modes <= MAX_TRUTH_MODES:
            raise ConfigurationError(f"--plate-modes must be in [1, {MAX_TRUTH_MODES}] (got "
                                     f"{self.plate_modes})")
        if self.generations < 1 or self.population < 2:
            raise ConfigurationError("--generations must be >= 1 and --population >= 2")
        try:
            SCENARIOS[self.scenario].mismatched(self.period_error or None)
            if not self.is_fmu:  # the held gains (and the budget's v_max) within their bounds
                law_named(self.law).gains_type(**self.controller_gains({})).validate()
        except (TypeError, ValueError) as exc:
            raise ConfigurationError(str(exc)) from None

    @property
    def is_fmu(self) -> bool:
        """Whether the controller is an FMU (from elsewhere), not a built-in law."""
        return is_fmu(self.law)

    @property
    def plate_fmu(self) -> Path:
        """The plate FMU an FMU controller is co-simulated with."""
        from .build import DEFAULT_FMUS

        folder = Path(self.fmu_dir) if self.fmu_dir is not None else DEFAULT_FMUS
        return folder / "Plate.fmu"

    @property
    def ranges(self) -> list[GainRange]:
        return [g for g in self.gains if isinstance(g, GainRange)]

    def controller_gains(self, tuned: dict[str, float]) -> dict[str, float]:
        """The law's gains of one evaluation: held, tuned, and v_max at the peak budget (a
        built-in law's; an FMU's budget is its drive's rails).
        """
        limit = {"v_max": self.budget_peak_v} if self.budget_peak_v and not self.is_fmu else {}
        return {**self.fixed, **tuned, **limit}

    def definition(self) -> dict[str, Any]:
        """What the results depend on (a resumed tuning must have the same): for an FMU its
        content too.
        """
        out = dataclasses.asdict(self)
        out["gains"] = [dataclasses.asdict(g) for g in self.ranges]
        if self.is_fmu:
            out[FMU_DIGEST] = hashlib.sha256(Path(self.law).read_bytes()).hexdigest()
        return out


FMU_DIGEST = "controller_sha256"  # a definition's record of the FMU's content


def is_fmu(name: str) -> bool:
    """Whether a controller name is an FMU's path (else a built-in law's name)."""
    return str(name).lower().endswith(".fmu")


def fmu_parameters(path: Path | str) -> dict[str, Any]:
    """An FMU's Real and Integer parameters (fixed or tunable) by name: what can be tuned."""
    from .fmi import model_description

    try:
        variables = model_description(path).modelVariables
    except Exception as exc:  # noqa: BLE001 - any unreadable file: say which and why
        raise ConfigurationError(f"--controller {path}: not a readable FMU ({exc})") from None
    return {v.name: v for v in variables if v.causality == "parameter"
            and v.variability in ("fixed", "tunable") and v.type in ("Real", "Integer")}


def budget_rails(plate_fmu: Path, budget_peak_v: float) -> Any:  # noqa: ANN401
    """The drive that holds the patches within +-``budget_peak_v`` (an ``Amplifier`` of field
    limits +-budget / patch_h, instantaneous otherwise), or None without a budget.
    """
    if not budget_peak_v:
        return None
    from .actuation import Amplifier
    from .fmi import model_description

    thickness = next((float(v.start) for v in model_description(plate_fmu).modelVariables
                      if v.name == "patch_h" and v.start is not None), None)
    if thickness is None:
        raise ConfigurationError(f"{plate_fmu} declares no patch thickness patch_h: the peak "
                                 "budget of a controller FMU is set as a field limit")
    return Amplifier().within(budget_peak_v, thickness)


@lru_cache(maxsize=16)
def _open_loop(scenario_name: str, period_error: float, step: float) -> tuple[np.ndarray, float]:
    """(the metric window's mask, the open loop's RMS in it): the same for every evaluation of
    a tuning, so computed once per process.
    """
    scenario = SCENARIOS[scenario_name].mismatched(period_error or None)
    run = run_closed_loop(PlateModel(scenario.plate_params()), None, scenario.stop_time, step,
                          scenario.f_ext())
    mask = window_mask(run.t, scenario.window_start)
    return mask, rms(run.q[mask])


def evaluate(spec: TuneSpec, tuned: dict[str, float]) -> dict[str, Any]:
    """One evaluation: the law with these gains on the scenario (a row of evaluations.csv)."""
    scenario = SCENARIOS[spec.scenario].mismatched(spec.period_error or None)
    row: dict[str, Any] = {**tuned, "attenuation_db": math.nan, "peak_v": math.nan,
                           "rms_v": math.nan, "status": "ok"}
    gains = spec.controller_gains(tuned)
    if spec.is_fmu:
        return _evaluate_fmu(spec, gains, row)
    params = scenario.plate_params()
    try:
        controller = scenario.controller(spec.law, **gains)
    except ValueError as exc:
        return {**row, "status": f"refused: {exc}", "objective": PENALTY}
    if spec.plate_modes is not None:
        from .frf import LinearLoop  # (the analysis is needed only here)

        truth = scenario.nominal_params().with_(n_modes=spec.plate_modes)
        if not LinearLoop(truth, controller, spec.step).stable:
            return {**row, "status": f"unstable against {spec.plate_modes} modes",
                    "objective": 2 * PENALTY}
    force = scenario.f_ext()
    mask, reference = _open_loop(spec.scenario, spec.period_error, spec.step)
    try:
        with np.errstate(over="raise", invalid="raise"):
            run = run_closed_loop(PlateModel(params), controller, scenario.stop_time, spec.step,
                                  force)
    except (AmplitudeBlowUp, FloatingPointError) as exc:
        return {**row, "status": f"diverged: {str(exc).splitlines()[0][:120]}",
                "objective": PENALTY}
    db = attenuation_db(rms(run.q[mask]), reference)
    row.update(attenuation_db=db, peak_v=float(np.abs(run.v_act).max()),
               rms_v=rms(run.v_act))
    return _scored(spec, row)


def _scored(spec: TuneSpec, row: dict[str, Any]) -> dict[str, Any]:
    """``row`` with its objective: the attenuation, and the RMS budget's penalty."""
    objective = row["attenuation_db"]
    if spec.budget_rms_v and row["rms_v"] > spec.budget_rms_v:
        row["status"] = "over the RMS budget"
        objective += 10.0 + RMS_PENALTY * (row["rms_v"] / spec.budget_rms_v - 1.0)
    row["objective"] = objective
    return row


def _evaluate_fmu(spec: TuneSpec, gains: dict[str, float],
                  row: dict[str, Any]) -> dict[str, Any]:
    """``evaluate`` for a controller FMU: its co-simulation with the plate FMU, the patches
    held within the peak budget by the drive's rails (the module docstring).
    """
    from .actuation import AMPLIFIER
    from .master import CoSimulation, CoSimulationError
    from .results import divergence, run_metrics
    from .system import CTRL, PLATE

    scenario = SCENARIOS[spec.scenario].mismatched(spec.period_error or None)
    plate = spec.plate_fmu
    rails = budget_rails(plate, spec.budget_peak_v)
    assignments = [*scenario.assignments(None),
                   *(f"{CTRL}.{name}={value!r}" for name, value in gains.items())]
    try:
        sim = CoSimulation(plate, Path(spec.law), assignments, f_ext=scenario.f_ext(),
                           leave_unconnected=["f_ext"], amplifier=rails)
        results = sim.run(scenario.stop_time, spec.step, progress=False)
    except CoSimulationError as exc:
        diverged = divergence(exc.results) if exc.results is not None else None
        status = "diverged" if diverged is not None else "refused"
        return {**row, "status": f"{status}: {str(exc).splitlines()[0][:120]}",
                "objective": PENALTY}
    if run_metrics(results, None, scenario).get("diverged"):
        return {**row, "status": "diverged", "objective": PENALTY}
    mask, reference = _open_loop(spec.scenario, spec.period_error, spec.step)
    q = results.matrix(PLATE, "q")
    if len(q) != len(mask) or not np.isfinite(q).all():
        return {**row, "status": "diverged: no finite amplitudes", "objective": PENALTY}
    # what the patches got: the rails' output where there are rails, else the commands
    v = results.matrix(AMPLIFIER if rails is not None else CTRL, "v_act")
    row.update(attenuation_db=attenuation_db(rms(q[mask]), reference),
               peak_v=float(np.abs(v).max()), rms_v=rms(v))
    return _scored(spec, row)


def _evaluate_point(spec_definition: dict[str, Any], tuned: dict[str, float]) -> dict[str, Any]:
    """``evaluate`` on a dask worker (the spec travels as its definition)."""
    definition = dict(spec_definition)
    definition.pop(FMU_DIGEST, None)
    definition["gains"] = [GainRange(**g) for g in definition["gains"]]
    return evaluate(TuneSpec(**definition), tuned)


@dataclass
class TuneResult:
    """The best evaluation, every evaluation, and how many were computed this time."""

    spec: TuneSpec
    best: dict[str, Any]
    evaluations: list[dict[str, Any]]
    computed: int
    out: Path

    @property
    def tuned_gains(self) -> dict[str, float]:
        return {g.name: self.best[g.name] for g in self.spec.ranges}


def _key(spec: TuneSpec, tuned: dict[str, float]) -> str:
    return json.dumps([tuned[g.name] for g in spec.ranges])


class _Evaluations:
    """evaluations.csv: read on start, a row appended (and flushed) as each one finishes."""

    def __init__(self, spec: TuneSpec, out: Path) -> None:
        self.spec, self.path = spec, out / EVALUATIONS
        self.columns = [*(g.name for g in spec.ranges), "attenuation_db", "peak_v", "rms_v",
                        "objective", "status"]
        self.rows: list[dict[str, Any]] = []
        self.known: dict[str, dict[str, Any]] = {}
        if self.path.exists():
            with self.path.open(newline="") as handle:
                for raw in csv.DictReader(handle):
                    if None in raw or any(raw.get(c) is None for c in self.columns):
                        continue  # a line cut by a crash
                    row = {c: (raw[c] if c == "status" else float(raw[c]))
                           for c in self.columns}
                    for g in spec.ranges:
                        row[g.name] = int(row[g.name]) if g.integer else row[g.name]
                    self.known[_key(spec, row)] = row
        else:
            with self.path.open("w", newline="") as handle:
                csv.writer(handle).writerow(self.columns)

    def record(self, row: dict[str, Any]) -> None:
        with self.path.open("a", newline="") as handle:
            csv.writer(handle).writerow([row[c] for c in self.columns])
            handle.flush()
            os.fsync(handle.fileno())
        self.known[_key(self.spec, row)] = row


Mapper = Callable[[list[dict[str, float]]], list[dict[str, Any]]]


def tune(spec: TuneSpec, out: Path | str, workers: int | None = None,
         scheduler: str | None = None, client: Any = None) -> TuneResult:  # noqa: ANN401
    """Tune ``spec``'s gains, writing evaluations.csv, tuned.json (a parameter file) and
    convergence.png to ``out``; evaluations run on dask (``client``, a ``scheduler``, or a
    local cluster of ``workers``), or here when ``workers == 0``.
    """
    from scipy.optimize import differential_evolution

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    definition = spec.definition()
    stored = out / DEFINITION
    if stored.exists() and json.loads(stored.read_text()) != json.loads(json.dumps(definition)):
        raise ConfigurationError(f"{out} holds a tuning of another definition ({stored}); "
                                 "give a new --out to start one")
    stored.write_text(json.dumps(definition, indent=2))
    table = _Evaluations(spec, out)
    computed = 0
    ranges = spec.ranges

    def candidates(units: np.ndarray) -> list[dict[str, float]]:
        return [{g.name: g.value(u) for g, u in zip(ranges, point, strict=True)}
                for point in np.atleast_2d(units)]

    def run_all(points: list[dict[str, float]], mapper: Mapper) -> list[dict[str, Any]]:
        nonlocal computed
        todo = [p for p in dict.fromkeys(_key(spec, p) for p in points)
                if p not in table.known]
        fresh = [json.loads(k) for k in todo]
        if fresh:
            rows = mapper([dict(zip([g.name for g in ranges], values, strict=True))
                           for values in fresh])
            computed += len(rows)
        return [table.known[_key(spec, p)] for p in points]

    def search(mapper: Mapper) -> None:
        def vectorized(units: np.ndarray) -> np.ndarray:
            # differential_evolution hands a generation as columns (vectorized=True)
            rows = run_all(candidates(units.T), mapper)
            table.rows.extend(rows)
            return np.array([r["objective"] for r in rows])

        x0 = np.array([g.unit(spec.start[g.name]) for g in ranges]) if spec.start else None
        differential_evolution(vectorized, [(0.0, 1.0)] * len(ranges), seed=spec.seed,
                               maxiter=spec.generations, popsize=spec.population,
                               polish=False, init="latinhypercube", x0=x0, vectorized=True,
                               updating="deferred", tol=1e-3)

    if workers == 0 and client is None and scheduler is None:
        def local(points: list[dict[str, float]]) -> list[dict[str, Any]]:
            rows = []
            for point in points:
                row = evaluate(spec, point)
                table.record(row)
                rows.append(row)
            return rows
        search(local)
    else:
        from .study.client import connect

        def on_cluster(dask_client: Any) -> Mapper:  # noqa: ANN401
            from distributed import as_completed

            def mapper(points: list[dict[str, float]]) -> list[dict[str, Any]]:
                futures = [dask_client.submit(_evaluate_point, definition, p, pure=False)
                           for p in points]
                for future in as_completed(futures):
                    table.record(future.result())
                return [f.result() for f in futures]
            return mapper

        if client is not None:
            search(on_cluster(client))
        else:
            with connect(workers, scheduler) as dask_client:
                search(on_cluster(dask_client))
    feasible = [r for r in table.rows if r["status"] == "ok"]
    if not feasible:
        raise ConfigurationError("no evaluation was feasible (stable, within the budget): "
                                 "widen the ranges or the budget")
    best = min(feasible, key=lambda r: r["objective"])
    result = TuneResult(spec, best, table.rows, computed, out)
    write_params(out / TUNED, spec, best)
    plot_convergence(out / "convergence.png", spec, table.rows)
    return result


def write_params(path: Path, spec: TuneSpec, best: dict[str, Any]) -> None:
    """The tuned gains as a parameter file that run, compare and export take (--params)."""
    gains = spec.controller_gains({g.name: best[g.name] for g in spec.ranges})
    record = {"format": PARAMS_FORMAT, "law": spec.law, "gains": gains,
              "tuned_on": {"scenario": spec.scenario, "period_error": spec.period_error,
                           "budget_peak_v": spec.budget_peak_v,
                           "budget_rms_v": spec.budget_rms_v, "plate_modes": spec.plate_modes,
                           "step": spec.step},
              "result": {k: best[k] for k in ("attenuation_db", "peak_v", "rms_v")}}
    path.write_text(json.dumps(record, indent=2))


def read_params(path: Path | str) -> tuple[str, dict[str, Any]]:
    """(law, gains) of a parameter file written by ``cosim tune``."""
    path = Path(path)
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ConfigurationError(f"--params {path}: not a readable parameter file ({exc})") \
            from None
    if not isinstance(record, dict) or record.get("format") != PARAMS_FORMAT:
        raise ConfigurationError(f"--params {path}: not a parameter file of cosim tune "
                                 f"(format {PARAMS_FORMAT!r})")
    if is_fmu(str(record.get("law", ""))):
        gains = " ".join(f"--set ctrl.{k}={v!r}" for k, v in (record.get("gains") or {}).items())
        raise ConfigurationError(f"--params {path}: a tuning of the controller FMU "
                                 f"{record['law']}; give its gains as settings instead: {gains}")
    law = law_named(str(record.get("law", ""))).name
    gains = record.get("gains")
    names = {p.name for p in declared(law_named(law).gains_type)}
    if not isinstance(gains, dict) or set(gains) - names:
        raise ConfigurationError(f"--params {path}: gains must be a table of {law}'s gains")
    return law, gains


def plot_convergence(path: Path, spec: TuneSpec, rows: list[dict[str, Any]]) -> None:
    """Best feasible attenuation so far against the evaluation count, and every evaluation."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    values = np.array([r["attenuation_db"] if r["status"] == "ok" else np.nan for r in rows])
    best = np.fmin.accumulate(np.where(np.isnan(values), np.inf, values))
    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    index = np.arange(1, len(rows) + 1)
    ax.plot(index, values, ".", color="0.6", label="evaluation (feasible)")
    ax.step(index, np.where(np.isinf(best), np.nan, best), where="post", label="best so far")
    budget = f", peak {spec.budget_peak_v:g} V" if spec.budget_peak_v else ""
    ax.set(xlabel="evaluation", ylabel="attenuation [dB]",
           title=f"{spec.law} on {spec.scenario}: {', '.join(g.name for g in spec.ranges)}"
                 f"{budget}")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


BUDGET_USE_FLAG = 0.9  # a law whose tuned peak stays below this share of the budget is flagged


def tune_to_budget(laws: Sequence[str], scenarios: Sequence[str], out: Path | str,
                   budget_peak_v: float, budget_rms_v: float = 0.0, client: Any = None,  # noqa: ANN401
                   generations: int = 4, population: int = 4, seed: int = 0,
                   step: float = 1e-4) -> tuple[dict[str, dict[str, dict[str, float]]],
                                                list[dict[str, Any]]]:
    """Every built-in law of ``laws`` tuned in its ``tuning`` gains on every scenario at the
    budget (``OUT/tuning/LAW-SCENARIO/``, each resumable); returns (scenario -> law -> gains,
    v_max included, for ``SweepSpec.law_gains``; a row per scenario and law: the tuned
    attenuation, peak and RMS voltage, the share of the budget the peak uses, and whether it
    is flagged as unable to use it). A law without tuning gains runs at v_max = the budget.
    """
    out = Path(out)
    gains: dict[str, dict[str, dict[str, float]]] = {}
    rows: list[dict[str, Any]] = []
    for scenario in scenarios:
        for law in laws:
            cls = law_named(law)
            spec_gains = list(cls.tuning)
            if not spec_gains:
                fixed = {"v_max": budget_peak_v} if budget_peak_v else {}
                gains.setdefault(scenario, {})[cls.name] = fixed
                rows.append({"scenario": scenario, "controller": cls.name, "tuned_gains": "",
                             "tuned_db": math.nan, "tuned_peak_v": math.nan,
                             "tuned_rms_v": math.nan, "budget_use": math.nan,
                             "budget_flag": "not tuned"})
                continue
            spec = TuneSpec(cls.name, spec_gains, scenario=scenario,
                            budget_peak_v=budget_peak_v, budget_rms_v=budget_rms_v,
                            generations=generations, population=population, seed=seed,
                            step=step)
            result = tune(spec, out / "tuning" / f"{cls.name}-{scenario}", client=client,
                          workers=None if client is not None else 0)
            gains.setdefault(scenario, {})[cls.name] = spec.controller_gains(result.tuned_gains)
            rows.append(_budget_row(scenario, cls.name, result, budget_peak_v))
    return gains, rows


def tune_outside_to_budget(label: str, path: Path | str, gains: Sequence[str],
                           scenarios: Sequence[str], out: Path | str, budget_peak_v: float,
                           budget_rms_v: float = 0.0, client: Any = None,  # noqa: ANN401
                           generations: int = 4, population: int = 4, seed: int = 0,
                           step: float = 1e-4, fmu_dir: Path | str | None = None
                           ) -> tuple[dict[str, dict[str, float]], list[dict[str, Any]]]:
    """A controller FMU from elsewhere (``label``, ``path``) tuned in its parameters ``gains``
    (``NAME`` or ``NAME=LOW:HIGH``) on every scenario at the budget, as ``tune_to_budget``
    tunes the built-in laws (``OUT/tuning/LABEL-SCENARIO/``): returns (scenario -> its
    gains; a row per scenario). Without ``gains`` it is scored at its own settings, and its
    rows say so.
    """
    out = Path(out)
    tuned: dict[str, dict[str, float]] = {}
    rows: list[dict[str, Any]] = []
    for scenario in scenarios:
        if not gains:
            rows.append({"scenario": scenario, "controller": label, "tuned_gains": "",
                         "tuned_db": math.nan, "tuned_peak_v": math.nan,
                         "tuned_rms_v": math.nan, "budget_use": math.nan,
                         "budget_flag": "not tuned (name its gains: --controller-gains)"})
            continue
        spec = TuneSpec(str(path), list(gains), scenario=scenario, budget_peak_v=budget_peak_v,
                        budget_rms_v=budget_rms_v, generations=generations,
                        population=population, seed=seed, step=step,
                        fmu_dir=None if fmu_dir is None else str(fmu_dir))
        result = tune(spec, out / "tuning" / f"{label}-{scenario}", client=client,
                      workers=None if client is not None else 0)
        tuned[scenario] = spec.controller_gains(result.tuned_gains)
        rows.append(_budget_row(scenario, label, result, budget_peak_v))
    return tuned, rows


def _budget_row(scenario: str, controller: str, result: TuneResult,
                budget_peak_v: float) -> dict[str, Any]:
    """The scorecard's budget columns of a tuning: its result, and the share of the peak
    budget it uses (flagged below ``BUDGET_USE_FLAG``).
    """
    best = result.best
    use = best["peak_v"] / budget_peak_v if budget_peak_v else math.nan
    flag = ""
    if budget_peak_v and use < BUDGET_USE_FLAG:
        flag = f"uses {100 * use:.0f} % of the peak budget at its best"
    return {"scenario": scenario, "controller": controller,
            "tuned_gains": json.dumps(result.tuned_gains), "tuned_db": best["attenuation_db"],
            "tuned_peak_v": best["peak_v"], "tuned_rms_v": best["rms_v"], "budget_use": use,
            "budget_flag": flag}
