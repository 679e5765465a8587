"""One FMI 2.0 Co-Simulation instance through fmpy, addressed by variable names.

``model_description`` reads an FMU's model description once per version of the file;
``FmuInstance`` loads an FMU (extracting it once per path and process), instantiates it with a
logger that keeps every message, and offers typed set/get by name. Calls that fail raise
``FmuError`` carrying the FMI function, the status and the messages the FMU logged during the
call, so a caller can say which FMU failed and why.
"""

from __future__ import annotations

import atexit
import shutil
import sys
import tempfile
from ctypes import byref
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
)
from fmpy.logging import addLoggerProxy

STATUS_NAMES = {0: "OK", 1: "Warning", 2: "Discard", 3: "Error", 4: "Fatal", 5: "Pending"}
FATAL = 4

_extracted: dict[tuple[Path, int, int], tuple[Any, str]] = {}
_descriptions: dict[tuple[Path, int, int], Any] = {}  # by (path, size, mtime)
_tmp_root: Path | None = None

# fmpy's printf-formatting logger proxy keeps ONE target logger per process (the last one
# registered), so every instance shares one callback that routes messages by instance name.
_by_name: dict[str, FmuInstance] = {}


def _dispatch(env: Any, instance: bytes, status: int, category: bytes, message: bytes) -> None:
    name = (instance or b"").decode(errors="replace")
    inst = _by_name.get(name)
    text = (message or b"").decode(errors="replace")
    if inst is None:
        print(f"[{STATUS_NAMES.get(status, status)}] {name}: {text}", file=sys.stderr)
        return
    inst.log.append(LogMessage(int(status), (category or b"").decode(errors="replace"), text))


_logger = fmi2CallbackLoggerTYPE(_dispatch)
_callbacks = fmi2CallbackFunctions()


def _shared_callbacks() -> fmi2CallbackFunctions:
    """The process-wide callbacks, (re)claiming fmpy's proxy for our dispatcher."""
    _callbacks.logger = _logger
    _callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    _callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    addLoggerProxy(byref(_callbacks))  # formats printf-style messages, then calls _dispatch
    return _callbacks


def _cleanup() -> None:
    if _tmp_root is not None:
        shutil.rmtree(_tmp_root, ignore_errors=True)


def model_description(path: str | Path) -> Any:
    """fmpy's model description of an FMI 2.0 Co-Simulation FMU, read once per version of the
    file (its path, size and modification time: a rebuilt FMU is read again), not extracted.
    """
    return _description(_version(path))


def _description(version: tuple[Path, int, int]) -> Any:
    key = version[0]
    md = _descriptions.get(version)
    if md is None:
        try:
            md = read_model_description(str(key))
        except Exception as exc:  # fmpy raises several kinds for a file that is no FMU
            reason = "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())
            raise FmuFileError(f"{key} is not a readable FMU ({type(exc).__name__}: {reason})") \
                from exc
        if md.coSimulation is None:
            raise FmuFileError(f"{key} has no Co-Simulation interface (a Model Exchange FMU?); "
                               "this master runs FMI 2.0 Co-Simulation FMUs")
        _descriptions[version] = md
    return md


def _version(path: str | Path) -> tuple[Path, int, int]:
    """(resolved path, size, modification time) of an FMU file: what identifies one build."""
    key = Path(path).resolve()
    try:
        stat = key.stat()
    except OSError:
        stat = None
    if stat is None or not key.is_file():
        raise FmuFileError(f"no FMU at {key}")
    return key, stat.st_size, stat.st_mtime_ns


def load(path: str | Path) -> tuple[Any, str]:
    """(model description, unzip directory) of an FMU, extracted once per version of the file
    (a rebuilt FMU is extracted again).
    """
    global _tmp_root
    key = _version(path)
    if key not in _extracted:
        md = _description(key)  # the same version as the extraction's key
        if _tmp_root is None:
            _tmp_root = Path(tempfile.mkdtemp(prefix="cosim_fmus_"))
            atexit.register(_cleanup)
        target = _tmp_root / f"{md.coSimulation.modelIdentifier}_{len(_extracted)}"
        _extracted[key] = (md, extract(str(key[0]), unzipdir=str(target)))
    return _extracted[key]


