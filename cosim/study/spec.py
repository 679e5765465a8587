"""What a study is: its specification (``SweepSpec``: controllers, scenarios, fixed and varied
parameters, samples), the plan of runs it expands to (``plan``: one ``RunSpec`` each, keyed by
a hash of everything that defines it) and the scorecard's battery (``score_spec``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fmu_controller.registry import model_identifiers

from ..actuation import Amplifier
from ..build import DEFAULT_FMUS
from ..fmi import model_description
from ..locate import (
    MAX_TRUTH_MODES,
    OPEN_LOOP,
    checked_names,
    ensure_fmus,
    run_labels,
    truth_plate,
)
from ..scenarios import SCENARIOS
from ..sensing import SensorPath
from ..system import (
    CTRL,
    GAUSS_SEIDEL,
    PLATE,
    Assignment,
    ConfigurationError,
    check_ordering,
    declared_modes,
    registered_law,
    resolve_assignments,
    variable_kinds,
)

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


@dataclass(frozen=True)
class Condition:
    """One row of the robustness battery: what the truth adds to the controllers' design
    model. Every run of the study runs once per condition: against a truth plate of
    ``plate_modes`` modes (None: the FMUs' plate), with ``plate_settings`` after the study's
    own (``plate.NAME=VALUE``), ``sensor_noise`` (V RMS) on the controllers' inputs, the
    ``amplifier`` between their commands and the patches, and the load's ``period_error``
    (sine and periodic; the laws keep the scenario's period).
    """

    name: str
    plate_modes: int | None = None
    plate_settings: tuple[str, ...] = ()
    sensor_noise: float = 0.0
    amplifier: Amplifier | None = None
    period_error: float = 0.0

    def describe(self) -> str:
        """The row in words: 'NAME (what it departs from the design model by)'."""
        parts = [f"a truth plate of {self.plate_modes} modes" if self.plate_modes else "",
                 ", ".join(self.plate_settings),
                 f"{self.sensor_noise * 1e3:g} mV RMS sensor noise" if self.sensor_noise
                 else ""]
        if self.amplifier is not None:
            a = self.amplifier
            parts.append(f"an amplifier of {a.bandwidth:g} Hz, {a.current_limit * 1e3:g} mA, "
                         f"fields {a.field_min:g} to {a.field_max:g} V/m")
        if self.period_error:
            parts.append(f"the load's period {100 * self.period_error:+g} % off what the laws "
                         "are told (sine and periodic)")
        return f"{self.name} ({'; '.join(p for p in parts if p) or 'as designed'})"


REAL_AMPLIFIER = Amplifier(bandwidth=2e3, current_limit=0.05, field_max=2e6, field_min=-0.35e6)
"""A lab amplifier for PZT patches: 2 kHz, 50 mA per channel, and PZT's field limits (2 MV/m
along the poling, depolarisation from -0.35 MV/m against it)."""
ROBUSTNESS_BATTERY = (
    Condition("design model"),
    Condition("12 modes", plate_modes=12),
    Condition("24 modes", plate_modes=24),
    Condition("laminate patches", plate_settings=("plate.patch_model=1",)),
    Condition("amplifier", amplifier=REAL_AMPLIFIER),
    Condition("1 mV noise", sensor_noise=1e-3),
    Condition("10 mV noise", sensor_noise=1e-2),
    Condition("period +1 %", period_error=0.01),
    Condition("period +2 %", period_error=0.02),
)
"""The rows of ``cosim score --robustness``: the design model, then one departure from it each
(the plant uncertainty of ``BATTERY_VARIATIONS`` applies in every row)."""


def battery_scenarios() -> list[str]:
    """The battery's scenarios that exist in this version (``periodic`` is optional)."""
    return [name for name in BATTERY_SCENARIOS if name in SCENARIOS]


# ---- the study definition ----
@dataclass(frozen=True)
class Variation:
    """``NAME=SPREAD``: ``plate.E=10%`` (uniform within +-10 % of the nominal value) or
    ``plate.zeta[1]=0.002:0.02`` (uniform in an absolute range).
    """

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
    on any cluster.
    """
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
    entries are kept whole (a path may hold a comma).
    """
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
    # The truth plates: every run once per mode count (the N lowest modes), whatever the
    # controllers' design model; None: FMU_DIR/Plate.fmu only.
    plate_modes: Sequence[int] | None = None
    # The robustness battery's rows (``Condition``): every run once per row; exclusive of
    # plate_modes and sensor_noise, which a row sets itself.
    conditions: Sequence[Condition] | None = None
    # Gains per scenario and built-in law (scenario -> law -> gain -> value), set on that
    # law's controller in that scenario's runs after everything else (a scorecard at a voltage
    # budget: each law tuned to it, per scenario).
    law_gains: Mapping[str, Mapping[str, Mapping[str, float]]] | None = None
    # Peak-voltage rails (V) per controller label: that controller's runs drive the patches
    # through rails at +-V (a budget for a controller FMU from elsewhere, which has no v_max
    # the budget could set; with a row's amplifier, the tighter limits of both).
    voltage_rails: Mapping[str, float] | None = None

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
        if self.plate_modes is not None:
            counts = list(self.plate_modes)
            if not counts or len(set(counts)) != len(counts) or not all(
                    isinstance(m, int) and not isinstance(m, bool) and 1 <= m <= MAX_TRUTH_MODES
                    for m in counts):
                raise ConfigurationError(f"--plate-modes {self.plate_modes!r}: distinct "
                                         f"integers in [1, {MAX_TRUTH_MODES}]")
            self.plate_modes = counts
        if self.conditions is not None:
            self._check_conditions()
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
            assignment = Assignment.parse(text)
            if _scenario_axis(assignment.name) is not None:
                _scenario_value(assignment)
        for variation in self.vary:
            if _scenario_axis(variation.name) is not None and variation.relative is not None:
                raise ConfigurationError(f"--vary {variation}: the load's mismatch is 0 "
                                         "nominally; give an absolute range, e.g. "
                                         f"{variation.name}=-0.02:0.02")

        try:
            SensorPath(self.sensor_noise, self.delay)
        except ValueError as exc:
            raise ConfigurationError(str(exc)) from None
        self.check_delay()

    def _check_conditions(self) -> None:
        conditions = list(self.conditions or ())
        if not conditions:
            raise ConfigurationError("a robustness battery needs at least one condition")
        names = [c.name for c in conditions]
        if len(set(names)) != len(names) or not all(names):
            raise ConfigurationError(f"the battery's conditions need distinct, non-empty names "
                                     f"(got {names})")
        if self.plate_modes is not None or self.sensor_noise:
            raise ConfigurationError("the robustness battery sets each row's truth plate and "
                                     "sensor noise itself: give neither --plate-modes nor "
                                     "--sensor-noise with it")
        for c in conditions:
            if c.plate_modes is not None and not 1 <= c.plate_modes <= MAX_TRUTH_MODES:
                raise ConfigurationError(f"condition {c.name!r}: plate_modes must be in "
                                         f"[1, {MAX_TRUTH_MODES}] (got {c.plate_modes})")
            for text in c.plate_settings:
                if not Assignment.parse(text).target == PLATE:
                    raise ConfigurationError(f"condition {c.name!r}: {text!r} must set a "
                                             "plate parameter (plate.NAME=VALUE)")
            try:
                SensorPath(c.sensor_noise, self.delay)
                SCENARIOS["sine"].mismatched(period_error=c.period_error)
            except ValueError as exc:
                raise ConfigurationError(f"condition {c.name!r}: {exc}") from None
        self.conditions = conditions

    @property
    def run_count(self) -> int:
        """How many runs the plan has (open loops included), computed before it is built."""
        if isinstance(self.samples, bool) or not isinstance(self.samples, int) \
                or self.samples < 1:
            raise ConfigurationError(f"--samples must be a whole number >= 1 (got "
                                     f"{self.samples!r})")
        n_vary = len(self.vary)
        per_scenario = (self.samples ** n_vary if n_vary else 1) if self.grid else self.samples
        truths = (len(self.conditions) if self.conditions is not None
                  else len(self.plate_modes) if self.plate_modes is not None else 1)
        return truths * len(self.scenarios) * per_scenario * (1 + len(self.controllers))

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


# The scenario settings a study can fix (``--set scenario.NAME=VALUE``) or vary (``--vary
# scenario.NAME=LOW:HIGH``): the load's departure from what the controllers are told.
SCENARIO_PREFIX = "scenario."
SCENARIO_AXES = ("period_error", "frequency_drift")


def _scenario_axis(name: str) -> str | None:
    """The scenario setting an assignment's or variation's name addresses (None: an FMU's)."""
    if not name.startswith(SCENARIO_PREFIX):
        return None
    axis = name[len(SCENARIO_PREFIX):]
    if axis not in SCENARIO_AXES:
        raise ConfigurationError(f"{name}: a study sets or varies the scenario's "
                                 f"{' or '.join(SCENARIO_AXES)} only")
    return axis


def _scenario_value(assignment: Assignment) -> float:
    try:
        value = float(assignment.text)
    except ValueError:
        value = math.nan
    if not math.isfinite(value):
        raise ConfigurationError(f"{assignment}: the value must be a finite number")
    return value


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
    reference_key: str | None  # the open-loop run of the same plate, scenario and sample
    timeout: float | None = None  # s of wall time (not part of the key: it defines no result)
    plate_modes: int = 0  # the modes of the run's plate (the truth)
    condition: str = ""  # the robustness battery's row ("": a study without one)
    amplifier: Amplifier | None = None  # the drive of a closed loop (None: ideal)
    # the scenario's load mismatch (SCENARIO_AXES: value), for every run of a sample alike
    scenario_changes: tuple[tuple[str, float], ...] = ()


@dataclass
class _Fmu:
    label: str
    path: Path | None
    digest: str | None = None
    data: bytes | None = None
    starts: dict[str, tuple[str, float | None]] = field(default_factory=dict)
    law: str | None = None  # the built-in law it was built from (a scenario's law_changes)
    kinds: dict[str, tuple[str, str, dict[str, int]]] = field(default_factory=dict)
    n_modes: int = 0  # the modes it declares (mode_m[i], mode_n[i])


def _read_fmu(label: str, path: Path | None) -> _Fmu:
    if path is None:
        return _Fmu(label, None)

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
                registered_law(path), variable_kinds(md.modelVariables),
                len(declared_modes({v.name: v for v in md.modelVariables})))


