"""Positive position feedback (PPF), per mode.

xi'' + 2 zeta_f w_i xi' + w_i^2 xi = w_i^2 q^, u_i = g k_i xi (k_i the nominal modal stiffness,
w_i its frequency), stable for 0 < g < 1 (default g = 0.5, zeta_f = 0.3), the filter integrated
exactly over each step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy.linalg import block_diag, expm

from fmu_runtime.parameters import parameter

from ..native_laws import KernelBinding
from ..registry import register_law
from .base import CommonGains, LinearLaw, ModalController


@dataclass(frozen=True)
class PpfGains(CommonGains):
    g: float = parameter(0.5, "1", "PPF gain, stable for 0 < g < 1", gt=0.0, lt=1.0)
    zeta_f: float = parameter(0.3, "1", "damping ratio of the PPF filters", gt=0.0, lt=1.0)


@register_law
class PpfController(ModalController[PpfGains]):
    """Positive position feedback, one second-order filter per mode."""

    name = "ppf"
    model_identifier = "ControllerPPF"
    title = "positive position feedback (PPF), one filter per mode, baseline"
    gains_type = PpfGains

    def setup(self) -> None:
        self.filter_step = -1.0

    def reset_law(self) -> None:
        self.xi = np.zeros((self.n_modes, 2))
        self.filter_input = np.zeros(self.n_modes)

    def discretize(self, h: float) -> None:
        g = self.gains
        self.filter_step = h
        self.filter_phi = np.empty((self.n_modes, 2, 2))
        self.filter_gamma = np.empty((self.n_modes, 2))
        for i, w in enumerate(self.nominal.omega):
            aug = np.zeros((3, 3))
            aug[:2, :2] = [[0.0, 1.0], [-w * w, -2 * g.zeta_f * w]]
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
