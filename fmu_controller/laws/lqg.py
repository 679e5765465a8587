"""LQG (``lqg``): the model-based optimal baseline, LQR on the design model with a Kalman filter
on the sensor voltages, both discrete at the communication step (scipy's Riccati solvers).

The design model is the nominal plate's linear modes, x = [q; q'] (2N), sampled with the
voltages held over each step: x_{k+1} = A x_k + B v_k + G w_k, y_k = C x_k + n_k (the sensor
voltages), w a modal force noise held over the step and n the sensor noise. The weights are
physical (Bryson's rule):

* LQR: J = sum_k sum_i (q_i^2 + q_i'^2 / w_i^2) / lqr_deflection^2 + |v_k|^2 / lqr_voltage^2:
  a modal amplitude of ``lqr_deflection`` (m, either as position or as velocity over the mode's
  frequency) costs as much as ``lqr_voltage`` (V) on a patch; only their ratio matters;
* Kalman: every mode driven by an independent white force of ``kf_force`` (N RMS, held over
  each step), each sensor read with white noise of ``kf_noise`` (V RMS).

The controller is the current estimator (the reading at t_k is used at t_k, the project's
zero-delay ordering): x^_k = z_k + L (y_k - C z_k), v_k = -K x^_k, z_{k+1} = A x^_k + B v_k,
with L = P C^T (C P C^T + R)^-1 from the filter Riccati equation and
K = (R_u + B^T X B)^-1 B^T X A from the control one. On the design model the closed loop's
poles are those of A - B K and of A (I - L C) (the separation principle). The design model
knows neither the modes it lacks (spillover) nor the cubic stiffening; a law of voltages from
voltages, it needs no modal estimate (the shared estimator still runs for the outputs).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fmu_runtime.errors import ParameterError
from fmu_runtime.parameters import parameter

from ..estimator import SampledModel, sampled_plate, stabilising_riccati
from ..registry import register_law
from .base import CommonGains, LinearLaw, SensorLinearController


@dataclass(frozen=True)
class LqgGains(CommonGains):
    lqr_deflection: float = parameter(1e-5, "m", "LQR: the modal amplitude that costs as much "
                                      "as lqr_voltage on a patch", gt=0.0)
    lqr_voltage: float = parameter(300.0, "V", "LQR: the patch voltage that costs as much as "
                                   "lqr_deflection of a mode", gt=0.0)
    kf_force: float = parameter(1.0, "N", "Kalman filter: RMS of the white modal force noise "
                                "on every mode, held over each step", gt=0.0)
    kf_noise: float = parameter(1e-3, "V", "Kalman filter: RMS of the white noise on each "
                                "sensor voltage", gt=0.0)


@register_law
class LqgController(SensorLinearController[LqgGains]):
    """LQR on the design model's modes with a Kalman filter of the sensor voltages."""

    name = "lqg"
    model_identifier = "ControllerLQG"
    title = "LQG: LQR on the design model with a Kalman filter of the sensor voltages"
    gains_type = LqgGains
    tuning = ("lqr_voltage=10:1e5", "kf_force=0.01:100")

    def setup(self) -> None:
        self.n_states = 2 * self.n_modes

    def sampled_model(self, h: float) -> SampledModel:
        """The design model sampled with the inputs held over h (``sampled_plate``)."""
        return sampled_plate(self.nominal, h)

    def gains_at(self, h: float) -> tuple[np.ndarray, np.ndarray, SampledModel]:
        """(K, L, the sampled model): the LQR gain (P x 2N) and the Kalman gain (2N x P)."""
        g, n = self.gains, self.n_modes
        m = self.sampled_model(h)
        q = np.diag(np.concatenate([np.ones(n), 1.0 / self.nominal.omega**2])) \
            / g.lqr_deflection**2
        r = np.eye(self.n_patches) / g.lqr_voltage**2
        try:
            x = stabilising_riccati(m.A, m.B, q, r)
            k = np.linalg.solve(r + m.B.T @ x @ m.B, m.B.T @ x @ m.A)
            w = g.kf_force**2 * m.G @ m.G.T
            s = stabilising_riccati(m.A.T, m.C.T, w, g.kf_noise**2 * np.eye(self.n_patches))
            ell = s @ m.C.T @ np.linalg.inv(m.C @ s @ m.C.T
                                            + g.kf_noise**2 * np.eye(self.n_patches))
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ParameterError(("lqr_deflection", "lqr_voltage", "kf_force", "kf_noise"),
                                 f"the Riccati equations have no stabilising solution at step "
                                 f"{h:g} s ({exc}); move the weights toward their defaults") \
                from None
        return k, ell, m

    def sensor_law(self, h: float) -> LinearLaw:
        k, ell, m = self.gains_at(h)
        correct = np.eye(self.n_states) - ell @ m.C  # x^ = (I - L C) z + L y
        closed = m.A - m.B @ k
        return LinearLaw(closed @ correct, closed @ ell, -k @ correct, -k @ ell)
