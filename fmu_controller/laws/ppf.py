"""Positive position feedback (PPF): per mode on the modal estimate (``ppf``), and collocated,
on each patch's own sensor (``cppf``, robust to modes the design model lacks).

xi'' + 2 zeta_f w_fi xi' + w_fi^2 xi = w_fi^2 q^, u_i = g k_i xi (k_i the nominal modal
stiffness, w_i its frequency, w_fi = filter_ratio w_i the filter's), stable for 0 < g < 1
(default g = 0.5, zeta_f = 0.3, filter_ratio = 1: Fanson and Caughey's filter at the mode), the
filter integrated exactly over each step. ``zeta_f = 0`` and/or ``filter_ratio = 0`` ask for the
H-infinity tuning of each mode's filter (``hinf_filter_tuning``): the pair that minimises the
peak of the mode's compliance for the gain g, the fixed-point tuning of a tuned-mass damper
carried over to PPF. It damps a broadband load best; a tonal load near the mode is met better
by a lightly damped filter (a resonator at the load), which is a tuning for that load.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import numpy as np
from scipy.linalg import block_diag, expm

from fmu_plate.piezo import static_sensor_gain
from fmu_runtime.parameters import parameter

from ..native_laws import KernelBinding
from ..registry import register_law
from .base import CommonGains, LinearLaw, ModalController, SensorLinearController


@dataclass(frozen=True)
class PpfGains(CommonGains):
    g: float = parameter(0.5, "1", "PPF gain, stable for 0 < g < 1", gt=0.0, lt=1.0)
    zeta_f: float = parameter(0.3, "1", "damping ratio of the PPF filters", ge=0.0, le=2.0,
                              zero_means="H-infinity tuned for g, per mode")
    filter_ratio: float = parameter(1.0, "1", "each filter's frequency over its mode's",
                                    ge=0.0, le=10.0,
                                    zero_means="H-infinity tuned for g, per mode")


# The compliance peak is searched on this grid of frequencies over the mode's: 0 (the static
# compliance 1 / (1 - g), the peak itself for g above ~0.6) and log-spaced from 0.01 to 5, which
# resolves the resonant peaks the tuning meets to 1e-4.
_PEAK_GRID = np.concatenate([[0.0], np.geomspace(0.01, 5.0, 6001)])


def _compliance_peak(ratio: float, zeta_f: float, g: float, zeta: float) -> float:
    """max over w of ``|q / f|`` of one mode (m = k = 1) with its PPF filter (a 2-DOF system)."""
    s = 1j * _PEAK_GRID
    filter_gain = ratio * ratio / (s * s + 2 * zeta_f * ratio * s + ratio * ratio)
    return float(np.abs(1.0 / (s * s + 2 * zeta * s + 1.0 - g * filter_gain)).max())


@lru_cache(maxsize=64)
def hinf_filter_tuning(g: float, zeta: float, ratio: float = 0.0,
                       zeta_f: float = 0.0) -> tuple[float, float]:
    """(filter_ratio, zeta_f) of one mode's PPF filter that minimise the peak of the mode's
    compliance ``|q / f|`` for the gain ``g`` and the mode's damping ratio ``zeta``; a value given
    (> 0) is held and only the other is tuned. Found numerically (Nelder-Mead on the logs from
    the filter at the mode, zeta_f = 0.3): PPF has no closed form for it, as a damped
    tuned-mass damper has none.
    """
    if not 0.0 < g < 1.0:
        raise ValueError(f"g = {g} must be in (0, 1)")
    free = [k for k, value in enumerate((ratio, zeta_f)) if value <= 0.0]
    if not free:
        return ratio, zeta_f
    start = np.log([1.0, 0.3])[free]

    def pair(x: np.ndarray) -> tuple[float, float]:
        values = [ratio, zeta_f]
        for k, value in zip(free, np.exp(x), strict=True):
            values[k] = float(value)
        return values[0], values[1]

    # Imported here, only for this tuning: scipy.optimize loads scipy's _uarray, whose teardown
    # can crash an embedded interpreter's finalization (a C host unloading the FMU).
    from scipy.optimize import minimize

    best = minimize(lambda x: _compliance_peak(*pair(x), g, zeta), start, method="Nelder-Mead",
                    options={"xatol": 1e-6, "fatol": 1e-10, "maxiter": 2000})
    return pair(best.x)


@register_law
class PpfController(ModalController[PpfGains]):
    """Positive position feedback, one second-order filter per mode."""

    name = "ppf"
    model_identifier = "ControllerPPF"
    title = "positive position feedback (PPF), one filter per mode, baseline"
    gains_type = PpfGains
    tuning = ("g", "zeta_f=0.02:0.9", "filter_ratio=0.7:1.3")

    def setup(self) -> None:
        self.filter_step = -1.0
        g = self.gains
        tuned = [hinf_filter_tuning(g.g, float(zeta), g.filter_ratio, g.zeta_f)
                 for zeta in self.nominal.zeta]
        # each mode's filter: its frequency (rad/s) and damping ratio
        self.filter_omega = np.array([r for r, _ in tuned]) * self.nominal.omega
        self.filter_zeta = np.array([z for _, z in tuned])

    def reset_law(self) -> None:
        self.xi = np.zeros((self.n_modes, 2))
        self.filter_input = np.zeros(self.n_modes)

    def discretize(self, h: float) -> None:
        self.filter_step = h
        self.filter_phi = np.empty((self.n_modes, 2, 2))
        self.filter_gamma = np.empty((self.n_modes, 2))
        for i, (w, zeta_f) in enumerate(zip(self.filter_omega, self.filter_zeta, strict=True)):
            aug = np.zeros((3, 3))
            aug[:2, :2] = [[0.0, 1.0], [-w * w, -2 * zeta_f * w]]
            aug[1, 2] = w * w
            e = expm(aug * h)
            self.filter_phi[i], self.filter_gamma[i] = e[:2, :2], e[:2, 2]

    def command(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        g = self.gains
        self.filter_input = q
        return g.g * self.nominal.stiffness * self.xi[:, 0]

    def adapt(self, t: float, h: float) -> None:
        if h != self.filter_step:
            self.discretize(h)
        self.xi = (np.einsum("nij,nj->ni", self.filter_phi, self.xi)
                   + self.filter_gamma * self.filter_input[:, None])

    def linear_law(self, h: float) -> LinearLaw:
        g = self.gains
        if h != self.filter_step:
            self.discretize(h)
        n = self.n_modes
        a = block_diag(*self.filter_phi)
        b = np.zeros((2 * n, 2 * n))
        c = np.zeros((n, 2 * n))
        for i in range(n):
            b[2 * i: 2 * i + 2, i] = self.filter_gamma[i]  # driven by q^_i
            c[i, 2 * i] = g.g * self.nominal.stiffness[i]
        return LinearLaw(a, b, c, np.zeros((n, 2 * n)))

    def to_kernel(self) -> KernelBinding:
        g = self.gains

        def for_step(h: float) -> dict[str, Any]:
            if h != self.filter_step:
                self.discretize(h)
            return {"ppf_phi": self.filter_phi, "ppf_gamma": self.filter_gamma}

        return KernelBinding("ppf", scalars={"ppf_g": g.g},
                             arrays={"stiffness": self.nominal.stiffness},
                             shared=(("xi", "xi"), ("filter_input", "ppf_q")),
                             for_step=for_step)

    def law_state(self) -> dict[str, Any]:
        return {"xi": self.xi.tolist(), "q": self.filter_input.tolist()}

    def load_law_state(self, state: dict[str, Any]) -> None:
        self.xi = np.array(state["xi"], dtype=float)
        self.filter_input = np.array(state["q"], dtype=float)


@dataclass(frozen=True)
class CppfGains(CommonGains):
    g: float = parameter(0.5, "1", "loop gain as a fraction of the design model's static "
                         "stability limit, stable for 0 < g < 1", gt=0.0, lt=1.0)
    zeta_f: float = parameter(0.1, "1", "damping ratio of the filters", gt=0.0, lt=1.0)
    filter_ratio: float = parameter(1.0, "1", "each filter's frequency over its design mode's",
                                    gt=0.0, le=10.0)


@register_law
class CppfController(SensorLinearController[CppfGains]):
    """Collocated positive position feedback: on each patch, a bank of second-order filters of
    its own sensor voltage, one per design mode, fed back to its own actuator.

    v_k = -kappa sum_i xi_ki,  xi_ki'' + 2 zeta_f w_fi xi_ki' + w_fi^2 xi_ki = w_fi^2 v_sens,k,
    w_fi = filter_ratio w_i. With the collocated pairs' reciprocity (S = -B^T / C_p, see
    ``fmu_plate.piezo``) the static loop is v = kappa N (-G_0) v with G_0 the plate's static
    sensor gain (negative semi-definite), so the loop is statically stable for
    kappa N lambda_max(-G_0) < 1: kappa = g / (N lambda_max(-G_0)), N the design modes, G_0
    summed over 1600 modes of the nominal plate (``piezo.static_sensor_gain``; the 2 design
    modes alone hold 1/25 of it, and a g set on them is unstable against 6 modes). Each filter
    rolls off at 40 dB per decade above its frequency, so the modes the design model lacks
    meet a falling gain (Fanson and Caughey, AIAA J. 28(4), 1990). The filters are integrated
    exactly over each step (the sensor voltage held), as the modal PPF's.
    """

    name = "cppf"
    model_identifier = "ControllerCPPF"
    title = "collocated positive position feedback (CPPF): each patch filters its own sensor"
    gains_type = CppfGains
    tuning = ("g", "zeta_f=0.02:0.9")

    def setup(self) -> None:
        g, nominal = self.gains, self.nominal
        # the static loop of the whole plate, not only of the design modes: every mode's
        # static flexibility adds to it (25 times the 2 lowest modes' share, default plate)
        static = static_sensor_gain(self.plate)
        largest = float(np.max(np.linalg.eigvalsh(-0.5 * (static + static.T))))
        self.kappa = g.g / (self.n_modes * largest)  # V/V
        self.filter_omega = g.filter_ratio * nominal.omega
        self.n_states = 2 * self.n_modes * self.n_patches

    def sensor_law(self, h: float) -> LinearLaw:
        g = self.gains
        # one filter (2 states) per design mode: its ZOH, exact for a held input
        blocks, inputs = [], []
        for w in self.filter_omega:
            aug = np.zeros((3, 3))
            aug[:2, :2] = [[0.0, 1.0], [-w * w, -2 * g.zeta_f * w]]
            aug[1, 2] = w * w
            e = expm(aug * h)
            blocks.append(e[:2, :2])
            inputs.append(e[:2, 2])
        a_patch = block_diag(*blocks)  # (2N, 2N): one patch's bank
        b_patch = np.concatenate(inputs)[:, None]  # (2N, 1)
        c_patch = np.zeros((1, 2 * self.n_modes))
        c_patch[0, 0::2] = -self.kappa  # v_k = -kappa sum_i xi_ki
        eye = np.eye(self.n_patches)
        return LinearLaw(np.kron(eye, a_patch), np.kron(eye, b_patch), np.kron(eye, c_patch),
                         np.zeros((self.n_patches, self.n_patches)))
