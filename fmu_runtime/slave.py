"""The Python slave base every FMU of the project ships (plate and controllers).

A subclass declares its variables as ``VarSpec`` rows and implements ``build`` (create the pure
model from the parameter values when initialization ends), ``step`` and, optionally, ``retune``
and the state hooks. This base class does the rest, the same way for every FMU:

* the build-time structure (modes, patches) read from the FMU's resources (``structure_file``);
* value references in declaration order; getters and setters routed through one value table;
  the Real inputs and outputs in declaration order, which ``publish`` and ``native_plan`` use;
* the FMI 2.0 Co-Simulation state machine for the calls that reach Python (``ALLOWED_STATES``):
  the native front enforces the same table before a call gets here; these checks serve
  pythonfmu's own binary, which runs without the front (Windows);
* checks on every set: type, finite Reals, causality (outputs cannot be set), fixed parameters
  only before initialization ends (inputs and tunables any time) and the subclass's own
  validation, which names the parameter and the allowed range;
* errors are never raised into pythonfmu (a Python exception there is fmi2Fatal and leaves the
  instance unusable): they are logged with status fmi2Error, and the native front
  (``fmu_runtime/native/fmu_front.c``) turns a call that logged an error into an fmi2Error return;
* complete state save and restore (value table, phase, model state) as exact JSON.
"""

from __future__ import annotations

import functools
import json
import math
import re
import sys
import traceback
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real
from pythonfmu.enums import Fmi2Initial, Fmi2Status

from .errors import InconsistentParameters, ParameterError
from .native_io import NativeIO
from .process import front_binary, prepare_fmu_process
from .variables import VarSpec

_KINDS = {"Real": Real, "Integer": Integer, "Boolean": Boolean}
_PY_TYPES = {"Real": float, "Integer": int, "Boolean": bool}


# The FMI 2.0 Co-Simulation states (section 4.2.4) an instance can be in, named as the native
# front names them in its messages.
INSTANTIATED = "instantiated"
INITIALIZATION = "initialization mode"
STEP_COMPLETE = "step complete"
STEP_FAILED = "step failed (after fmi2Discard)"
TERMINATED = "terminated"
ERROR = "error"
ANY_STATE = frozenset({INSTANTIATED, INITIALIZATION, STEP_COMPLETE, STEP_FAILED, TERMINATED,
                       ERROR})
_GET_STATES = frozenset({INITIALIZATION, STEP_COMPLETE, STEP_FAILED, TERMINATED, ERROR})
_SET_STATES = frozenset({INSTANTIATED, INITIALIZATION, STEP_COMPLETE})

# The states in which each FMI function that reaches the Python slave may be called: the native
# front's MASK_fmi2<function> (fmu_runtime/native/fmu_front.c explains the standard's table and
# what follows an fmi2Error). fmi2Reset is allowed in every state and needs no check here:
# pythonfmu answers it by creating a new slave object.
ALLOWED_STATES: dict[str, frozenset[str]] = {
    "fmi2SetupExperiment": frozenset({INSTANTIATED}),
    "fmi2EnterInitializationMode": frozenset({INSTANTIATED}),
    "fmi2ExitInitializationMode": frozenset({INITIALIZATION}),
    "fmi2Terminate": frozenset({STEP_COMPLETE, STEP_FAILED}),
    "fmi2GetReal": _GET_STATES,
    "fmi2GetInteger": _GET_STATES,
    "fmi2GetBoolean": _GET_STATES,
    "fmi2GetString": _GET_STATES,
    "fmi2SetReal": _SET_STATES,
    "fmi2SetInteger": _SET_STATES,
    "fmi2SetBoolean": _SET_STATES,
    "fmi2SetString": _SET_STATES,
    "fmi2GetFMUstate": ANY_STATE,
    "fmi2SetFMUstate": ANY_STATE,
    "fmi2DoStep": frozenset({STEP_COMPLETE}),
}

_MODULE_DICT_REFERENCES: list[dict[str, Any]] = []