def _nominal(variation: Variation, fmus: dict[str, _Fmu],
             assignments: Sequence[Assignment]) -> float | None:
    """The value the varied parameter has without the variation, in every FMU the variation
    reaches, by the master's assignment rule (None: no FMU of the run has it, as ctrl.NAME in
    an open-loop run).
    """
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


def _patch_h(plate: _Fmu) -> float:
    """The patch thickness a plate FMU declares (m): where a voltage rail is a field limit."""
    thickness = plate.starts.get("patch_h", ("", None))[1]
    if thickness is None:
        raise ConfigurationError(f"{plate.path} declares no patch thickness patch_h, which "
                                 "a voltage budget on the patches needs")
    return thickness


def _key(payload: dict[str, Any]) -> str:
    text = json.dumps(payload, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:20]


def _controller_files(spec: SweepSpec, fmu_dir: Path) -> list[tuple[str, Path]]:
    return run_labels(spec.controllers, fmu_dir)


def plan(spec: SweepSpec) -> tuple[list[RunSpec], dict[str, bytes]]:
    """Every run of the study (open loops first) and the FMUs' bytes by content hash."""
    fmu_dir = Path(spec.fmu_dir) if spec.fmu_dir is not None else DEFAULT_FMUS
    ensure_fmus(fmu_dir, quiet=True)
    conditions = (list(spec.conditions) if spec.conditions is not None
                  else [Condition("", modes, (), spec.sensor_noise)
                        for modes in (spec.plate_modes if spec.plate_modes is not None
                                      else [None])])
    plate_of: dict[int | None, _Fmu] = {}
    for condition in conditions:
        if condition.plate_modes not in plate_of:
            plate_of[condition.plate_modes] = _read_fmu(
                PLATE, truth_plate(fmu_dir, condition.plate_modes, quiet=True))
    plates = list(plate_of.values())
    controllers = [_read_fmu(label, path) for label, path in _controller_files(spec, fmu_dir)]
    blobs = {f.digest: f.data for f in [*plates, *controllers] if f.digest and f.data}
    variations = spec.variations
    units = unit_samples(len(variations), spec.samples, spec.seed, spec.grid)
    fixed_all = [Assignment.parse(a) for a in spec.fixed]
    fixed = [a for a in fixed_all if _scenario_axis(a.name) is None]
    fixed_load = {_scenario_axis(a.name): _scenario_value(a) for a in fixed_all
                  if _scenario_axis(a.name) is not None}
    runs: list[RunSpec] = []
    for condition, scenario_name in itertools.product(conditions, spec.scenarios):
        plate = plate_of[condition.plate_modes]
        scenario = SCENARIOS[scenario_name]
        stop_time = spec.stop_time if spec.stop_time is not None else scenario.stop_time
        # (the load's mismatch is keyed as "load" below, only where there is one: a run without
        # it keeps the key it had before the mismatch existed, for the same FMUs)
        scenario_def = {k: v for k, v in dataclasses.asdict(scenario).items()
                        if k not in SCENARIO_AXES}
        periodic = bool(scenario.harmonics or scenario.sine_amplitude)
        for sample, u in enumerate(units):
            noise_seed = int(np.random.default_rng([spec.seed, sample]).integers(2**31))
            reference_key = None
            # the load's mismatch applies to the open loop and every controller of the sample
            load = dict(fixed_load) if periodic else {}
            if periodic and condition.period_error:
                load["period_error"] = condition.period_error
            load_values: dict[str, float] = {}
            for variation, coordinate in zip(variations, u, strict=True):
                axis = _scenario_axis(variation.name)
                if axis is not None:
                    value = variation.value(0.0, float(coordinate)) if periodic else math.nan
                    load_values[variation.name] = value
                    if periodic:
                        load[axis] = value
            try:
                scenario.mismatched(**load)
            except ValueError as exc:
                raise ConfigurationError(f"{scenario_name}: {exc}") from None
            scenario_changes = tuple(sorted(load.items()))
            for ctrl in [_Fmu(OPEN_LOOP, None), *controllers]:
                fmus = {PLATE: plate, CTRL: ctrl}
                # a varied window, like a set one, keeps the periodic scenario's window off
                chosen = [*spec.fixed, *(v.name for v in variations)]
                tuned = (spec.law_gains or {}).get(scenario_name, {}).get(ctrl.law or ctrl.label,
                                                                          {})
                base = [*(Assignment.parse(a) for a in scenario.assignments(ctrl.law, chosen)),
                        *fixed, *(Assignment.parse(a) for a in condition.plate_settings),
                        *(Assignment.parse(f"ctrl.{k}={v!r}") for k, v in tuned.items())]
                values: dict[str, float] = dict(load_values)
                varied: list[str] = []
                for variation, coordinate in zip(variations, u, strict=True):
                    if variation.name in load_values:
                        continue
                    nominal = _nominal(variation, fmus, base)
                    if nominal is None:
                        values[variation.name] = math.nan
                        continue
                    value = variation.value(nominal, float(coordinate))
                    values[variation.name] = value
                    varied.append(f"{variation.name}={value!r}")
                assignments = (*(str(a) for a in base), *varied)
                closed = ctrl.path is not None
                amplifier = condition.amplifier if closed else None
                rail = (spec.voltage_rails or {}).get(ctrl.label) if closed else None
                if rail:
                    amplifier = (amplifier or Amplifier()).within(rail, _patch_h(plate))
                payload = {"plate": plate.digest, "controller": ctrl.digest,
                           "label": ctrl.label, "scenario": scenario_def, "sample": sample,
                           "assignments": assignments, "stop_time": stop_time,
                           "step": spec.step, "ordering": spec.ordering,
                           "sensor": [condition.sensor_noise, spec.delay, noise_seed] if closed
                           else None}
                if spec.conditions is not None:  # (absent otherwise: earlier studies' keys)
                    # a row's own open loop too, though several rows share its definition
                    payload["condition"] = condition.name
                if amplifier is not None:
                    payload["amplifier"] = dataclasses.astuple(amplifier)
                if scenario_changes:
                    payload["load"] = scenario_changes
                run = RunSpec(_key(payload), ctrl.label, scenario_name, sample, values,
                              assignments, stop_time, spec.step, spec.ordering,
                              condition.sensor_noise if closed else 0.0,
                              spec.delay if closed else 0, noise_seed, str(plate.digest),
                              ctrl.digest, reference_key, spec.run_timeout, plate.n_modes,
                              condition.name, amplifier, scenario_changes)
                if not closed:
                    reference_key = run.key
                runs.append(run)
    for variation in variations:
        if _scenario_axis(variation.name) is not None:
            if all(math.isnan(r.values[variation.name]) for r in runs):
                raise ConfigurationError(f"--vary {variation}: none of the study's scenarios "
                                         "has a periodic or sinusoidal load (sine, periodic)")
            continue
        if all(math.isnan(r.values[variation.name]) for r in runs):
            raise ConfigurationError(f"--vary {variation}: no FMU of this study has a parameter "
                                     f"{Assignment.parse(variation.name + '=0').name!r}")
    return runs, blobs