def access_type(kind: str) -> str:
    """The FMI type a variable is read and written as: an Enumeration is an Integer (2.2.7)."""
    return "Integer" if kind == "Enumeration" else kind


@dataclass
class LogMessage:
    status: int
    category: str
    message: str

    def __str__(self) -> str:
        return f"[{STATUS_NAMES.get(self.status, self.status)}] {self.message}"


class FmuFileError(ValueError):
    """A path that is not a usable FMI 2.0 Co-Simulation FMU (missing, no zip, no CS)."""


class FmuError(RuntimeError):
    """An FMI call failed; ``messages`` are what the FMU logged during the call."""

    def __init__(self, instance: str, function: str, status: int,
                 messages: list[LogMessage]) -> None:
        self.instance, self.function, self.status = instance, function, status
        self.messages = messages
        text = "; ".join(m.message for m in messages) or "no message logged"
        super().__init__(f"{instance}: {function} returned {STATUS_NAMES.get(status, status)}: "
                         f"{text}")

    @property
    def discard(self) -> bool:
        return self.status == 2


class FmuInstance:
    """An instantiated FMI 2.0 Co-Simulation FMU with name-based access."""

    def __init__(self, path: str | Path, name: str | None = None,
                 logging_on: bool = False) -> None:
        self.path = Path(path)
        md, unzip_dir = load(self.path)
        self.model_description = md
        base = name or md.coSimulation.modelIdentifier
        self.name, k = base, 1
        while self.name in _by_name:  # instance names route log messages: keep them unique
            k += 1
            self.name = f"{base}#{k}"
        self.variables = {v.name: v for v in md.modelVariables}
        self.log: list[LogMessage] = []
        self._mark = 0
        self.alive = False
        self.fatal = False  # the FMU returned fmi2Fatal: no further call into it
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip_dir,
                               modelIdentifier=md.coSimulation.modelIdentifier,
                               instanceName=self.name)
        _by_name[self.name] = self
        try:
            self._call("fmi2Instantiate", self.slave.instantiate, callbacks=_shared_callbacks(),
                       loggingOn=logging_on)
        except FmuError:
            _by_name.pop(self.name, None)
            self.slave.freeLibrary()
            raise
        self.alive = True

    def _call(self, function: str, method: Any, *args: Any, **kwargs: Any) -> Any:
        self.begin_call()
        try:
            return method(*args, **kwargs)
        except FMICallException as exc:
            raise self.call_failed(function, int(exc.status)) from exc
        except Exception as exc:  # fmpy raises a plain Exception when instantiation fails
            raise self.call_failed(function, 3) from exc

    # For callers that use the raw C functions (the master's inner loop): mark the log before
    # a call, and turn a bad status into an FmuError with the messages logged since the mark.
    def c_function(self, name: str) -> Any:
        """The FMU's C function ``name`` (fmpy has set its argument types: no conversion per
        call); its first argument is ``component``.
        """
        return getattr(self.slave.dll, name)

    @property
    def component(self) -> Any:
        """The fmi2Component of this instance, for ``c_function``."""
        return self.slave.component

    def begin_call(self) -> None:
        """Mark the start of a call: its messages are the ones logged from here on."""
        self._mark = len(self.log)

    def call_failed(self, function: str, status: int) -> FmuError:
        """The error for a call begun with ``begin_call`` that returned ``status``."""
        if status == FATAL:
            self.fatal = True
        return FmuError(self.name, function, status, self.log[self._mark:])

    # ---- variables ---------------------------------------------------------------------------
    def vr(self, name: str) -> int:
        try:
            return self.variables[name].valueReference
        except KeyError:
            raise KeyError(f"{self.name} has no variable '{name}'") from None

    def set(self, **values: Any) -> None:
        """Set variables by name (use ``set_values`` for names like ``v_act[1]``)."""
        self.set_values(values)

    def set_values(self, values: dict[str, Any]) -> None:
        by_type: dict[str, tuple[list[int], list[Any]]] = {}
        for name, value in values.items():
            var = self.variables.get(name)
            if var is None:
                raise KeyError(f"{self.name} has no variable '{name}'")
            refs, vals = by_type.setdefault(access_type(var.type), ([], []))
            refs.append(var.valueReference)
            vals.append(value)
        for kind, (refs, vals) in by_type.items():
            method = {"Real": self.slave.setReal, "Integer": self.slave.setInteger,
                      "Boolean": self.slave.setBoolean, "String": self.slave.setString}[kind]
            if kind == "String":
                vals = [str(v).encode() for v in vals]
            self._call(f"fmi2Set{kind}", method, refs, vals)

    def get(self, *names: str) -> list[Any]:
        out: list[Any] = []
        for name in names:
            var = self.variables.get(name)
            if var is None:
                raise KeyError(f"{self.name} has no variable '{name}'")
            kind = access_type(var.type)
            method = {"Real": self.slave.getReal, "Integer": self.slave.getInteger,
                      "Boolean": self.slave.getBoolean, "String": self.slave.getString}[kind]
            out.append(self._call(f"fmi2Get{kind}", method, [var.valueReference])[0])
        return out

    def get_reals(self, refs: list[int]) -> list[float]:
        return self._call("fmi2GetReal", self.slave.getReal, refs)

    def set_reals(self, refs: list[int], values: list[float]) -> None:
        self._call("fmi2SetReal", self.slave.setReal, refs, values)

    # ---- life cycle ---------------------------------------------------------------------------
    def initialize(self, start_time: float = 0.0, stop_time: float | None = None,
                   parameters: dict[str, Any] | None = None) -> None:
        """Set up the experiment, set ``parameters`` in initialization mode and leave it."""
        self.enter_initialization(start_time, stop_time)
        if parameters:
            self.set_values(parameters)
        self.exit_initialization()

    def enter_initialization(self, start_time: float = 0.0,
                             stop_time: float | None = None) -> None:
        """fmi2SetupExperiment and fmi2EnterInitializationMode."""
        self._call("fmi2SetupExperiment", self.slave.setupExperiment, startTime=start_time,
                   stopTime=stop_time)
        self._call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)

    def exit_initialization(self) -> None:
        """fmi2ExitInitializationMode: the FMU checks its parameters and builds its model."""
        self._call("fmi2ExitInitializationMode", self.slave.exitInitializationMode)

    def do_step(self, t: float, h: float) -> None:
        self._call("fmi2DoStep", self.slave.doStep, t, h)

    def get_state(self) -> Any:
        return self._call("fmi2GetFMUstate", self.slave.getFMUstate)

    def set_state(self, state: Any) -> None:
        self._call("fmi2SetFMUstate", self.slave.setFMUstate, state)

    def serialize_state(self, state: Any) -> bytes:
        return bytes(self._call("fmi2SerializeFMUstate", self.slave.serializeFMUstate, state))

    def deserialize_state(self, data: bytes, reuse: Any = None) -> Any:
        """The state of these bytes; ``reuse``: a state of this instance it replaces."""
        return self._call("fmi2DeSerializeFMUstate", self.slave.deSerializeFMUstate, data,
                          reuse)

    def free_state(self, state: Any) -> None:
        self._call("fmi2FreeFMUstate", self.slave.freeFMUstate, state)

    def reset(self) -> None:
        self._call("fmi2Reset", self.slave.reset)

    def terminate(self) -> None:
        self._call("fmi2Terminate", self.slave.terminate)

    def free(self) -> None:
        """Terminate if possible and free the instance; safe to call more than once. After
        fmi2Fatal no function of the FMU may be called any more (FMI 2.0, section 2.1.3), not
        even fmi2FreeInstance: the instance is left allocated (freeing it is where pythonfmu
        0.7 reads memory it has released after a Python exception, which corrupts the host's
        heap).
        """
        if not self.alive:
            return
        self.alive = False
        if self.fatal:
            _by_name.pop(self.name, None)
            return
        try:
            self.slave.terminate()
        except Exception:  # not allowed in every state; freeing is what matters
            pass
        self.slave.freeInstance()
        _by_name.pop(self.name, None)

    def __enter__(self) -> FmuInstance:
        return self

    def __exit__(self, *exc: object) -> None:
        self.free()


def validate(path: str | Path) -> list[str]:
    """fmpy's checks of an FMU's model description: the problems found (none: valid)."""
    from fmpy.validation import validate_fmu

    return list(validate_fmu(str(path)))