def guard_module_dict(namespace: dict[str, Any]) -> None:
    """Call at module level of every FMU script: ``guard_module_dict(globals())``.

    pythonfmu 0.7's binary, at every instantiation, re-executes the FMU script in the module's
    namespace and then releases a reference to that namespace that it never owned (it treats
    the borrowed result of PyModule_GetDict as a new reference). A tiny script's namespace is
    then freed after one or two instances, and the next one crashes the host. Each execution
    of the script (the import, and each of those re-executions, which come right before the
    stray release) therefore adds one reference, plus a reserve at import.
    """
    reserve = 1 if any(ns is namespace for ns in _MODULE_DICT_REFERENCES) else 16
    _MODULE_DICT_REFERENCES.extend([namespace] * reserve)


@dataclass(frozen=True)
class BuildStructure:
    """The structural choices fixed at build time: the modes and the patch centres."""

    modes: tuple[tuple[int, int], ...] = ()
    patch_x: tuple[float, ...] = ()
    patch_y: tuple[float, ...] = ()

    @property
    def n_patches(self) -> int:
        return len(self.patch_x)

    @property
    def as_json(self) -> dict[str, Any]:
        """The build's JSON, as ``from_json`` reads it."""
        return {"modes": [list(mn) for mn in self.modes], "n_patches": self.n_patches,
                "patch_x": list(self.patch_x), "patch_y": list(self.patch_y)}

    @classmethod
    def from_json(cls, data: Any, source: str = "the structure") -> BuildStructure:
        """Decode the build's JSON (modes, n_patches, patch_x, patch_y); ValueError if broken."""
        try:
            structure = cls(tuple((int(m), int(n)) for m, n in data["modes"]),
                            tuple(float(x) for x in data["patch_x"]),
                            tuple(float(y) for y in data["patch_y"]))
            n_patches = int(data["n_patches"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"{source} is not a structure of this project ({exc!r})") from None
        if not n_patches == len(structure.patch_x) == len(structure.patch_y):
            raise ValueError(f"{source} declares {n_patches} patches but gives "
                             f"{len(structure.patch_x)} x and {len(structure.patch_y)} y centres")
        return structure


def read_structure(resources: str | None, filename: str) -> BuildStructure:
    """The build-time structure (modes, patches) stored in the FMU's resources."""
    if resources is None:
        raise RuntimeError("the FMU was instantiated without a resources folder")
    path = Path(resources) / filename
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"the FMU's structure file {path} cannot be read ({exc})") from None
    return BuildStructure.from_json(data, str(path))


def _native_synced(method: Callable[..., Any]) -> Callable[..., Any]:
    """A call that enters Python sees the values the native path left, and leaves its own."""
    @functools.wraps(method)
    def synced(self: GlueSlave, *args: Any) -> Any:
        if self._native is not None and self._native.dirty[0]:
            self.time, failed = self._native.pull(self.values)
            if failed:
                self.phase = STEP_FAILED
        result = method(self, *args)
        if self._native is not None:
            self._native.push(self.values, self.time)
        return result
    return synced


class _Refused(ValueError):
    """A value that cannot be set; the message says why."""


# A saved state is a table of a few levels (values, model, controller, law, weights); the
# weights of a 24-mode FAT law are a few hundred kB. Anything deeper or larger is no state, and
# is refused before json reads it (deep nesting would exhaust Python's stack in the decoder).
STATE_KEYS = ("phase", "time", "values", "model")  # the native front reads the first two
MAX_STATE_DEPTH = 16
MAX_STATE_BYTES = 64 * 1024 * 1024
_JSON_NESTING = re.compile(rb'"(?:[^"\\]|\\.)*"|[\[\]{}]')


def _nesting_depth(data: bytes) -> int:
    """The deepest nesting of arrays and objects in JSON text (brackets inside strings skipped)."""
    depth = deepest = 0
    for match in _JSON_NESTING.finditer(data):
        token = match.group()
        if token in (b"[", b"{"):
            depth += 1
            deepest = max(deepest, depth)
        elif token in (b"]", b"}"):
            depth -= 1
    return deepest


def _unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    table = dict(pairs)
    if len(table) != len(pairs):
        raise ValueError("a key is repeated")
    return table


