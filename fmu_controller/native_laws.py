"""The built-in laws' per-step work in the native kernel (``sk_controller_step``).

``native_law(controller)`` gives a ``NativeLaw`` for exactly the built-in law classes (VVEC,
FBL, BSC, DVF, PPF, DOB) and None for any other law, subclasses included, which then runs its
numpy ``step``: the numpy laws are the reference the kernel is tested against, and a new law
needs no kernel. Everything but the step stays in Python: the discretizations (recomputed here
when the step size changes), the gains, the state save and restore. The kernel takes the gains
the law resolved (per-mode ``k_ds``, ``g_v`` and ``q_eta``, and the scalar ``q_m``, after
``zeta_add`` and ``adapt_time``, the basis after ``period``, ``v_limit`` after ``E_max``, the
slew rate, the augmented error's shortfall filter discretized for the step size), so every gain
setting runs natively. The law's state arrays (the FAT laws' weights and the augmented error's
filter state ``chi`` among them) and per-mode gains are shared with the kernel: before a step
every such attribute the Python code may have replaced (reset, ``load_state``) is copied into
the kernel's buffer and rebound to it; the slew limit's previous voltages are the law's
``last.v`` (which the FMU state saves), copied in when replaced.
"""

from __future__ import annotations

import math
import weakref
from typing import TYPE_CHECKING, Any

import numpy as np

from fmu_runtime import kernel

if TYPE_CHECKING:
    from .laws import ModalController

_LAWS_PACKAGE = __name__.rsplit(".", 1)[0] + ".laws"  # the built-in laws live in its modules
_BUILT_IN = {"VvecController": "vvec", "FblController": "fbl", "BscController": "bsc",
             "DvfController": "dvf", "PpfController": "ppf", "DobController": "dob"}
_FAT = ("vvec", "fbl", "bsc")
# (attribute of the law, kernel field) of the laws' state and resolved per-mode gains
_FAT_SHARED = (("w_eta", "w_eta"), ("w_m", "w_m"), ("driver", "driver"),
               ("regressor", "regressor"), ("phi", "phi"), ("q_eta", "q_eta"),
               ("chi", "chi"))
_SHARED = {"vvec": (*_FAT_SHARED, ("k_ds", "k_ds")), "fbl": _FAT_SHARED, "bsc": _FAT_SHARED,
           "dvf": (("g_v", "g_v"),), "ppf": (("xi", "xi"), ("filter_input", "ppf_q")),
           "dob": (("g_v", "g_v"), ("d_filtered", "d_filtered"), ("disturbance", "dob_d"))}


def native_law(controller: ModalController) -> NativeLaw | None:
    """The kernel of a built-in law, or None (no kernel for this law, or none built)."""
    cls = type(controller)
    built_in = cls.__module__.startswith(_LAWS_PACKAGE + ".")
    name = _BUILT_IN.get(cls.__qualname__) if built_in else None
    lib = kernel.library()
    if name is None or lib is None:
        return None
    return NativeLaw(controller, name, lib)


