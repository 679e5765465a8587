"""The co-simulation master: a plate FMU and (optionally) a controller FMU on fmpy.

Connections are by name: plate ``v_sens[k]`` -> controller ``v_sens[k]`` and controller
``v_act[k]`` -> plate ``v_act[k]``. Every step of length h at t:

* Gauss-Seidel (default): the controller reads v_sens(t) and steps; the plate then steps with
  the controller's new v_act (zero-delay sampled-data control);
* Jacobi: both read the other's outputs at t and step in parallel (one step of delay).

Parameters are ``NAME=VALUE`` (every FMU that has NAME), ``plate.NAME=VALUE`` or
``ctrl.NAME=VALUE``; they are checked and applied in initialization mode, before the first step,
so an unknown name, a type mismatch or an out-of-range value stops the run before it starts with
the FMU's own message. A run that fails or is interrupted keeps what it computed: the partial
results travel with the exception. Every instance is terminated and freed on every path out.

The inner loop calls the FMUs' C functions through fmpy's ctypes bindings with preallocated
buffers, so the master adds little to the FMUs' own cost (see benchmarks/bench_cosim.py).
"""

from __future__ import annotations

import ctypes
import math
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from .actuation import AMPLIFIER, Amplifier, AmplifierChannel
from .fmi import FmuError, FmuInstance
from .results import Results
from .sensing import SensorPath
from .system import (
    CTRL,
    GAUSS_SEIDEL,
    PLATE,
    Assignment,
    ConfigurationError,
    check_ordering,
    connections,
    declared_modes,
    index_names,
    resolve_assignments,
    step_count,
    variable_kinds,
)

__all__ = ["CoSimulation", "CoSimulationError", "ConfigurationError"]

class CoSimulationError(RuntimeError):
    """The run stopped early; ``results`` holds everything computed up to then."""

    def __init__(self, message: str, results: Results) -> None:
        super().__init__(message)
        self.results = results