def _all_finite(tree: Any) -> bool:
    """Whether every number in a JSON tree is finite."""
    if isinstance(tree, float):
        return math.isfinite(tree)
    if isinstance(tree, dict):
        return all(_all_finite(v) for v in tree.values())
    if isinstance(tree, list):
        return all(_all_finite(v) for v in tree)
    return True


class GlueSlave(Fmi2Slave):
    """Base class of the project's FMUs: variable table, checks, errors, state."""

    # The longest communication step a do_step accepts (s); a model whose step has a
    # meaningful limit (a sampled-data law) sets its own.
    max_step_size: ClassVar[float] = math.inf

    # Errors of rules that involve several parameters (a patch inside the plate, ...): at set
    # time they are deferred to the end of initialization (see ``check``).
    deferred_errors: ClassVar[tuple[type[Exception], ...]] = (InconsistentParameters,)
    # resources/<structure_file>: the modes and patches the build fixed (None: the FMU has none,
    # and its structure is empty). Read before ``declare``, so the variables can follow it.
    structure_file: ClassVar[str | None] = None
    author = "smartplate-cosim"
    version = "0.1.0"
    license = "MIT"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        # pythonfmu puts the resources folder in front of sys.path at every instantiation.
        while self.resources and sys.path.count(self.resources) > 1:
            sys.path.remove(self.resources)
        prepare_fmu_process(self.resources, type(self).__name__)
        self._native: NativeIO | None = None  # the native per-step path, once attached
        self.structure = (read_structure(self.resources, self.structure_file)
                          if self.structure_file is not None else BuildStructure())
        self.specs: list[VarSpec] = self.declare()
        self.values: dict[str, Any] = {s.name: s.start for s in self.specs}
        self.spec_of: dict[str, VarSpec] = {s.name: s for s in self.specs}
        self._array_names: dict[tuple[str, int], list[str]] = {}
        self.time = 0.0
        self.phase = INSTANTIATED  # the FMI state; see ALLOWED_STATES
        for spec in self.specs:
            self._register(spec)
        self.value_references = {var.name: vr for vr, var in self.vars.items()}
        # The Real inputs and outputs in declaration order: what a step reads and publishes.
        self.input_names = [s.name for s in self.specs
                            if s.kind == "Real" and s.causality == "input"]
        self.output_names = [s.name for s in self.specs
                             if s.kind == "Real" and s.causality == "output"]
        # value reference -> name, for the per-step fast paths
        self._real_names = {vr: var.name for vr, var in self.vars.items()
                            if self.spec_of[var.name].kind == "Real"}
        self._real_inputs = {vr: name for vr, name in self._real_names.items()
                             if self.spec_of[name].causality == "input"}

    def to_xml(self, model_options: dict[str, str] | None = None) -> Any:
        """The model description (build time): pythonfmu reads the start values through
        get_xxx, which the state machine allows from initialization mode on.
        """
        state, self.phase = self.phase, INITIALIZATION
        try:
            return super().to_xml(model_options or {})
        finally:
            self.phase = state

    # ---- to be provided by subclasses -------------------------------------------------
    def declare(self) -> list[VarSpec]:
        raise NotImplementedError

    def validate_values(self, name: str, values: dict[str, Any]) -> None:
        """Raise ValueError if ``values`` (with ``name`` just changed) are invalid."""

    def check(self, name: str, value: Any) -> str | None:
        """Refuse at set time what is wrong whatever the other parameters are.

        Rules that involve several parameters (a patch inside the plate, ...) raise one of
        ``deferred_errors`` and are checked when initialization ends, so parameters can be
        changed one at a time; a rule failing for another parameter is not this one's fault.
        """
        trial = dict(self.values)
        trial[name] = value
        # Against the current values, and against the start values: a rule already failing
        # for another parameter (validation stops at the first) must not hide this one's range.
        start = {s.name: s.start for s in self.specs}
        start[name] = value
        for values in (trial, start):
            try:
                self.validate_values(name, values)
            except self.deferred_errors:
                continue
            except ParameterError as exc:
                if exc.concerns(name):
                    return f"{exc}; the value was not applied"
            except ValueError:  # a rule of no one parameter: initialization will tell
                continue
        return None

    def build(self) -> None:
        """Create the pure model from ``self.values`` (raise ValueError on bad parameters)."""
        raise NotImplementedError

    def retune(self, name: str) -> None:
        """Apply a changed tunable parameter while running (raise ValueError to reject)."""

    def step(self, t: float, h: float) -> str | None:
        """Advance from t to t + h; return a discard message or None on success."""
        raise NotImplementedError

    def model_state(self) -> dict[str, Any]:
        return {}

    def native_io(self) -> NativeIO | None:
        """The native per-step path of the built model (None: every step runs in Python)."""
        return None

    def _native_attach(self) -> None:
        """Attach the built model's native path to the front (or detach a stale one)."""
        binary = front_binary(self.resources, type(self).__name__)
        try:
            native = self.native_io() if self._model_built() else None
            if native is not None:
                native.push(self.values, self.time)
                if not native.attach(binary):
                    native = None
        except Exception as exc:  # a bug; the Python path still works, so say so and use it
            self.warn(f"the native per-step path is unavailable ({exc!r}); steps run in Python")
            native = None
        if native is None and self._native is not None:
            NativeIO.detach(binary)
        self._native = native

    def load_model_state(self, state: dict[str, Any]) -> None:
        pass

    # ---- helpers ------------------------------------------------------------------------
    @property
    def modes(self) -> tuple[tuple[int, int], ...]:
        """The modes of the build's structure."""
        return self.structure.modes

    @property
    def n_patches(self) -> int:
        """The number of patches of the build's structure."""
        return self.structure.n_patches

    def publish(self, outputs: Sequence[float]) -> None:
        """Set the Real outputs to ``outputs``, given in the order of ``output_names``."""
        values = self.values
        for name, value in zip(self.output_names, outputs, strict=True):
            values[name] = value

    def native_plan(self, step_address: int, model_address: int,
                    on_pull: Callable[[], None] | None = None,
                    on_push: Callable[[Any, Any], None] | None = None,
                    prepared_step: float = 0.0) -> NativeIO:
        """A native per-step path serving the Real inputs and outputs (declaration order):
        the model's step function (``ns_model_step``) on the structure at ``model_address``.
        """
        return NativeIO(step_address, model_address, self.value_references, self.input_names,
                        self.output_names, on_pull=on_pull, on_push=on_push,
                        prepared_step=prepared_step)

    def array(self, base: str, count: int) -> list[Any]:
        """Values of base[1] ... base[count]."""
        key = (base, count)
        names = self._array_names.get(key)
        if names is None:
            names = self._array_names[key] = [f"{base}[{k + 1}]" for k in range(count)]
        values = self.values
        return [values[n] for n in names]

    def error(self, message: str) -> None:
        """Log an error: the native front returns fmi2Error for the current call."""
        self.log(message.replace("%", "%%"), Fmi2Status.error)

    def warn(self, message: str, status: Fmi2Status = Fmi2Status.warning) -> None:
        self.log(message.replace("%", "%%"), status)

    def allowed(self, function: str) -> bool:
        """Whether ``function`` may be called in the current state; if not, log why."""
        if self.phase in ALLOWED_STATES[function]:
            return True
        # The front refuses such calls first; this check only fires without it (Windows).
        self.error(f"{function} is not allowed in state '{self.phase}' (Python slave check)")
        return False

    # ---- registration -----------------------------------------------------------------
    def _register(self, spec: VarSpec) -> None:
        # Through a weak proxy: no reference cycle, so the slave is freed as soon as pythonfmu
        # releases it (fmi2FreeInstance), not at some later garbage collection.
        me = weakref.proxy(self)
        kwargs: dict[str, Any] = {
            "causality": getattr(Fmi2Causality, spec.causality),
            "variability": getattr(Fmi2Variability, spec.variability),
            "description": spec.description,
            "getter": lambda name=spec.name: me.values[name],
        }
        if spec.causality == "parameter" or spec.variability == "constant":
            kwargs["initial"] = Fmi2Initial.exact  # (inputs must not declare initial)
        if spec.causality in ("parameter", "input"):
            kwargs["setter"] = lambda value, name=spec.name: me._set(name, value)
        self.register_variable(_KINDS[spec.kind](spec.name, **kwargs), nested=False)

    # ---- setting and getting ------------------------------------------------------------
    def _set(self, name: str, value: Any) -> None:
        """pythonfmu's setter of one variable."""
        self._set_all([(name, value)])

    def _set_all(self, pairs: list[tuple[str, Any]]) -> None:
        """Check every value of one fmi2SetXXX call, then apply all of them, or none."""
        checked = []
        for name, value in pairs:
            try:
                checked.append((name, self._checked(name, value)))
            except _Refused as exc:
                others = "" if len(pairs) == 1 else " (nor any other value of this call)"
                self.error(f"{exc}{others}")
                return
            except Exception as exc:  # never let Python errors become fmi2Fatal
                self.error(f"setting '{name}' failed: {exc!r}; no value was applied")
                return
        self._apply(checked)

    def _checked(self, name: str, value: Any) -> Any:
        """``value`` converted for ``name``, or _Refused saying why it cannot be set."""
        spec = self.spec_of[name]
        if spec.kind == "Real":
            value = float(value)
            if not math.isfinite(value):
                raise _Refused(f"{spec.causality} '{name}' must be a finite number (got "
                               f"{value!r}); the value was not applied")
        elif spec.kind == "Integer":
            value = int(value)
        else:
            value = bool(value)
        if spec.causality not in ("parameter", "input"):
            raise _Refused(f"'{name}' is an {spec.causality} and cannot be set")
        if (spec.causality == "parameter" and spec.variability != "tunable"
                and self.phase not in (INSTANTIATED, INITIALIZATION)):
            raise _Refused(f"parameter '{name}' is fixed after initialization; set it before "
                           "fmi2ExitInitializationMode (or fmi2Reset the instance)")
        if spec.causality == "parameter":
            problem = self.check(name, value)
            if problem:
                raise _Refused(problem)
        return value

    def _apply(self, changes: list[tuple[str, Any]]) -> None:
        """Apply checked values together; a parameter the model refuses undoes all of them."""
        old = {name: self.values[name] for name, _ in changes}
        self.values.update(changes)
        if self.phase != STEP_COMPLETE:
            return
        tuned = [name for name, _ in changes if self.spec_of[name].causality == "parameter"]
        for k, name in enumerate(tuned):
            try:
                self.retune(name)
            except Exception as exc:
                self.values.update(old)
                for done in tuned[:k]:  # the model back to the old values
                    self.retune(done)
                if isinstance(exc, ValueError):
                    self.error(f"{exc}; the value was not applied")
                else:  # a bug: keep the instance consistent and say so
                    self.error(f"applying '{name}' failed; the value was not applied:\n"
                               + traceback.format_exc())
                return

    def _each(self, vrs: list[int], values: list[Any] | None, kind: str) -> list[Any]:
        out: list[Any] = []
        pairs: list[tuple[str, Any]] = []
        for k, vr in enumerate(vrs):
            var = self.vars.get(vr)
            if var is None or self.spec_of[var.name].kind != kind:
                self.error(f"value reference {vr} is not a variable of type {kind}"
                           + ("" if values is None else "; no value was applied"))
                if values is not None:
                    return out
                out.append(_PY_TYPES[kind]())
                continue
            if values is None:
                out.append(self.values[var.name])
            else:
                pairs.append((var.name, values[k]))
        if values is not None:
            self._set_all(pairs)
        return out

    @_native_synced
    def get_real(self, vrs: list[int]) -> list[float]:
        if self.phase not in _GET_STATES and not self.allowed("fmi2GetReal"):
            return [0.0 for _ in vrs]
        # Hot path (every output, every step): plain lookups; anything odd takes _each.
        names, values = self._real_names, self.values
        try:
            return [values[names[vr]] for vr in vrs]
        except (KeyError, IndexError, TypeError):
            return self._each(vrs, None, "Real")

    @_native_synced
    def get_integer(self, vrs: list[int]) -> list[int]:
        if not self.allowed("fmi2GetInteger"):
            return [0 for _ in vrs]
        return self._each(vrs, None, "Integer")

    @_native_synced
    def get_boolean(self, vrs: list[int]) -> list[bool]:
        if not self.allowed("fmi2GetBoolean"):
            return [False for _ in vrs]
        return self._each(vrs, None, "Boolean")

    @_native_synced
    def set_real(self, vrs: list[int], values: list[float]) -> None:
        if self.phase not in _SET_STATES and not self.allowed("fmi2SetReal"):
            return
        # Hot path (inputs, every step): finite Reals go straight into the table.
        inputs, table = self._real_inputs, self.values
        if all(vr in inputs for vr in vrs):
            floats = [float(v) for v in values]
            for vr, value in zip(vrs, floats, strict=True):
                if value - value != 0.0:  # NaN or infinite: all or nothing
                    others = "" if len(vrs) == 1 else " (nor any other value of this call)"
                    self.error(f"input '{inputs[vr]}' must be a finite number (got {value!r}); "
                               f"the value was not applied{others}")
                    return
            for vr, value in zip(vrs, floats, strict=True):
                table[inputs[vr]] = value
            return
        self._each(vrs, values, "Real")

    @_native_synced
    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        if self.allowed("fmi2SetInteger"):
            self._each(vrs, values, "Integer")

    @_native_synced
    def set_boolean(self, vrs: list[int], values: list[bool]) -> None:
        if self.allowed("fmi2SetBoolean"):
            self._each(vrs, values, "Boolean")

    def set_string(self, vrs: list[int], values: list[str]) -> None:
        if self.allowed("fmi2SetString"):
            self.error("this FMU has no String variables")

    def get_string(self, vrs: list[int]) -> list[str]:
        if self.allowed("fmi2GetString"):
            self.error("this FMU has no String variables")
        return ["" for _ in vrs]

    # ---- life cycle ---------------------------------------------------------------------
    @_native_synced
    def setup_experiment(self, start_time: float, stop_time: float | None,
                         tolerance: float | None) -> None:
        if self.allowed("fmi2SetupExperiment"):
            self.time = float(start_time)

    def enter_initialization_mode(self) -> None:
        if self.allowed("fmi2EnterInitializationMode"):
            self.phase = INITIALIZATION

    def exit_initialization_mode(self) -> None:
        if not self.allowed("fmi2ExitInitializationMode"):
            return
        try:
            self.build()
        except ValueError as exc:
            self.error(f"invalid parameters: {exc}")
            return
        except Exception:  # a bug, but the host must survive it
            self.error("building the model failed:\n" + traceback.format_exc())
            return
        problem = self._non_finite_outputs()
        if problem:
            self.error(f"invalid parameters: {problem}")
            return
        self.phase = STEP_COMPLETE
        self._native_attach()

    def _non_finite_outputs(self) -> str | None:
        """A message naming the non-finite outputs and the parameters set, or None."""
        bad = [s.name for s in self.specs if s.causality == "output" and s.kind == "Real"
               and not math.isfinite(self.values[s.name])]
        if not bad:
            return None
        changed = [f"{s.name} = {self.values[s.name]!r}" for s in self.specs
                   if s.causality == "parameter" and self.values[s.name] != s.start]
        return (f"the outputs {', '.join(bad[:4])} are not finite after initialization; the "
                f"parameters set away from their defaults: {', '.join(changed) or 'none'}")

    @_native_synced
    def do_step(self, current_time: float, step_size: float) -> bool:
        if not self.allowed("fmi2DoStep"):
            return False
        if not (math.isfinite(step_size) and step_size > 0):
            self.error(f"communication step size must be > 0 and finite (got {step_size!r})")
            return False
        if step_size > self.max_step_size:  # the host may retry with shorter steps
            self.phase = STEP_FAILED
            self.warn(f"communication step size {step_size!r} s is longer than this FMU's "
                      f"limit of {self.max_step_size:g} s; nothing was done", Fmi2Status.discard)
            return False
        if abs(current_time - self.time) > 1e-9 * max(1.0, abs(self.time)):
            self.error(f"fmi2DoStep: currentCommunicationPoint {current_time!r} differs from "
                       f"this FMU's time {self.time!r}; nothing was done")
            return False
        try:
            problem = self.step(current_time, step_size)
        except Exception:  # the model may be inconsistent now: state error (see fmu_front.c)
            self.phase = ERROR
            self.error("the step failed:\n" + traceback.format_exc())
            return False
        if problem:
            self.phase = STEP_FAILED
            self.warn(problem, Fmi2Status.discard)
            return False
        self.time = current_time + step_size
        return True

    @_native_synced
    def terminate(self) -> None:
        if self.allowed("fmi2Terminate"):
            self.phase = TERMINATED

    # ---- FMU state ----------------------------------------------------------------------
    def _model_built(self) -> bool:
        return self.phase not in (INSTANTIATED, INITIALIZATION)

    @_native_synced
    def _get_fmu_state(self) -> dict[str, Any]:
        # The key order is part of the format (STATE_KEYS): the front checks its header's
        # phase and time against the first two.
        return {"phase": self.phase, "time": self.time, "values": dict(self.values),
                "model": self.model_state() if self._model_built() else {}}

    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        # All or nothing: whatever fails, the instance is left exactly as it was (the model is
        # rebuilt into new objects, so the attributes saved here are the old instance).
        before = dict(self.__dict__)
        try:
            self._check_state(state)
            self.values = dict(state["values"])
            self.phase = state["phase"]
            self.time = float(state["time"])
            if self._model_built():
                self.build()
                self.load_model_state(state["model"])
            self._native_attach()
        except Exception as exc:
            self.__dict__.clear()
            self.__dict__.update(before)
            self.error(f"the FMU state was not restored ({exc}); the instance is unchanged")

    def _check_state(self, state: Any) -> None:
        """Raise ValueError unless ``state`` is a complete state of this FMU."""
        if not isinstance(state, dict) or tuple(state) != STATE_KEYS:
            raise ValueError(state.get("invalid", "not a state of this FMU")
                             if isinstance(state, dict) else "not a state of this FMU")
        values = state["values"]
        if not isinstance(values, dict) or set(values) != set(self.values):
            raise ValueError("its variables are not this FMU's")
        for name, value in values.items():
            kind = self.spec_of[name].kind
            if kind == "Real" and not (isinstance(value, float) and math.isfinite(value)):
                raise ValueError(f"'{name}' = {value!r} is not a finite number")
            if kind == "Integer" and (isinstance(value, bool) or not isinstance(value, int)):
                raise ValueError(f"'{name}' = {value!r} is not an integer")
            if kind == "Boolean" and not isinstance(value, bool):
                raise ValueError(f"'{name}' = {value!r} is not a Boolean")
        if state["phase"] not in ANY_STATE:
            raise ValueError(f"unknown state {state['phase']!r}")
        time = state["time"]
        if not (isinstance(time, float) and math.isfinite(time)):
            raise ValueError(f"time {time!r} is not a finite number")
        if not isinstance(state["model"], dict):
            raise ValueError("its model state is not a table")
        if not _all_finite(state["model"]):  # a step never leaves a non-finite model state
            raise ValueError("its model state is not finite")

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        # repr-based JSON floats round-trip exactly, so a restored run is bit-identical.
        return json.dumps(state).encode("utf-8")

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        # Never raise (pythonfmu would return fmi2Fatal): bytes that are no state become a
        # marker that _set_fmu_state refuses with a message.
        if len(state) > MAX_STATE_BYTES:
            return {"invalid": f"the bytes are not a state (over {MAX_STATE_BYTES} bytes)"}
        if _nesting_depth(state) > MAX_STATE_DEPTH:
            return {"invalid": "the bytes are not a state (nested deeper than "
                               f"{MAX_STATE_DEPTH} levels)"}
        try:
            loaded = json.loads(state.decode("utf-8"), object_pairs_hook=_unique_keys)
        except (UnicodeDecodeError, ValueError, RecursionError) as exc:
            return {"invalid": f"the bytes are not a state ({exc})"}
        return loaded if isinstance(loaded, dict) else {"invalid": "the bytes are not a state"}
