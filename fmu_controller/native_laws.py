"""A law's per-step work in the native kernel (``sk_controller_step``), bound by the law itself.

A law that the kernel can run says how in ``to_kernel()``: a ``KernelBinding`` that names the
kernel's law (``LAW_IDS``) and lists what the kernel reads and writes, by the law's own public
attribute names. This module knows no law class: it fills the kernel's shared structure
(``sk_controller``) with the parts every law shares (the estimator, the force-to-voltage map,
the voltage limits), the kernel law's own structure (``LAW_STRUCTS``) with what the binding
lists, and keeps both sides in step. The numpy law stays the
reference the kernel is tested against (``tests/test_native_kernel.py``), and a law without a
binding runs its numpy ``step``.

``native_law(controller)`` honours a binding only where it describes the law that runs: the
class that defines ``to_kernel`` must be the one defining ``command``, ``adapt`` and
``voltages``, or a subclass of it, so a subclass that changes the law without a binding of its
own runs its numpy step. Everything but the step stays in Python: the discretizations
(``KernelBinding.for_step``, recomputed when the step size changes), the gains, the state save
and restore. State arrays the kernel advances (``shared``) are copied into the kernel's buffer
and the law's attribute rebound to that buffer before a step whenever the Python side replaced
them (a reset, a restored state); the slew limit's previous voltages are the law's ``last.v``.
"""

from __future__ import annotations

import ctypes
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from fmu_runtime import kernel

from .estimator import LowPassedEstimator, ModalEstimator

if TYPE_CHECKING:
    from .laws import ModalController

HEADER = Path(__file__).resolve().parent / "native" / "law_kernel.h"
LAW_STRUCTS = {"vvec": "sk_fat", "fbl": "sk_fat", "bsc": "sk_fat", "dvf": "sk_velocity",
               "dob": "sk_velocity", "ppf": "sk_ppf", "linear": "sk_linear",
               "fxlms": "sk_fxlms"}
"""Each kernel law's own structure (law_kernel.h), which sk_controller.law_state points at."""
KERNEL = kernel.ModelKernel(
    "law_kernel", HEADER, "sk_controller",
    ("sk_controller", "sk_fat", "sk_velocity", "sk_ppf", "sk_linear", "sk_fxlms"),
    {"sk_controller_step": ([ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                             ctypes.c_void_p], ctypes.c_int)})
"""The laws' kernel (``native/law_kernel.h``); ``KERNEL.library()`` is None where the numpy
laws run. Its structures are read from the header, the one place they are declared."""
SOURCES = (HEADER.with_suffix(".c"), HEADER,
           *(HEADER.parent / f"kernel_{family}.c"
             for family in ("fat", "velocity", "ppf", "linear", "fxlms")))
"""What the kernel is compiled from (into an FMU's binary, cosim.build): the shared step and
each law family's part."""
ControllerStruct = KERNEL.structs["sk_controller"]
CONTROLLER_FIELDS = frozenset(name for name, _ in ControllerStruct._fields_)
"""The field names of the kernel's shared controller structure."""
LAW_IDS = {name.removeprefix("SK_LAW_").lower(): value
           for name, value in kernel.header_constants(HEADER).items()
           if name.startswith("SK_LAW_")}
"""The kernel's laws (SK_LAW_* in law_kernel.h); a law names its own in ``to_kernel``."""
NATIVE_STEP = "sk_controller_native_step"
"""A law's step on an FMU's value buffer (ns_model_step, fmu_runtime's native_step.h)."""

@dataclass
class KernelBinding:
    """What a law hands the kernel (``ModalController.to_kernel``); attribute names are the
    law's, field names those of the kernel's structures (``law_kernel.h``: ``sk_controller``,
    shared by every law, else the law's own, ``LAW_STRUCTS``).

    * ``law``: the kernel's law, a key of ``LAW_IDS``;
    * ``scalars``: structure fields set once (gains);
    * ``arrays``: constant arrays, copied once;
    * ``shared``: (attribute, field) state the kernel advances in place;
    * ``inputs``: (attribute, field) arrays the kernel only reads that the law may replace
      between steps (copied in when replaced);
    * ``flags``: (attribute, field) Booleans both sides read and write (an int32 field);
    * ``live``: (attribute, field) scalars read again before every step (an instance may
      override a class default);
    * ``for_step``: fields that depend on the step size h, recomputed when h changes.
    """

    law: str
    scalars: dict[str, float | int] = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    shared: tuple[tuple[str, str], ...] = ()
    inputs: tuple[tuple[str, str], ...] = ()
    flags: tuple[tuple[str, str], ...] = ()
    live: tuple[tuple[str, str], ...] = ()
    for_step: Callable[[float], dict[str, Any]] | None = None


def _definer(cls: type, name: str) -> type | None:
    return next((k for k in cls.__mro__ if name in vars(k)), None)


def binding_of(controller: ModalController) -> KernelBinding | None:
    """The law's binding if it describes the law that runs (module docstring), else None."""
    cls = type(controller)
    owner = _definer(cls, "to_kernel")
    if owner is None:
        return None
    for hook in ("command", "adapt", "voltages"):
        definer = _definer(cls, hook)
        if definer is not None and not issubclass(owner, definer):
            return None
    return controller.to_kernel()


