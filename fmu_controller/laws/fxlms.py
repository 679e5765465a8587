"""FxLMS (``fxlms``): adaptive feedforward on sinusoidal references at the harmonics of a period,
the secondary path from the design model.

For each harmonic k = 1 .. n_harmonics of the period T (w_k = 2 pi k / T) the law holds a complex
weight per patch, W_k (P), and sends

    v(t) = sum_k Re(W_k e^{j w_k t}),

a feedforward that needs no model of the load, only its period. The error is the sensor
voltages e = v_sens (P), whose phasor at w_k is E_k = G_k W_k + D_k in the steady state, G_k the
secondary path: the design model's sampled response from the held voltages to the sensors at
z = e^{j w_k h} (``secondary_path``), D_k the load's. Each step the weights move along the
filtered-reference gradient, normalised by the path (Newton's direction):

    W_k <- W_k - (2 h / adapt_time) G_k^+ e(t) e^{-j w_k t},

so that averaged over a period dW_k/dt = -(W_k - W_k*) / adapt_time with W_k* = -G_k^+ D_k, the
weights that cancel the load's harmonic at the sensors (Elliott, Signal Processing for Active
Control, 2001, ch. 3; the normalised form is the "filtered-x Newton" algorithm). The design
model's path is known, not identified online; a path error rotates the update, and beyond
90 degrees it diverges. ``adapt_time`` must span several periods (the averaging holds then):
it is refused below 5 T. While a limit cuts the voltages the weights are held (anti-windup).
Under it runs DVF's velocity feedback, -G_v q^' (default 300 N s/m): it damps the plate, and with
it the secondary path, whose lightly damped resonance (a time constant of 0.3 s for the paper's
first mode alone) would otherwise be slower than the weights and break the averaging (tried:
pure feedforward, G_v = 0, diverges on `sine` at adapt_time = 0.2 s). The path is then the
closed loop's, with the feedback on the true velocity. Without a period (``period = 0``) the law
is DVF.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from fmu_runtime.errors import ParameterError
from fmu_runtime.parameters import parameter

from ..estimator import sampled_plate
from ..native_laws import KernelBinding
from ..registry import register_law
from .base import MAX_HARMONICS, CommonGains, LinearLaw, ModalController, harmonic_frequencies


@dataclass(frozen=True)
class FxlmsGains(CommonGains):
    G_v: float = parameter(300.0, "N.s/m", "velocity feedback under the feedforward (DVF); "
                           "it damps the secondary path", ge=0.0,
                           zero_means="pure feedforward")
    period: float = parameter(0.0, "s", "period of the load the references are tuned to",
                              ge=0.0, zero_means="no references: the law sends nothing")
    n_harmonics: int = parameter(5, "1", "references at 1, 2, .., n_harmonics times 1/period",
                                 ge=1, le=MAX_HARMONICS)
    adapt_time: float = parameter(0.15, "s", "time constant of the weights' convergence "
                                  "(at least 5 periods)", gt=0.0)


@register_law
class FxlmsController(ModalController[FxlmsGains]):
    """Adaptive feedforward on sinusoidal references, normalised by the design model's path."""

    name = "fxlms"
    model_identifier = "ControllerFXLMS"
    title = "FxLMS: adaptive feedforward on sinusoidal references at a period's harmonics"
    gains_type = FxlmsGains
    tuning = ("G_v=30:3e4", "adapt_time=0.15:2")

    def setup(self) -> None:
        g = self.gains
        self.reference_omega = harmonic_frequencies(g.period, g.n_harmonics)
        count = len(self.reference_omega)
        if count and g.adapt_time < 5 * g.period:
            raise ParameterError("adapt_time", f"= {g.adapt_time:g} s is shorter than 5 "
                                 f"periods ({5 * g.period:g} s): the weights would not average "
                                 "over the load's cycle", also=("period",))
        self.path_step = -1.0

    def reset_law(self) -> None:
        shape = (len(self.reference_omega), self.n_patches)
        # the weights' real and imaginary parts apart, as the kernel holds them
        self.weight_re, self.weight_im = np.zeros(shape), np.zeros(shape)
        self.error = np.zeros(self.n_patches)

    @property
    def weights(self) -> np.ndarray:
        """(harmonics, P) complex weights W_k (a copy)."""
        return self.weight_re + 1j * self.weight_im

    @weights.setter
    def weights(self, value: np.ndarray) -> None:
        self.weight_re, self.weight_im = np.real(value).copy(), np.imag(value).copy()

    def secondary_path(self, h: float) -> np.ndarray:
        """(harmonics, P, P): the design model's response from the held feedforward voltages to
        the sensor voltages at each harmonic, with the velocity feedback closed on the true
        velocity (the estimate's lag left out): C (z I - A_cl)^-1 B at z = e^{j w_k h},
        A_cl = A - B F G_v [0 I], F the actuators' pseudo-inverse.
        """
        model = sampled_plate(self.nominal, h)
        n = self.n_modes
        feedback = np.zeros((self.n_patches, 2 * n))
        feedback[:, n:] = -self.gains.G_v * self.force_to_voltage
        closed = model.A + model.B @ feedback
        eye = np.eye(2 * n)
        return np.array([model.C @ np.linalg.solve(np.exp(1j * w * h) * eye - closed, model.B)
                         for w in self.reference_omega])

    def prepare(self, h: float) -> None:
        if h != self.path_step:
            path = self.secondary_path(h)
            self.update_gain = np.array([np.linalg.pinv(p) for p in path])  # G_k^+
            self.path_step = h

    def voltages(self, t: float, q: np.ndarray, qd: np.ndarray,
                 v_sens: np.ndarray) -> np.ndarray:
        self.error = np.array(v_sens, dtype=float)
        self.phase = np.exp(1j * self.reference_omega * t)  # e^{j w_k t}
        feedback = self.force_to_voltage @ (-self.gains.G_v * qd)
        return feedback + (self.weights * self.phase[:, None]).real.sum(axis=0)

    def adapt(self, t: float, h: float) -> None:
        if self.saturated or not len(self.reference_omega):
            return  # the weights learn nothing from a command that was not applied
        demodulated = self.error[None, :] * np.conj(self.phase)[:, None]  # e e^{-j w_k t}
        step = 2 * h / self.gains.adapt_time
        update = step * np.einsum("kij,kj->ki", self.update_gain, demodulated)
        self.weight_re = self.weight_re - update.real
        self.weight_im = self.weight_im - update.imag

    def to_kernel(self) -> KernelBinding:
        def for_step(h: float) -> dict[str, Any]:
            self.prepare(h)
            gain = self.update_gain.reshape(-1, self.n_patches, self.n_patches)
            return {"ff_gain_re": gain.real, "ff_gain_im": gain.imag}

        count = len(self.reference_omega)
        return KernelBinding("fxlms",
                             scalars={"ff_count": count, "ff_adapt_time": self.gains.adapt_time},
                             arrays={"g_v": np.full(self.n_modes, self.gains.G_v),
                                     "ff_omega": self.reference_omega,
                                     "ff_phase": np.zeros(2 * count)},
                             shared=(("weight_re", "ff_w_re"), ("weight_im", "ff_w_im")),
                             for_step=for_step)

    def linear_law(self, h: float) -> LinearLaw:
        """The velocity feedback under the feedforward, u = -G_v q^'."""
        n = self.n_modes
        return LinearLaw.static(np.hstack([np.zeros((n, n)), -self.gains.G_v * np.eye(n)]))

    def sensor_linear_law(self, h: float) -> LinearLaw:
        """The feedforward as the linear system it is (Glover 1977): in the rotating frame
        X_k = W_k e^{j w_k t} the update is X_k <- z_k (X_k - mu G_k^+ e), z_k = e^{j w_k h},
        mu = 2 h / adapt_time, and the voltages are sum_k Re X_k, so per harmonic a resonator
        at w_k; states [Re X_k; Im X_k] (2 P each), no feedthrough (a step's voltages use the
        weights before its update). Exact from rest (zero weights) while no limit cuts the
        voltages.
        """
        self.prepare(h)
        p, count = self.n_patches, len(self.reference_omega)
        mu = 2 * h / self.gains.adapt_time
        a = np.zeros((2 * p * count, 2 * p * count))
        b = np.zeros((2 * p * count, p))
        c = np.zeros((p, 2 * p * count))
        for k, w in enumerate(self.reference_omega):
            cos, sin = np.cos(w * h), np.sin(w * h)
            gain = self.update_gain[k]
            re, im = slice(2 * p * k, 2 * p * k + p), slice(2 * p * k + p, 2 * p * (k + 1))
            a[re, re], a[re, im], a[im, re], a[im, im] = (cos * np.eye(p), -sin * np.eye(p),
                                                          sin * np.eye(p), cos * np.eye(p))
            b[re] = -mu * (cos * gain.real - sin * gain.imag)
            b[im] = -mu * (sin * gain.real + cos * gain.imag)
            c[:, re] = np.eye(p)
        return LinearLaw(a, b, c, np.zeros((p, p)))

    def law_state(self) -> dict[str, Any]:
        return {"re": self.weights.real.tolist(), "im": self.weights.imag.tolist()}

    def load_law_state(self, state: dict[str, Any]) -> None:
        weights = np.array(state["re"], dtype=float) + 1j * np.array(state["im"], dtype=float)
        if weights.size == 0:  # (no references: JSON keeps no inner shape of an empty array)
            weights = weights.reshape(0, self.n_patches)
        if weights.shape != self.weights.shape:
            raise ValueError(f"the law's saved weights must have shape {self.weights.shape} "
                             f"(got {weights.shape})")
        self.weights = weights
