"""Modal state estimation from sensor voltages only, shared by every controller.

1. Modal filter: q_m = S^+ v_sens with S the collocated sensor matrix of the *nominal* plate
   (pseudo-inverse). Layouts that cannot observe the modes (fewer patches than modes, or patches
   on a nodal line of a mode) are refused by a conditioning check.
2. Observer: per mode, a discrete-time current estimator of the nominal linear modal model
   q'' + 2 zeta omega q' + omega^2 q = (u + d) / m, augmented with an unknown force d (d' = 0)
   that absorbs what the model lacks: external loads, the cubic stiffening, parameter errors.
   It is driven by the modal force the controller applied (known to it) and corrected by q_m
   every step. Its error poles are the zero-order-hold images z = exp(s dt) of
   s = bandwidth * {-damping +- j sqrt(1 - damping^2), -1}: ``bandwidth`` (rad/s, default
   2 pi 1 kHz, four times the paper plate's (2,1) mode) sets how fast the estimate follows the
   measurement. The model makes q' lag-free at the modal frequencies (a filtered differentiator
   of the same bandwidth lags), and the force state removes the velocity bias a constant load
   would otherwise cause.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from fmu_runtime.errors import ParameterError

CONDITION_LIMIT = 1e4
"""Largest condition number of the sensor or actuator matrix accepted for a patch layout."""


def checked_pinv(matrix: np.ndarray, what: str, modes: tuple[tuple[int, int], ...]) -> np.ndarray:
    """Pseudo-inverse of a (P x N) sensor or (N x P) actuator matrix that must have rank N."""
    n = len(modes)
    rows = matrix if matrix.shape[1] == n else matrix.T  # (P, N)
    if rows.shape[0] < n:
        raise ValueError(f"patch layout: {rows.shape[0]} patch(es) cannot {what} {n} modes; "
                         f"at least {n} patches are needed")
    singular = np.linalg.svd(rows, compute_uv=False)
    cond = singular[0] / singular[-1] if singular[-1] > 0 else math.inf
    if cond > CONDITION_LIMIT:
        # Name the mode the layout sees least: the one with the smallest column norm.
        weakest = modes[int(np.argmin(np.linalg.norm(rows, axis=0)))]
        reason = (f"cannot {what} the modes: the matrix has condition number {cond:.3g} > "
                  f"{CONDITION_LIMIT:g} (mode {weakest} is nearly invisible to the patches, for "
                  "example a patch pair on one of its nodal lines); move 'patch_x'/'patch_y'")
        raise ParameterError(("patch_x", "patch_y"), reason, text=f"patch layout {reason}")
    return np.linalg.pinv(matrix)


class ModalEstimator:
    """Modal filter + per-mode current observer; see the module docstring."""

    def __init__(self, sensor: np.ndarray, modes: tuple[tuple[int, int], ...], omega: np.ndarray,
                 zeta: np.ndarray, mass: np.ndarray, bandwidth: float = 2 * math.pi * 1000.0,
                 damping: float = 0.7) -> None:
        if not bandwidth > 0:
            raise ParameterError("est_bandwidth", f"must be > 0 rad/s (got {bandwidth!r})")
        if not 0 < damping <= 1:
            raise ParameterError("est_damping", f"must be in (0, 1] (got {damping!r})")
        self.filter = checked_pinv(sensor, "observe", modes)  # (N, P)
        self.omega, self.zeta, self.mass = omega, zeta, mass
        self.bandwidth, self.damping = bandwidth, damping
        self.n = len(modes)
        self._dt = -1.0
        self.reset()

    def reset(self) -> None:
        # [q, q', a] per mode before the correction; a = d / m (m/s^2)
        self.predicted = np.zeros((self.n, 3))
        self.current = np.zeros((self.n, 3))
        self.started = False

    def _discretize(self, dt: float) -> None:
        """Exact ZOH transition (Phi, Gamma) and observer gains per mode for step ``dt``."""
        self._dt = dt
        self._phi = np.empty((self.n, 3, 3))
        self._gamma = np.empty((self.n, 3))
        self._gain = np.empty((self.n, 3))
        w, zeta = self.bandwidth, self.damping
        poles = np.exp(dt * w * np.array([complex(-zeta, math.sqrt(max(0.0, 1 - zeta**2))),
                                          complex(-zeta, -math.sqrt(max(0.0, 1 - zeta**2))),
                                          -1.0]))
        # Scaled states (q, q' dt, a dt^2) keep the observability matrix well conditioned.
        scale = np.diag([1.0, dt, dt * dt])
        c = np.array([1.0, 0.0, 0.0])
        for i in range(self.n):
            aug = np.zeros((4, 4))
            aug[:3, :3] = [[0.0, 1.0, 0.0],
                           [-self.omega[i] ** 2, -2 * self.zeta[i] * self.omega[i], 1.0],
                           [0.0, 0.0, 0.0]]
            aug[1, 3] = 1.0 / self.mass[i]
            e = expm(aug * dt)
            phi, gamma = e[:3, :3], e[:3, 3]
            # Error of the current estimator: e+ = Phi (I - L C) e. With K = Phi L this is
            # Phi - K C, whose poles Ackermann's formula places.
            phi_s = scale @ phi @ np.linalg.inv(scale)
            obs = np.vstack([c, c @ phi_s, c @ phi_s @ phi_s])
            poly = np.eye(3, dtype=complex)
            for z in poles:
                poly = poly @ (phi_s - z * np.eye(3))
            k_s = poly.real @ np.linalg.solve(obs, np.array([0.0, 0.0, 1.0]))
            k = np.linalg.solve(scale, k_s)
            self._phi[i], self._gamma[i], self._gain[i] = phi, gamma, np.linalg.solve(phi, k)
        self._phi_block = np.zeros((3 * self.n, 3 * self.n))
        self._gamma_block = np.zeros((3 * self.n, self.n))
        for i in range(self.n):
            self._phi_block[3 * i: 3 * i + 3, 3 * i: 3 * i + 3] = self._phi[i]
            self._gamma_block[3 * i: 3 * i + 3, i] = self._gamma[i]

    def discrete_model(self, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per mode (Phi (N, 3, 3), Gamma (N, 3), L (N, 3)) of the estimator at step ``dt``:
        corrected c = p + L (q_m - p_0), predicted p+ = Phi c + Gamma u (u the modal force).
        """
        if dt != self._dt:
            self._discretize(dt)
        return self._phi.copy(), self._gamma.copy(), self._gain.copy()

    def correct(self, v_sens: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Estimate (q, q') at the current sample from the sensor voltages."""
        if dt != self._dt:
            self._discretize(dt)
        q_m = self.filter @ v_sens
        if not self.started:
            # First sample: position from the filter, velocity and force unknown (zero).
            self.predicted[:] = 0.0
            self.predicted[:, 0] = q_m
            self.started = True
        # A new array every step (never modified in place), so the views returned are stable.
        self.current = self.predicted + self._gain * (q_m - self.predicted[:, 0])[:, None]
        return self.current[:, 0], self.current[:, 1]

    def predict(self, modal_force: np.ndarray) -> None:
        """Propagate to the next sample with the modal force applied over the step (N)."""
        # Block-diagonal transition as one product: (N*3) states, modes decoupled.
        flat = self._phi_block @ self.current.ravel() + self._gamma_block @ modal_force
        self.predicted = flat.reshape(self.n, 3)

    def state(self) -> dict[str, list]:
        return {"predicted": self.predicted.tolist(), "started": self.started}

    def load_state(self, state: dict) -> None:
        self.predicted = np.array(state["predicted"], dtype=float).reshape(self.n, 3)
        self.started = bool(state["started"])