def native_law(controller: ModalController) -> NativeLaw | None:
    """The kernel of a law with a binding, or None (no binding, or no kernel built)."""
    lib = KERNEL.library()
    # the kernel has the per-mode estimator and the low-passed ones' step as matrices
    known = isinstance(controller.estimator, ModalEstimator | LowPassedEstimator)
    binding = binding_of(controller) if lib is not None and known else None
    if binding is None:
        return None
    return NativeLaw(controller, binding, lib)


class NativeLaw:
    """One controller's kernel structures (the shared one and its law's) and buffers; ``step``
    replaces the numpy step.
    """

    def __init__(self, controller: ModalController, binding: KernelBinding, lib: Any) -> None:
        # The controller holds this object: a weak link back, so neither waits for the GC.
        self.controller = weakref.proxy(controller)
        self.binding = binding
        self._step = lib.sk_controller_step
        c = controller
        n, p = c.n_modes, c.n_patches
        bound = self.bound = kernel.Bound(ControllerStruct())
        s = bound.struct
        if binding.law not in LAW_IDS:
            raise ValueError(f"{type(c).__qualname__}.to_kernel names the kernel law "
                             f"{binding.law!r}; the kernel has {sorted(LAW_IDS)}")
        # the law's own structure, beside the shared one
        self.law_bound = kernel.Bound(KERNEL.structs[LAW_STRUCTS[binding.law]]())
        self._holders: dict[str, kernel.Bound] = {}  # field -> structure, as looked up
        s.law, s.law_state = LAW_IDS[binding.law], self.law_bound.address
        s.n, s.n_patches = n, p
        bound.set_array("est_filter", kernel.doubles(c.estimator.filter))
        bound.set_array("force_to_voltage", kernel.doubles(c.force_to_voltage))
        bound.set_array("actuator", kernel.doubles(c.actuator))
        s.v_limit, s.slew_rate = c.v_limit, c.gains.slew_rate
        self.v_previous = bound.set_array("v_previous", np.zeros(p))
        self.has_previous = bound.set_array("has_previous", np.zeros(1, dtype=np.int32))
        self._published_v: np.ndarray | None = None  # the last.v the kernel wrote
        self.predicted = bound.set_array("est_predicted", np.zeros((n, 3)))
        self.current = bound.set_array("est_current", np.zeros((n, 3)))
        self.started = bound.set_array("est_started", np.zeros(1, dtype=np.int32))
        estimator = c.estimator
        self.flat = isinstance(estimator, LowPassedEstimator)
        if self.flat:  # its state vectors, shared as the law's arrays are
            s.est_flat, s.flat_states = 1, estimator.n_states
            s.flat_lowpass = estimator.n_lowpass
            self.flat_predicted = bound.set_array("flat_predicted", np.zeros(estimator.n_states))
            self.flat_corrected = bound.set_array("flat_corrected", np.zeros(estimator.n_states))
            self.flat_lowpass = bound.set_array("flat_lowpass_state",
                                                np.zeros(max(estimator.n_lowpass, 1)))
            # (the signals it is corrected by: N modal or P sensor ones)
            bound.set_array("flat_work", np.zeros(p + max(n, p) + estimator.n_lowpass))
        self.v = bound.set_array("v", np.zeros(p))
        bound.set_array("u_desired", np.zeros(n))
        self.u_applied = bound.set_array("u_applied", np.zeros(n))
        self.saturated = bound.set_array("saturated", np.zeros(1, dtype=np.int32))
        bound.set_array("work", np.zeros(7 * n + n * n + p))
        # Every other array field points at a one-element dummy until set (here, or at the first
        # step): the kernel never reads another law's fields, and none is ever NULL.
        for struct in (bound, self.law_bound):
            for name, dtype in kernel.array_fields(type(struct.struct)).items():
                if name not in struct.arrays:
                    struct.set_array(name, np.zeros(1, dtype=dtype))
        for name, value in binding.scalars.items():
            self._set_scalar(name, value)
        for name, array in binding.arrays.items():
            self._set_array(name, kernel.doubles(array))
        for attribute, name in (*binding.shared, *binding.inputs):
            self._set_array(name, kernel.doubles(getattr(c, attribute)))
        self._flags = {name: self._set_array(name, np.zeros(1, dtype=np.int32))
                       for _, name in binding.flags}
        # the arrays last copied in, held so that a replaced one is told apart by identity
        self._inputs_seen: dict[str, np.ndarray] = {}
        self._est_dt = -1.0

    def _holder(self, name: str) -> kernel.Bound:
        """The structure with the field ``name``: the shared one, else the law's."""
        holder = self._holders.get(name)
        if holder is None:
            law = self.law_bound
            if name in CONTROLLER_FIELDS:
                holder = self.bound
            elif name in {field for field, _ in type(law.struct)._fields_}:
                holder = law
            else:
                raise ValueError(f"the kernel's structures sk_controller and "
                                 f"{type(law.struct).__name__} have no field {name!r}")
            self._holders[name] = holder
        return holder

    def _set_scalar(self, name: str, value: float | int) -> None:
        setattr(self._holder(name).struct, name, value)

    def _set_array(self, name: str, array: np.ndarray) -> np.ndarray:
        return self._holder(name).set_array(name, array)

    def _prepare(self, h: float) -> None:
        """Discretizations for h, and state the Python side replaced, into the kernel."""
        c: Any = self.controller
        bound, binding = self.bound, self.binding
        estimator = c.estimator
        if h != self._est_dt:
            # (until every discretization for h is in place: one that fails leaves the kernel
            # to be prepared again, whatever the next step size)
            self._est_dt = -1.0
            if self.flat:
                m = estimator.step_matrices(h)
                for name in ("fa", "fb", "fc", "fd", "start_lowpass", "start_state", "W", "H",
                             "G"):
                    bound.set_array(f"flat_{name}", kernel.doubles(getattr(m, name)))
                bound.set_array("flat_phi", kernel.doubles(m.Phi))
                bound.set_array("flat_gamma", kernel.doubles(m.Gamma))
                bound.set_array("flat_pick", np.ascontiguousarray(m.pick, dtype=np.int32))
                self.bound.struct.flat_voltage_input = int(m.voltage_input)
                self.bound.struct.flat_observed = m.W.shape[0]
            else:
                phi, gamma, gain = estimator.discrete_model(h)
                bound.set_array("est_gain", kernel.doubles(gain))
                bound.set_array("est_phi", kernel.doubles(phi))
                bound.set_array("est_gamma", kernel.doubles(gamma))
            if binding.for_step is not None:
                for name, value in binding.for_step(h).items():
                    if isinstance(value, np.ndarray):
                        self._set_array(name, kernel.doubles(value))
                    else:
                        self._set_scalar(name, value)
            self._est_dt = h
        if self.flat:
            if estimator.predicted_state is not self.flat_predicted:
                self.flat_predicted[:] = estimator.predicted_state
                estimator.predicted_state = self.flat_predicted
            if estimator.n_lowpass and estimator.lowpass_state is not self.flat_lowpass:
                self.flat_lowpass[:] = estimator.lowpass_state
                estimator.lowpass_state = self.flat_lowpass
        elif estimator.predicted is not self.predicted:
            self.predicted[:] = estimator.predicted
            estimator.predicted = self.predicted
        self.started[0] = estimator.started
        for attribute, name in binding.shared:
            value = getattr(c, attribute)
            buffer = self._holder(name).arrays[name]
            if value is not buffer:
                buffer[...] = value
                setattr(c, attribute, buffer)
        for attribute, name in binding.inputs:
            value = getattr(c, attribute)
            if self._inputs_seen.get(name) is not value:
                self._inputs_seen[name] = value
                self._set_array(name, kernel.doubles(value))
        for attribute, name in binding.flags:
            self._flags[name][0] = bool(getattr(c, attribute))
        for attribute, name in binding.live:
            self._set_scalar(name, getattr(c, attribute))
        previous = c.last.v
        if previous is not self._published_v:  # a reset or a restored state
            self.has_previous[0] = previous.size > 0
            if previous.size:
                self.v_previous[:] = previous
            self._published_v = previous

    def step(self, t: float, h: float, v_sens: np.ndarray) -> np.ndarray:
        """``ModalController.step`` in the kernel: the voltages to hold over [t, t + h]."""
        c: Any = self.controller
        self._prepare(h)
        sens = np.ascontiguousarray(v_sens, dtype=np.float64)
        if sens.shape != (c.n_patches,):
            raise ValueError(f"v_sens must have {c.n_patches} values (got shape {sens.shape})")
        if self._step(self.bound.address, float(t), float(h), sens.ctypes.data) != 0:
            raise RuntimeError(f"the native kernel has no law {self.bound.struct.law}")
        return self._publish()

    def pull(self) -> None:
        """After steps the FMU's front made: the law's Python view of the last one."""
        if self._est_dt > 0:  # else the kernel has not stepped: the Python side is current
            self._publish()

    def _publish(self) -> np.ndarray:
        """The law's Python view of the last kernel step (estimates, record); the voltages."""
        c: Any = self.controller
        estimator = c.estimator
        estimator.started = bool(self.started[0])
        estimator.current = self.current.copy()
        if self.flat:
            estimator.corrected = self.flat_corrected.copy()
        saturated = bool(self.saturated[0])
        c.saturated = saturated
        for attribute, name in self.binding.flags:
            setattr(c, attribute, bool(self._flags[name][0]))
        v = self.v.copy()
        last = c.last
        last.q_hat, last.qd_hat = estimator.current[:, 0], estimator.current[:, 1]
        last.u, last.v, last.saturated = self.u_applied.copy(), v, saturated
        self._published_v = v
        return v

    def prepared_step(self) -> float:
        """The step size the kernel is discretized for, with the Python state synced into it
        (-1 before the first step).
        """
        if self._est_dt > 0:
            self._prepare(self._est_dt)
        return self._est_dt
