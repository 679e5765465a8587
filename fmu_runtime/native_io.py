"""The Python half of the FMUs' native per-step path (``native/native_step.h``).

A slave whose model has a kernel builds a ``NativeIO`` when its model is built: the plan
structure the front steps with, a value buffer for the FMU's inputs and outputs, its time and
flags. ``attach`` hands the plan to the front (only possible during a call the front forwards,
and only with this project's front); from then on fmi2DoStep and the inputs' and outputs'
fmi2SetReal/fmi2GetReal never enter Python. Every call that still does first pulls the
buffer back into the slave's value table (``pull``, when the front changed it) and afterwards
pushes the table into the buffer (``push``), so both halves always agree.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from . import kernel

ATTACH_SYMBOL = "smartplate_native_attach"

PlanStruct = kernel.structure(Path(__file__).resolve().parent / "native" / "native_step.h",
                              "ns_plan")
"""The plan the front steps with (``ns_plan``, read from its header)."""


_fronts: dict[Path, Any] = {}


def _attach_function(binary: Path) -> Any:
    """The front's attach function in ``binary`` (None without this project's front)."""
    if binary not in _fronts:
        function = None
        if binary.exists():
            try:
                function = getattr(ctypes.CDLL(str(binary)), ATTACH_SYMBOL)
                function.argtypes, function.restype = [ctypes.c_void_p], ctypes.c_int
            except (OSError, AttributeError):
                function = None
        _fronts[binary] = function
    return _fronts[binary]


class NativeIO:
    """A plan for the front plus the buffers it points to."""

    def __init__(self, step_address: int, model_address: int, vr_of: dict[str, int],
                 inputs: Sequence[str], outputs: Sequence[str],
                 on_pull: Callable[[], None] | None = None,
                 on_push: Callable[[Any, kernel.Bound], None] | None = None,
                 prepared_step: float = 0.0) -> None:
        self.names = [*inputs, *outputs]
        self.bound = bound = kernel.Bound(PlanStruct())
        plan = self.plan = bound.struct
        plan.step, plan.model = step_address, model_address
        plan.n_inputs, plan.n_outputs = len(inputs), len(outputs)
        self.io = bound.set_array("io", np.zeros(len(self.names)))
        io_of_vr = np.full(max(vr_of.values()) + 1, -1, dtype=np.int32)
        for index, name in enumerate(self.names):
            io_of_vr[vr_of[name]] = index
        bound.set_array("io_of_vr", io_of_vr)
        plan.n_vr = len(io_of_vr)
        self.time = bound.set_array("time", np.zeros(1))
        self.dirty = bound.set_array("dirty", np.zeros(1, dtype=np.int32))
        self.step_failed = bound.set_array("step_failed", np.zeros(1, dtype=np.int32))
        plan.prepared_step = prepared_step  # (0: any step size; see native_step.h)
        self._on_pull, self._on_push = on_pull, on_push

    def attach(self, binary: Path) -> bool:
        """Hand the plan to the front of ``binary``; False when there is none to take it."""
        function = _attach_function(binary)
        return function is not None and function(self.bound.address) == 0

    @staticmethod
    def detach(binary: Path) -> None:
        function = _attach_function(binary)
        if function is not None:
            function(None)

    def pull(self, values: dict[str, Any]) -> tuple[float, bool]:
        """Buffer -> value table; returns (time, whether the front discarded a step)."""
        for name, value in zip(self.names, self.io.tolist(), strict=True):
            values[name] = value
        failed = bool(self.step_failed[0])
        self.step_failed[0] = 0
        self.dirty[0] = 0
        if self._on_pull is not None:
            self._on_pull()
        return float(self.time[0]), failed

    def push(self, values: dict[str, Any], time: float) -> None:
        """Value table -> buffer, and the plan's pointers to arrays the model replaced."""
        self.io[:] = [values[name] for name in self.names]
        self.time[0] = time
        if self._on_push is not None:
            self._on_push(self.plan, self.bound)