class NativeLaw:
    """One controller's kernel structure and buffers; ``step`` replaces the numpy step."""

    def __init__(self, controller: ModalController, name: str, lib: Any) -> None:
        # The controller holds this object: a weak link back, so neither waits for the GC.
        self.controller = weakref.proxy(controller)
        self.name = name
        self._step = lib.sk_controller_step
        c: Any = controller
        n, p = c.n_modes, c.n_patches
        bound = self.bound = kernel.Bound(kernel.ControllerStruct())
        s = bound.struct
        s.law, s.n, s.n_patches = kernel.LAW_IDS[name], n, p
        bound.set_array("est_filter", kernel.doubles(c.estimator.filter))
        bound.set_array("force_to_voltage", kernel.doubles(c.force_to_voltage))
        bound.set_array("actuator", kernel.doubles(c.actuator))
        g: Any = c.gains
        s.v_limit, s.slew_rate = c.v_limit, g.slew_rate
        self.v_previous = bound.set_array("v_previous", np.zeros(p))
        self.has_previous = bound.set_array("has_previous", np.zeros(1, dtype=np.int32))
        self._published_v: np.ndarray | None = None  # the last.v the kernel wrote
        self.predicted = bound.set_array("est_predicted", np.zeros((n, 3)))
        self.current = bound.set_array("est_current", np.zeros((n, 3)))
        self.started = bound.set_array("est_started", np.zeros(1, dtype=np.int32))
        self.v = bound.set_array("v", np.zeros(p))
        bound.set_array("u_desired", np.zeros(n))
        self.u_applied = bound.set_array("u_applied", np.zeros(n))
        self.saturated = bound.set_array("saturated", np.zeros(1, dtype=np.int32))
        bound.set_array("work", np.zeros(7 * n + n * n + p))
        empty = np.zeros(1)
        for field in ("w_eta", "w_m", "w_m_start", "driver", "regressor", "phi", "m_floor",
                      "q_eta", "k_ds", "g_v", "PB", "stiffness", "xi", "ppf_q", "ppf_phi",
                      "ppf_gamma", "mass", "d_filtered", "dob_d", "driver_matrix", "chi_phi",
                      "chi_gamma", "chi"):
            bound.set_array(field, empty)
        self.chi_active = bound.set_array("chi_active", np.zeros(1, dtype=np.int32))
        self.shared_fields = _SHARED[name]
        for attribute, field in self.shared_fields:
            bound.set_array(field, kernel.doubles(getattr(c, attribute)))
        if name in _FAT:
            basis: Any = c.basis  # the restarted window when ``period`` is set
            s.n_basis, s.mapping, s.window = basis.n, basis.mapping, basis.window
            s.adaptation_sign = c.adaptation_sign
            s.Q_M, s.kappa, s.Phi = c.q_m, g.kappa, g.Phi
            s.drift, s.w_max, s.m_max, s.sigma_leak = g.drift, g.w_max, g.m_max, g.sigma_leak
            bound.set_array("m_floor", kernel.doubles(c.m_floor))
            s.has_floor = int(c.has_floor)
            s.saturation_adaptation = g.saturation_adaptation
            bound.set_array("driver_matrix", kernel.doubles(c.driver_matrix))
            bound.set_array("mass", kernel.doubles(c.m_nom))
            if name == "vvec":
                s.Lambda = g.Lambda
            elif name == "fbl":
                s.K_p, s.K_d = c.K_p, c.K_d
                bound.set_array("PB", kernel.doubles(c.PB))
            else:
                s.c1, s.c2 = c.c1, c.c2
        elif name == "ppf":
            s.ppf_g = g.g
            bound.set_array("stiffness", kernel.doubles(c.nominal.stiffness))
        elif name == "dob":
            bound.set_array("mass", kernel.doubles(c.m_nom))
            s.dob_share = g.dob_share
        self._est_dt = -1.0
        self._law_dt = -1.0
        self._w_m_start: np.ndarray | None = None

    def _prepare(self, h: float) -> None:
        """Discretizations for h, and state the Python side replaced, into the kernel."""
        c: Any = self.controller
        bound = self.bound
        estimator = c.estimator
        if h != self._est_dt:
            phi, gamma, gain = estimator.discrete_model(h)
            bound.set_array("est_gain", kernel.doubles(gain))
            bound.set_array("est_phi", kernel.doubles(phi))
            bound.set_array("est_gamma", kernel.doubles(gamma))
            self._est_dt = h
        if self.name == "ppf" and h != self._law_dt:
            if h != c.filter_step:
                c.discretize(h)
            bound.set_array("ppf_phi", kernel.doubles(c.filter_phi))
            bound.set_array("ppf_gamma", kernel.doubles(c.filter_gamma))
            self._law_dt = h
        if self.name in _FAT and c.gains.saturation_adaptation and h != self._law_dt:
            transition, gamma = c.shortfall_filter(h)  # the numpy law's own matrices
            bound.set_array("chi_phi", kernel.doubles(transition))
            bound.set_array("chi_gamma", kernel.doubles(gamma))
            self._law_dt = h
        if self.name == "dob" and h != self._law_dt:
            # the numpy law's own expression, so both filters use the same coefficient
            bound.struct.dob_alpha = 1.0 - math.exp(-c.gains.dob_bandwidth * h)
            self._law_dt = h
        if estimator.predicted is not self.predicted:
            self.predicted[:] = estimator.predicted
            estimator.predicted = self.predicted
        self.started[0] = estimator.started
        arrays = bound.arrays
        for attribute, field in self.shared_fields:
            value = getattr(c, attribute)
            buffer = arrays[field]
            if value is not buffer:
                buffer[...] = value
                setattr(c, attribute, buffer)
        previous = c.last.v
        if previous is not self._published_v:  # a reset or a restored state
            self.has_previous[0] = previous.size > 0
            if previous.size:
                self.v_previous[:] = previous
            self._published_v = previous
        if self.name in _FAT:
            bound.struct.adaptation_sign = c.adaptation_sign  # an instance may override it
            self.chi_active[0] = c.chi_active
            if c.w_m_start is not self._w_m_start:
                self._w_m_start = c.w_m_start
                bound.set_array("w_m_start", kernel.doubles(c.w_m_start))

    def step(self, t: float, h: float, v_sens: np.ndarray) -> np.ndarray:
        """``ModalController.step`` in the kernel: the voltages to hold over [t, t + h]."""
        c: Any = self.controller
        self._prepare(h)
        sens = np.ascontiguousarray(v_sens, dtype=np.float64)
        if sens.shape != (c.n_patches,):
            raise ValueError(f"v_sens must have {c.n_patches} values (got shape {sens.shape})")
        self._step(self.bound.address, float(t), float(h), sens.ctypes.data)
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
        saturated = bool(self.saturated[0])
        c.saturated = saturated
        if self.name in _FAT:
            c.chi_active = bool(self.chi_active[0])
        v = self.v.copy()
        last = c.last
        last.q_hat, last.qd_hat = estimator.current[:, 0], estimator.current[:, 1]
        last.u, last.v, last.saturated = self.u_applied.copy(), v, saturated
        self._published_v = v
        return v

    def prepared_step(self) -> float:
        """The step size the kernel is discretized for, with the Python state synced into it
        (-1 before the first step)."""
        if self._est_dt > 0:
            self._prepare(self._est_dt)
        return self._est_dt