def score_spec(controller: str, samples: int = BATTERY_SAMPLES, seed: int = BATTERY_SEED,
               baselines: Sequence[str] | None = None, stop_time: float | None = None,
               step: float = 1e-4, sensor_noise: float = 0.0, delay: int = 0,
               fmu_dir: Path | str | None = None,
               scenarios: Sequence[str] | None = None, run_timeout: float | None = None,
               max_runs: int = MAX_RUNS, plate_modes: Sequence[int] | None = None,
               conditions: Sequence[Condition] | None = None) -> SweepSpec:
    """The study a scorecard runs: ``controller`` and the baselines (default: every built-in
    law) on ``scenarios`` (default: the battery) x the battery's plant variations, against
    the truth plates of ``plate_modes`` (default: the FMUs' plate), or once per row of
    ``conditions`` (``ROBUSTNESS_BATTERY``).
    """
    names = [controller, *(baselines if baselines is not None else model_identifiers())]
    return SweepSpec(controllers=list(dict.fromkeys(names)),
                     scenarios=list(scenarios) if scenarios is not None else battery_scenarios(),
                     vary=list(BATTERY_VARIATIONS), samples=samples, seed=seed,
                     stop_time=stop_time, step=step, sensor_noise=sensor_noise, delay=delay,
                     fmu_dir=fmu_dir, run_timeout=run_timeout, max_runs=max_runs,
                     plate_modes=plate_modes, conditions=conditions)