class CoSimulation:
    """Load the FMUs, check they fit, set parameters, run, record, clean up."""

    def __init__(self, plate_fmu: str | Path, controller_fmu: str | Path | None = None,
                 parameters: Sequence[str] = (), f_ext: Callable[[float], float] | None = None,
                 leave_unconnected: Sequence[str] = (), logging_on: bool = False,
                 skip_foreign_parameters: bool = False,
                 sensor: SensorPath | None = None,
                 amplifier: Amplifier | None = None,
                 input_signals: Mapping[str, Callable[[float], float]] | None = None) -> None:
        self.plate_path = Path(plate_fmu)
        self.controller_path = Path(controller_fmu) if controller_fmu else None
        self.assignments = [a if isinstance(a, Assignment) else Assignment.parse(a)
                            for a in parameters]
        self.f_ext = f_ext
        self.leave = set(leave_unconnected)
        self.logging_on = logging_on
        # For an open-loop reference run with a controlled run's settings: ignore names no FMU
        # of this run has (ctrl.NAME, controller gains) instead of failing.
        self.skip_foreign = skip_foreign_parameters
        # Measurement delay and sensor noise between plate v_sens and controller v_sens.
        self.sensor = sensor if sensor is not None and sensor.active else None
        self._measured: tuple[list[str], np.ndarray] | None = None
        # The drive between controller v_act and plate v_act (bandwidth, current, field).
        self.amplifier = amplifier if amplifier is not None and amplifier.active else None
        self._driven: tuple[list[str], np.ndarray, np.ndarray | None] | None = None
        self._plate_meta: dict[str, float] = {}  # h and patch_h, read as a run starts
        # Further plate inputs driven by time functions, e.g. v_act[k] of an open loop for a
        # frequency response; an input the controller drives cannot be one of them.
        self.signals = dict(input_signals or {})
        self.instances: dict[str, FmuInstance] = {}

    # ---- checks --------------------------------------------------------------------------
    def _load(self) -> None:
        self.instances[PLATE] = FmuInstance(self.plate_path, PLATE, self.logging_on)
        if self.controller_path is not None:
            self.instances[CTRL] = FmuInstance(self.controller_path, CTRL, self.logging_on)

    def check(self) -> None:
        """Raise ConfigurationError listing everything that does not fit."""
        problems: list[str] = []
        plate = self.instances[PLATE]

        def names(inst: FmuInstance, causality: str) -> list[str]:
            return [n for n, v in inst.variables.items() if v.causality == causality]

        plate_in, plate_out = names(plate, "input"), names(plate, "output")
        p_act = index_names(plate_in, "v_act")
        p_sens = index_names(plate_out, "v_sens")
        if not p_act or not p_sens:
            problems.append(f"{self.plate_path.name} is not a plate FMU of this contract: it "
                            "needs inputs v_act[k] and outputs v_sens[k]")
        if len(p_act) != len(p_sens):
            problems.append(f"{self.plate_path.name} has {len(p_act)} v_act inputs but "
                            f"{len(p_sens)} v_sens outputs")
        connected_plate: set[str] = set()
        if CTRL in self.instances:
            ctrl = self.instances[CTRL]
            # What the loop will wire (the one connection rule); anything else is unconnected.
            links = connections(_causalities(plate), _causalities(ctrl))
            connected_plate = {dst for src, _, _, dst in links if src == CTRL}
            connected_ctrl = {dst for src, _, _, dst in links if src == PLATE}
            c_in, c_out = names(ctrl, "input"), names(ctrl, "output")
            c_sens, c_act = index_names(c_in, "v_sens"), index_names(c_out, "v_act")
            label = self.controller_path.name if self.controller_path else CTRL
            if len(c_sens) != len(p_sens):
                problems.append(f"{label} has {len(c_sens)} v_sens inputs but "
                                f"{self.plate_path.name} has {len(p_sens)} v_sens outputs "
                                "(patches): build both with the same --patches")
            if len(c_act) != len(p_act):
                problems.append(f"{label} has {len(c_act)} v_act outputs but "
                                f"{self.plate_path.name} has {len(p_act)} v_act inputs "
                                "(patches): build both with the same --patches")
            # The plate is the truth and the controller's nominal plate its design model: any
            # mode sets meet in the patch voltages (spillover is what such a run shows).
            for name in c_in:
                if name not in connected_ctrl and name not in self.leave:
                    problems.append(f"input {CTRL}.{name} is not connected; connect it or "
                                    f"leave it at its start value explicitly (--leave {name})")
        for name in self.signals:
            if name not in plate_in:
                problems.append(f"input signal {name!r}: {self.plate_path.name} has no input "
                                "of that name")
            elif name in connected_plate:
                problems.append(f"input signal {name!r}: the controller drives this input")
            elif name == "f_ext" and self.f_ext is not None:
                problems.append("input signal 'f_ext' is given twice (f_ext and input_signals)")
        for name in plate_in:
            if name in self.signals:
                continue
            if name in connected_plate or name in self.leave:
                continue
            if name == "f_ext" and self.f_ext is not None:
                continue
            if name in p_act and CTRL not in self.instances:
                continue  # open loop: no actuator voltage, by construction
            problems.append(f"input {PLATE}.{name} is not connected; connect it or leave it at "
                            f"its start value explicitly (--leave {name})")
        if problems:
            raise ConfigurationError("the FMUs do not fit together:\n  " + "\n  ".join(problems))

    def _apply_parameters(self) -> None:
        variables = {key: variable_kinds(inst.model_description.modelVariables)
                     for key, inst in self.instances.items()}
        for key, name, value in resolve_assignments(self.assignments, variables,
                                                    self.skip_foreign):
            inst = self.instances[key]
            try:
                inst.set_values({name: value})
            except FmuError as exc:
                raise ConfigurationError(f"{inst.path.name} refuses {name} = {value!r}: "
                                         f"{exc}") from exc

    # ---- running ---------------------------------------------------------------------------
    def run(self, stop_time: float, step: float, ordering: str = GAUSS_SEIDEL,
            start_time: float = 0.0, progress: bool | None = False,
            timeout: float | None = None) -> Results:
        """Run from start_time to stop_time with a fixed communication step.

        ``progress``: a progress bar on stderr (True), none (False), or one only when stderr is
        a terminal (None). ``timeout``: seconds of wall time for the steps, after which the
        run stops as a failure with its results so far (checked between steps: a single FMU
        call that never returns is not interrupted).
        """
        n_steps = step_count(stop_time, step, start_time)
        check_ordering(ordering)
        if timeout is not None and not (math.isfinite(timeout) and timeout > 0):
            raise ConfigurationError(f"timeout must be > 0 s (got {timeout!r})")
        if self.sensor is not None and self.sensor.delay_steps >= n_steps:
            raise ConfigurationError(f"a measurement delay of {self.sensor.delay_steps} steps "
                                     f"is not shorter than the run ({n_steps} steps)")
        try:
            self._prepare(start_time, stop_time)
            return self._loop(start_time, step, n_steps, ordering, progress, timeout)
        finally:
            self._free()

    def check_setup(self, stop_time: float, step: float, start_time: float = 0.0) -> None:
        """Everything ``run`` checks before its first step (the times, the FMUs' fit, every
        parameter in the FMUs themselves, their initialization), without running: what an
        export must refuse. Raises ConfigurationError.
        """
        step_count(stop_time, step, start_time)
        try:
            self._prepare(start_time, stop_time)
        finally:
            self._free()

    def _prepare(self, start_time: float, stop_time: float) -> None:
        try:
            self._load()
            self.check()
            for inst in self.instances.values():
                inst.enter_initialization(start_time, stop_time)
        except FmuError as exc:
            raise ConfigurationError(f"could not prepare the FMUs: {exc}") from exc
        self._apply_parameters()
        for key, inst in self.instances.items():
            try:
                inst.exit_initialization()
            except FmuError as exc:
                # The project's FMUs check their parameters here and say which; another FMU
                # may fail for any reason, and may say nothing (its log is empty).
                why = (str(exc) if exc.messages else
                       f"{exc} (it logged nothing; with logging on a pythonfmu FMU "
                       "forwards its messages: cosim --fmu-log, CoSimulation(logging_on=True))")
                raise ConfigurationError(f"{key} ({inst.path.name}) could not finish its "
                                         f"initialization: {why}") from exc

    def _free(self) -> None:
        for inst in self.instances.values():
            inst.free()
        self.instances.clear()

    def _loop(self, t0: float, h: float, n_steps: int, ordering: str,
              progress: bool | None, timeout: float | None = None) -> Results:
        plate = self.instances[PLATE]
        ctrl = self.instances.get(CTRL)
        recorders = {key: _Recorder(inst, n_steps + 1) for key, inst in self.instances.items()}
        # read before the first step: a plate that returned fmi2Fatal is not called again
        self._plate_meta = _plate_thicknesses(plate)
        rp = recorders[PLATE]
        rc = recorders.get(CTRL)
        times = t0 + h * np.arange(n_steps + 1)
        # Connections as index maps into the output buffers.
        driven = ({"f_ext": self.f_ext} if self.f_ext is not None else {}) | self.signals
        force = _Inputs(plate, list(driven)) if driven else None
        signals = list(driven.values())
        if ctrl is not None and rc is not None:
            links = connections(_causalities(plate), _causalities(ctrl))
            to_ctrl = [(src, dst) for a, src, _, dst in links if a == PLATE]
            to_plate = [(src, dst) for a, src, _, dst in links if a == CTRL]
            ctrl_in = _Inputs(ctrl, [dst for _, dst in to_ctrl])
            plate_in = _Inputs(plate, [dst for _, dst in to_plate])
            sens_idx = _selector([rp.real_names.index(src) for src, _ in to_ctrl])
            act_idx_list = [rc.real_names.index(src) for src, _ in to_plate]
            act_idx = _selector(act_idx_list)
            if self.sensor is not None:
                measure = self.sensor.channel(len(to_ctrl))
                measured = np.zeros((n_steps + 1, len(to_ctrl)))
                self._measured = ([dst for _, dst in to_ctrl], measured)
            drive = None
            if self.amplifier is not None:
                drive = self._drive(plate, len(to_plate))
                driven_v = np.zeros((n_steps + 1, len(to_plate)))
                # an amplifier with neither limit is an ideal source: no current to report
                currents = (np.zeros((n_steps + 1, len(to_plate)))
                            if drive.tau > 0 or math.isfinite(drive.slew) else None)
                self._driven = ([dst for _, dst in to_plate], driven_v, currents)
        start = time.perf_counter()
        deadline = start + timeout if timeout is not None else math.inf
        bar = None if progress is False else tqdm(
            total=n_steps, unit="step", desc="co-simulation", dynamic_ncols=True,
            disable=None if progress is None else False)
        bar_every = max(1, n_steps // 400)
        k = 0
        current: FmuInstance = plate
        try:
            rp.sample(0)
            if rc is not None:
                rc.sample(0)
            for k in range(n_steps):
                t = times[k]
                if force is not None:
                    force.set(np.array([f(float(t)) for f in signals]))
                if ctrl is not None and rc is not None:
                    current = ctrl
                    if self._measured is not None:
                        measured[k] = measure(rp.reals[sens_idx])
                        ctrl_in.set(measured[k])
                    else:
                        ctrl_in.set(rp.reals[sens_idx])
                    if ordering == GAUSS_SEIDEL:
                        rc.step(t, h)
                        rc.sample(k + 1)
                        plate_in.set(rc.reals[act_idx] if drive is None
                                     else self._amplified(drive, rc.reals[act_idx], h, k))
                        current = plate
                        rp.step(t, h)
                    else:
                        plate_in.set(rc.reals[act_idx] if drive is None
                                     else self._amplified(drive, rc.reals[act_idx], h, k))
                        rc.step(t, h)
                        current = plate
                        rp.step(t, h)
                        rc.sample(k + 1)
                else:
                    current = plate
                    rp.step(t, h)
                rp.sample(k + 1)
                if time.perf_counter() > deadline:
                    raise _TimedOut(k + 1)
                if bar is not None and ((k + 1) % bar_every == 0 or k + 1 == n_steps):
                    bar.set_postfix_str(f"t = {t + h:.4f} s", refresh=False)
                    bar.update(k + 1 - bar.n)
            if self._measured is not None:
                measured[n_steps] = measure(rp.reals[sens_idx])  # what the inputs would read
        except FmuError as exc:
            current = self.instances.get(exc.instance, current)
            results = self._results(times, recorders, k + 1, start, ordering, h)
            self._add_measured(results, k + 1)
            self._add_driven(results, k + 1)
            results.completed = False
            results.error = (f"{current.name} ({current.path.name}) failed at t = {times[k]:.6g} "
                             f"s in {exc.function}: "
                             + ("; ".join(m.message for m in exc.messages) or str(exc)))
            if ctrl is not None and rc is not None and current is plate:
                # The plate refuses non-finite inputs: then the controller is at fault.
                sent = {dst: float(rc.reals[j]) for j, (_, dst) in zip(act_idx_list, to_plate,
                                                                       strict=True)}
                bad = {name: value for name, value in sent.items() if not math.isfinite(value)}
                if bad:
                    results.error = (
                        f"{ctrl.name} ({ctrl.path.name}) output non-finite "
                        + ", ".join(f"{name} = {value!r}" for name, value in bad.items())
                        + f" at t = {times[k]:.6g} s, which the plate refused: "
                        + results.error)
            raise CoSimulationError(results.error, results) from exc
        except _TimedOut as exc:
            rows = exc.args[0] + 1
            results = self._results(times, recorders, rows, start, ordering, h)
            self._add_measured(results, rows)
            self._add_driven(results, rows)
            results.completed = False
            results.error = (f"timed out: {timeout:g} s of wall time reached at t = "
                             f"{times[rows - 1]:.6g} s of {times[-1]:.6g} s")
            raise CoSimulationError(results.error, results) from None
        except KeyboardInterrupt as exc:
            results = self._results(times, recorders, k + 1, start, ordering, h)
            self._add_measured(results, k + 1)
            self._add_driven(results, k + 1)
            results.completed = False
            results.error = f"interrupted at t = {times[k]:.6g} s"
            raise CoSimulationError(results.error, results) from exc
        finally:
            if bar is not None:
                bar.close()
        results = self._results(times, recorders, n_steps + 1, start, ordering, h)
        self._add_measured(results, n_steps + 1)
        self._add_driven(results, n_steps + 1)
        return results

    def _drive(self, plate: FmuInstance, n_channels: int) -> AmplifierChannel:
        """The amplifier's drive into the patches the plate FMU declares."""
        assert self.amplifier is not None
        values = {}
        for name in ("patch_a", "patch_b", "patch_h", "eps33"):
            try:
                values[name] = plate.get_reals([plate.vr(name)])[0]
            except (KeyError, FmuError):
                raise ConfigurationError(
                    f"the amplifier model needs the plate's patch capacitance, but "
                    f"{self.plate_path.name} has no parameter {name}") from None
        capacitance = values["eps33"] * values["patch_a"] * values["patch_b"] / values["patch_h"]
        return self.amplifier.channel(n_channels, capacitance, values["patch_h"])

    def _amplified(self, drive: AmplifierChannel, command: np.ndarray, h: float,
                   k: int) -> np.ndarray:
        """What the patches get over step k: the amplifier's mean output (recorded)."""
        assert self._driven is not None
        _names, driven_v, currents = self._driven
        v = drive(command, h)
        driven_v[k] = v
        if currents is not None:
            currents[k] = drive.current
        return v

    def _add_driven(self, results: Results, rows: int) -> None:
        """``amp.v_act[k]`` (V, what the patch got over the step from that row) and
        ``amp.i[k]`` (A, the largest current in it) when an amplifier is modelled.
        """
        if self.amplifier is None or self._driven is None:
            return
        names, driven_v, currents = self._driven
        for j, name in enumerate(names):
            results.columns[f"{AMPLIFIER}.{name}"] = driven_v[:rows, j].copy()
            results.units[f"{AMPLIFIER}.{name}"] = "V"
            if currents is not None:
                index = name[name.index("["):] if "[" in name else ""
                results.columns[f"{AMPLIFIER}.i{index}"] = currents[:rows, j].copy()
                results.units[f"{AMPLIFIER}.i{index}"] = "A"
        results.metadata |= self.amplifier.describe()

    def _add_measured(self, results: Results, rows: int) -> None:
        """The controller's inputs as ``ctrl.v_sens[k]`` columns when a sensor path is active."""
        if self.sensor is None or self._measured is None:
            return
        names, data = self._measured
        for j, name in enumerate(names):
            results.columns[f"{CTRL}.{name}"] = data[:rows, j].copy()
            results.units[f"{CTRL}.{name}"] = "V"
        results.metadata["sensor_noise_V"] = self.sensor.noise_rms
        results.metadata["sensor_delay_steps"] = self.sensor.delay_steps
        results.metadata["sensor_seed"] = self.sensor.seed

    def _results(self, times: np.ndarray, recorders: dict[str, _Recorder], rows: int,
                 start: float, ordering: str, h: float) -> Results:
        columns: dict[str, np.ndarray] = {}
        units: dict[str, str] = {"time": "s"}
        for key, rec in recorders.items():
            for j, name in enumerate(rec.real_names):
                columns[f"{key}.{name}"] = rec.real_data[:rows, j].copy()
                units[f"{key}.{name}"] = rec.units.get(name, "")
            for j, name in enumerate(rec.bool_names):
                columns[f"{key}.{name}"] = rec.bool_data[:rows, j].astype(float)
                units[f"{key}.{name}"] = ""
        wall = time.perf_counter() - start
        simulated = float(times[rows - 1] - times[0]) if rows > 1 else 0.0
        meta = {"plate_fmu": str(self.plate_path),
                "modes": declared_modes(recorders[PLATE].inst.variables),
                "controller_fmu": str(self.controller_path) if self.controller_path else None,
                "controller_modes": (declared_modes(recorders[CTRL].inst.variables)
                                     if CTRL in recorders else None),
                "parameters": [str(a) for a in self.assignments],
                "step": h, "ordering": ordering, "wall_time_s": wall,
                "real_time_factor": simulated / wall if wall > 0 else math.inf}
        meta |= self._plate_meta
        return Results(times[:rows].copy(), columns, units, meta)


class _TimedOut(Exception):
    """The run's wall-time limit passed after this many steps."""


def _plate_thicknesses(plate: FmuInstance) -> dict[str, float]:
    """The plate's ``h`` and ``patch_h`` as the run used them (``plate_h``, ``patch_h``), for
    the divergence check; none of a plate FMU that lacks them or cannot say.
    """
    out = {}
    for name, key in (("h", "plate_h"), ("patch_h", "patch_h")):
        try:
            value = plate.get_reals([plate.vr(name)])[0]
        except (KeyError, FmuError):
            continue
        if math.isfinite(value) and value > 0:
            out[key] = value
    return out


def _causalities(inst: FmuInstance) -> dict[str, str]:
    return {name: v.causality for name, v in inst.variables.items()}


def _selector(indices: list[int]) -> slice | np.ndarray:
    """A slice when the indices are contiguous (a view, no copy), else an index array."""
    if indices == list(range(indices[0], indices[0] + len(indices))):
        return slice(indices[0], indices[0] + len(indices))
    return np.array(indices)


class _Recorder:
    """Preallocated ctypes buffers and a table of every output of one FMU."""

    def __init__(self, inst: FmuInstance, rows: int) -> None:
        self.inst = inst
        outputs = [v for v in inst.model_description.modelVariables if v.causality == "output"]
        reals = [v for v in outputs if v.type == "Real"]
        bools = [v for v in outputs if v.type in ("Boolean", "Integer")]
        self.real_names = [v.name for v in reals]
        self.bool_names = [v.name for v in bools]
        self.units = {v.name: v.unit or "" for v in reals}
        self._real_vr = (ctypes.c_uint * len(reals))(*[v.valueReference for v in reals])
        self._real_buf = (ctypes.c_double * max(1, len(reals)))()
        self.reals = np.ctypeslib.as_array(self._real_buf)[: len(reals)]
        self._bool_vr = (ctypes.c_uint * len(bools))(*[v.valueReference for v in bools])
        self._bool_buf = (ctypes.c_int * max(1, len(bools)))()
        self.bools = np.ctypeslib.as_array(self._bool_buf)[: len(bools)]
        self._bool_types = [v.type for v in bools]
        self.real_data = np.zeros((rows, len(reals)))
        self.bool_data = np.zeros((rows, len(bools)))
        # The raw C functions (fmpy has set their argument types): no per-call conversion.
        self._component = inst.component
        self._get_real = inst.c_function("fmi2GetReal")
        self._get_bool = inst.c_function("fmi2GetBoolean")
        self._get_int = inst.c_function("fmi2GetInteger")
        self._do_step = inst.c_function("fmi2DoStep")
        self._n_real, self._n_bool = len(reals), len(bools)
        self._any_int = any(t == "Integer" for t in self._bool_types)

    def _check(self, status: int, function: str) -> None:
        if status > 1:
            raise self.inst.call_failed(function, status)

    def step(self, t: float, h: float) -> None:
        self.inst.begin_call()
        self._check(self._do_step(self._component, t, h, 1), "fmi2DoStep")

    def sample(self, row: int) -> None:
        if self._n_real:
            self._check(self._get_real(self._component, self._real_vr, self._n_real,
                                       self._real_buf), "fmi2GetReal")
            self.real_data[row] = self.reals
        if self._n_bool and not self._any_int:
            self._check(self._get_bool(self._component, self._bool_vr, self._n_bool,
                                       self._bool_buf), "fmi2GetBoolean")
            self.bool_data[row] = self.bools
        elif self._n_bool:
            for j, (vr, kind) in enumerate(zip(self._bool_vr, self._bool_types, strict=True)):
                one = (ctypes.c_uint * 1)(vr)
                buf = (ctypes.c_int * 1)()
                getter = self._get_bool if kind == "Boolean" else self._get_int
                self._check(getter(self._component, one, 1, buf), f"fmi2Get{kind}")
                self.bool_data[row, j] = buf[0]


class _Inputs:
    """Preallocated buffers to set a fixed list of Real inputs of one FMU."""

    def __init__(self, inst: FmuInstance, names: Sequence[str]) -> None:
        self.inst = inst
        self._vr = (ctypes.c_uint * len(names))(*[inst.vr(n) for n in names])
        self._buf = (ctypes.c_double * max(1, len(names)))()
        self._values = np.ctypeslib.as_array(self._buf)[: len(names)]
        self._n = len(names)
        self._set = inst.c_function("fmi2SetReal")
        self._component = inst.component

    def set(self, values: np.ndarray) -> None:
        self._values[:] = values
        self.inst.begin_call()
        status = self._set(self._component, self._vr, self._n, self._buf)
        if status > 1:
            raise self.inst.call_failed("fmi2SetReal", status)
