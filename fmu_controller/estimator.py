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

Spillover protection. The modal filter of step 1 mistakes every mode the controller does not
control for the ones it does (observation spillover, Balas 1978), and a sensor low-pass that
the estimator does not model lags at the controlled modes. Two estimators address it:

* ``RollOffEstimator`` (``sensor_lowpass_hz`` > 0): the sensor samples pass a digital
  Butterworth, and each mode's observer models the low-passed modal signal, placing its own
  three poles as above and leaving the filter's poles where they are. The estimate is lag-free
  at the controlled modes and its gain from the sensors falls off above the corner: a roll-off
  that keeps a moderate-gain law stable against plates of many more modes.
* ``ResidualModeObserver`` (``observer_modes`` > 0) replaces both steps with one steady-state
  Kalman filter of the sensor voltages on a model that has the residual modes (the controlled
  modes and the next lowest ones) and the sensor low-pass, if any. It estimates the residual
  modes' share of the sensor voltages from the voltages applied and the measurement, so the
  controlled modes' estimate does not carry it. On a plate its model matches, the closed
  loop's poles are the observer's error poles and those of the plate with only the controlled
  modes fed back (the separation principle: the law never feeds a residual mode's estimate
  back), so a law stable on its design model stays stable however strongly it drives the
  residual modes; on a plate whose residual modes differ from the model's, that cancellation fails.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from scipy.linalg import LinAlgWarning, expm, solve_discrete_are, solve_discrete_lyapunov

from fmu_plate import PlateModel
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


@dataclass(frozen=True)
class ObserverModel:
    """An estimator as one linear system per step, with p its state before the correction:
    corrected c = M p + N y (y = v_sens), estimate e = [q^; q^'] = pick c of the controlled
    modes, next p+ = Phi c + Gamma v (v the voltages applied over the step).
    """

    M: np.ndarray
    N: np.ndarray
    pick: np.ndarray
    Phi: np.ndarray
    Gamma: np.ndarray


@dataclass(frozen=True)
class StepMatrices:
    """A low-passed estimator's step, matrix by matrix as ``correct`` and ``predict`` use them
    (y = v_sens): the low-pass z = fc s + fd y, s <- fa s + fb y; the correction
    c = p + G (W z - H p); the estimate [q, q', a] of mode i is c[pick[i]]; the prediction
    p <- Phi c + Gamma w, w the applied modal force or (``voltage_input``) voltages; the first
    sample starts from s = start_lowpass y and p = start_state y. What a native kernel runs.
    """

    fa: np.ndarray
    fb: np.ndarray
    fc: np.ndarray
    fd: np.ndarray
    start_lowpass: np.ndarray
    start_state: np.ndarray
    W: np.ndarray
    H: np.ndarray
    G: np.ndarray
    Phi: np.ndarray
    Gamma: np.ndarray
    pick: np.ndarray  # (n, 3) indices into c
    voltage_input: bool


@dataclass(frozen=True)
class SampledModel:
    """The design model at step h: x_{k+1} = A x + B v + G w, y = C x (x = [q; q'])."""

    A: np.ndarray
    B: np.ndarray
    G: np.ndarray
    C: np.ndarray


def sampled_plate(nominal: PlateModel, h: float) -> SampledModel:
    """A linear plate's modes sampled with the voltages and a modal force held over h (exact):
    x = [q; q'], G driven by a force on each mode.
    """
    n, p = nominal.n_modes, nominal.n_patches
    inv_m = 1.0 / nominal.mass
    a = np.zeros((2 * n, 2 * n))
    a[:n, n:] = np.eye(n)
    a[n:, :n] = -np.diag(nominal.stiffness * inv_m)
    a[n:, n:] = -np.diag(nominal.damping * inv_m)
    inputs = np.zeros((2 * n, p + n))
    inputs[n:, :p] = inv_m[:, None] * nominal.actuator  # voltages
    inputs[n:, p:] = np.diag(inv_m)  # modal force noise
    aug = np.zeros((3 * n + p, 3 * n + p))
    aug[:2 * n, :2 * n], aug[:2 * n, 2 * n:] = a, inputs
    e = expm(aug * h)
    c = np.zeros((p, 2 * n))
    c[:, :n] = nominal.sensor
    return SampledModel(e[:2 * n, :2 * n], e[:2 * n, 2 * n:2 * n + p], e[:2 * n, 2 * n + p:], c)


def sensor_lowpass(corner_hz: float, order: int, dt: float,
                   channels: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The sensor low-pass, a digital Butterworth (prewarped bilinear transform: the corner is
    exact at the sampled frequency), on each of ``channels`` signals sampled at ``dt``: its
    (A, B, C, D), block diagonal.
    """
    nyquist = 0.5 / dt
    if not corner_hz < nyquist:
        raise ParameterError("sensor_lowpass_hz", f"= {corner_hz:g} Hz must be below the "
                             f"Nyquist frequency 1 / (2 h) = {nyquist:g} Hz of the step "
                             f"h = {dt:g} s; lower it or shorten the step")
    a, b, c, d = butterworth(order, corner_hz, dt)
    eye = np.eye(channels)
    return np.kron(eye, a), np.kron(eye, b), np.kron(eye, c), np.kron(eye, d)


def butterworth(order: int, corner_hz: float,
                dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The digital Butterworth low-pass of ``order`` at ``corner_hz`` for the step ``dt`` as one
    state space (A, B, C, D), its first- and second-order sections in series: the analog
    prototype's poles, prewarped, through the bilinear transform, the zeros at z = -1, unit
    gain at DC.

    Written here because importing scipy.signal loads scipy's _uarray, whose teardown crashes
    an embedded interpreter's finalization: a C host that unloads the FMU.
    """
    fs = 1.0 / dt
    warped = 2 * fs * math.tan(math.pi * corner_hz / fs)
    analog = [warped * complex(math.cos(angle), math.sin(angle))
              for angle in (math.pi * (2 * k + order + 1) / (2 * order) for k in range(order))]
    digital = [(2 * fs + s) / (2 * fs - s) for s in analog]
    sections = []  # (A, B, C, D) of each section, b / a its numerator / denominator
    for z in [z for z in digital if z.imag > 1e-12]:  # a conjugate pair: (z + 1)^2 / ...
        a1, a2 = -2 * z.real, abs(z) ** 2
        b0 = (1 + a1 + a2) / 4
        sections.append((np.array([[-a1, -a2], [1.0, 0.0]]), np.array([[1.0], [0.0]]),
                         np.array([[2 * b0 - a1 * b0, b0 - a2 * b0]]), np.array([[b0]])))
    for z in [z for z in digital if abs(z.imag) <= 1e-12]:  # a real pole (odd order)
        b0 = (1 - z.real) / 2
        sections.append((np.array([[z.real]]), np.array([[1.0]]),
                         np.array([[b0 + z.real * b0]]), np.array([[b0]])))
    a, b, c, d = np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.eye(1)
    for sa, sb, sc, sd in sections:  # the section after the ones before: y = its (x, y_before)
        n, m = a.shape[0], sa.shape[0]
        series = np.zeros((n + m, n + m))
        series[:n, :n], series[n:, :n], series[n:, n:] = a, sb @ c, sa
        a, b = series, np.vstack([b, sb @ d])
        c, d = np.hstack([sd @ c, sc]), sd @ d
    return a, b, c, d


def observer_gain(a: np.ndarray, c: np.ndarray, poles: np.ndarray) -> np.ndarray:
    """K with the eigenvalues of A - K c at ``poles``, for one output c (Ackermann's formula:
    K = p(A) O^-1 e_n, p the polynomial of the poles, O the observability matrix).
    """
    n = a.shape[0]
    rows = [c]
    for _ in range(n - 1):
        rows.append(rows[-1] @ a)
    polynomial = np.eye(n, dtype=complex)
    for z in poles:
        polynomial = polynomial @ (a - z * np.eye(n))
    unit = np.zeros(n)
    unit[-1] = 1.0
    return polynomial.real @ np.linalg.solve(np.array(rows), unit)


def mode_step(omega: float, zeta: float, mass: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """One mode's [q, q', a] over a step ``dt`` with the modal force held (exact ZOH): the
    transition Phi (3, 3) and the force's column Gamma (3,).
    """
    aug = np.zeros((4, 4))
    aug[:3, :3] = [[0.0, 1.0, 0.0], [-omega**2, -2 * zeta * omega, 1.0], [0.0, 0.0, 0.0]]
    aug[1, 3] = 1.0 / mass
    e = expm(aug * dt)
    return e[:3, :3], e[:3, 3]


def check_poles(bandwidth: float, damping: float) -> None:
    """The per-mode estimator's pole settings, or a ``ParameterError`` that names them."""
    if not bandwidth > 0:
        raise ParameterError("est_bandwidth", f"must be > 0 rad/s (got {bandwidth!r})")
    if not 0 < damping <= 1:
        raise ParameterError("est_damping", f"must be in (0, 1] (got {damping!r})")


def estimator_poles(bandwidth: float, damping: float, dt: float) -> np.ndarray:
    """The per-mode estimator's three error poles: the ZOH images z = exp(s dt) of
    s = bandwidth {-damping +- j sqrt(1 - damping^2), -1}.
    """
    rot = math.sqrt(max(0.0, 1 - damping**2))
    return np.exp(dt * bandwidth * np.array([complex(-damping, rot), complex(-damping, -rot),
                                             -1.0]))


class ModalEstimator:
    """Modal filter + per-mode current observer; see the module docstring."""

    def __init__(self, sensor: np.ndarray, modes: tuple[tuple[int, int], ...], omega: np.ndarray,
                 zeta: np.ndarray, mass: np.ndarray, bandwidth: float = 2 * math.pi * 1000.0,
                 damping: float = 0.7) -> None:
        check_poles(bandwidth, damping)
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
        poles = estimator_poles(self.bandwidth, self.damping, dt)
        # Scaled states (q, q' dt, a dt^2) keep the observability matrix well conditioned.
        scale = np.diag([1.0, dt, dt * dt])
        c = np.array([1.0, 0.0, 0.0])
        for i in range(self.n):
            phi, gamma = mode_step(self.omega[i], self.zeta[i], self.mass[i], dt)
            # Error of the current estimator: e+ = Phi (I - L C) e. With K = Phi L this is
            # Phi - K C, whose poles Ackermann's formula places.
            phi_s = scale @ phi @ np.linalg.inv(scale)
            k = np.linalg.solve(scale, observer_gain(phi_s, c, poles))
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

    def observer_model(self, dt: float, actuator: np.ndarray) -> ObserverModel:
        """The estimator as one linear system at step ``dt`` (``ObserverModel``); ``actuator``
        (N, P) is the nominal actuator matrix that turns the applied voltages into modal force.
        """
        phi, gamma, gain = self.discrete_model(dt)
        n = self.n
        phi_b = np.zeros((3 * n, 3 * n))
        gamma_b = np.zeros((3 * n, n))
        gain_b = np.zeros((3 * n, n))
        select = np.zeros((n, 3 * n))  # the position state of each mode
        pick = np.zeros((2 * n, 3 * n))  # [q^; q^'] from the corrected states
        for i in range(n):
            blk = slice(3 * i, 3 * i + 3)
            phi_b[blk, blk], gamma_b[blk, i], gain_b[blk, i] = phi[i], gamma[i], gain[i]
            select[i, 3 * i] = 1.0
            pick[i, 3 * i], pick[n + i, 3 * i + 1] = 1.0, 1.0
        return ObserverModel(np.eye(3 * n) - gain_b @ select, gain_b @ self.filter, pick, phi_b,
                             gamma_b @ actuator)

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

    def predict(self, modal_force: np.ndarray, voltages: np.ndarray) -> None:
        """Propagate to the next sample with the modal force applied over the step (N); the
        voltages (P) that gave it are for the observers whose model has more modes.
        """
        # Block-diagonal transition as one product: (N*3) states, modes decoupled.
        flat = self._phi_block @ self.current.ravel() + self._gamma_block @ modal_force
        self.predicted = flat.reshape(self.n, 3)

    def state(self) -> dict[str, list]:
        return {"predicted": self.predicted.tolist(), "started": self.started}

    def load_state(self, state: dict) -> None:
        self.predicted = np.array(state["predicted"], dtype=float).reshape(self.n, 3)
        self.started = bool(state["started"])


class LowPassedEstimator:
    """What the two estimators behind the sensor low-pass share: a flat state before the
    correction (``n_states``), the low-pass run on the readings (``n_lowpass`` states), the
    controlled modes' [q, q', a] as ``current``, and the saving of their state.
    """

    n: int
    n_states: int
    n_lowpass: int
    _filter_matrices: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]

    def reset(self) -> None:
        self.predicted_state = np.zeros(self.n_states)
        self.corrected = np.zeros(self.n_states)
        self.lowpass_state = np.zeros(self.n_lowpass)  # the low-pass run on the readings
        self.current = np.zeros((self.n, 3))
        self.started = False

    def step_matrices(self, dt: float) -> StepMatrices:
        """The estimator's step at ``dt`` as matrices (``StepMatrices``)."""
        raise NotImplementedError

    def settled_lowpass(self) -> np.ndarray:
        """(n_lowpass, P): the low-pass's state settled on a constant reading y, times y."""
        fa, fb, _, _ = self._filter_matrices
        return np.linalg.solve(np.eye(self.n_lowpass) - fa, fb)

    def low_pass(self, y: np.ndarray) -> np.ndarray:
        """The low-passed reading of this sample (kept as ``reading``); advances the low-pass."""
        fa, fb, fc, fd = self._filter_matrices
        self.reading = fc @ self.lowpass_state + fd @ y
        self.lowpass_state = fa @ self.lowpass_state + fb @ y
        return self.reading

    def state(self) -> dict[str, list]:
        return {"predicted": self.predicted_state.tolist(), "started": self.started,
                "lowpass": self.lowpass_state.tolist()}

    def load_state(self, state: dict) -> None:
        predicted = np.array(state["predicted"], dtype=float).ravel()
        lowpass = np.array(state.get("lowpass", []), dtype=float).ravel()
        if predicted.shape != (self.n_states,) or lowpass.shape != (self.n_lowpass,):
            raise ValueError(f"the estimator's saved state must have {self.n_states} and "
                             f"{self.n_lowpass} entries (got {predicted.size} and "
                             f"{lowpass.size})")
        self.predicted_state, self.lowpass_state = predicted, lowpass
        self.started = bool(state["started"])


NEWTON_STEPS = 3
"""Newton steps after scipy's solution: each squares the relative error (scipy's is up to 1e-10
at the weights' extremes), so three reach rounding from any error below 1e-3."""


def stabilising_riccati(a: np.ndarray, b: np.ndarray, q: np.ndarray,
                        r: np.ndarray) -> np.ndarray:
    """The stabilising solution X of the discrete Riccati equation
    A^T X A - X - A^T X B (R + B^T X B)^-1 B^T X A + Q = 0, to rounding: scipy's Schur solution
    refined by Newton's method (Hewer 1971: each step a Stein equation for the correction, with
    the closed loop of the current X), a step kept only while it lowers the residual. scipy's
    alone is off by up to 1e-10 of itself where the weights are extreme; refined, it is the
    solution the standalone FMUs' doubling finds, to 1e-15.
    """

    def residual_and_gain(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = a.T @ x @ b
        gain = np.linalg.solve(r + b.T @ x @ b, t.T)
        return a.T @ x @ a - x - t @ gain + q, gain

    x = solve_discrete_are(a, b, q, r)
    residual, gain = residual_and_gain(x)
    for _ in range(NEWTON_STEPS):
        with warnings.catch_warnings():
            # (the Stein equation is as badly scaled as the model's states; a correction that
            # does not lower the residual is not taken)
            warnings.simplefilter("ignore", LinAlgWarning)
            correction = solve_discrete_lyapunov((a - b @ gain).T, residual)
        refined = x + correction
        refined = 0.5 * (refined + refined.T)
        refined_residual, refined_gain = residual_and_gain(refined)
        if not np.linalg.norm(refined_residual) < np.linalg.norm(residual):
            break
        x, residual, gain = refined, refined_residual, refined_gain
    return x


SENSED_FLOOR = 1e-6
"""The least sensor-column norm, relative to the largest, the residual-mode observer weights
and scales a mode by (see ``ResidualModeObserver``)."""


class ResidualModeObserver(LowPassedEstimator):
    """A steady-state Kalman filter of the sensor voltages on the plate's ``model`` (the
    controlled modes first, then residual ones) and the sensor low-pass; see the module
    docstring. The same interface as ``ModalEstimator``: ``current`` holds [q, q', a] of the
    controlled modes (a = d / m, the unknown-force state the laws and DOB use).

    Its state p = [q (N_o); q' (N_o); a (n); filter states (P order)] before the correction.
    The Kalman weights follow ``bandwidth`` (rad/s) as the modal estimator's poles do: with the
    sensor noise density r of each sensor, a controlled mode's force state is a random walk of
    density bandwidth^6 r / s_i^2 (alone, its estimate's poles would be the third-order
    Butterworth of that bandwidth) and every residual mode is driven by a white acceleration of
    density bandwidth^4 r / s_j^2, s the norm of the mode's column of the sensor matrix, at
    least ``SENSED_FLOOR`` of the largest: a residual mode on the patches' nodal lines (their
    sensors see it at rounding level, 1e-25 of the others on the default layout) is weighted as
    one seen at that floor. The sensors cannot tell its estimate anything either way, and the
    unbounded weight 1 / s_j^2 made the Riccati equation as badly conditioned as that rounding:
    the controlled modes' estimate depended on it.
    """

    def __init__(self, model: PlateModel, controlled: int, bandwidth: float,
                 lowpass_hz: float = 0.0, lowpass_order: int = 2) -> None:
        if not bandwidth > 0:
            raise ParameterError("est_bandwidth", f"must be > 0 rad/s (got {bandwidth!r})")
        if not controlled <= model.n_modes:
            raise ParameterError("observer_modes", f"must be 0 or at least the {controlled} "
                                 f"controlled modes (got {model.n_modes})")
        self.model, self.n = model, controlled
        self.n_model = model.n_modes
        self.bandwidth = bandwidth
        self.lowpass_hz, self.lowpass_order = lowpass_hz, lowpass_order
        self.n_patches = model.n_patches
        self.filter = checked_pinv(model.sensor[:, :controlled], "observe",
                                   model.modes[:controlled])  # (n, P): the first sample only
        self.n_lowpass = lowpass_order * self.n_patches if lowpass_hz > 0 else 0
        self.n_states = 2 * self.n_model + controlled + self.n_lowpass
        self._dt = -1.0
        self.reset()

    def _lowpass(self, dt: float) -> tuple[np.ndarray, ...]:
        return sensor_lowpass(self.lowpass_hz, self.lowpass_order, dt, self.n_patches)

    def _discretize(self, dt: float) -> None:
        model, n, no, p = self.model, self.n, self.n_model, self.n_patches
        plate = sampled_plate(model, dt)
        nx, nf = 2 * no, self.n_lowpass
        ns = self.n_states
        phi = np.zeros((ns, ns))
        gamma = np.zeros((ns, p))
        phi[:nx, :nx] = plate.A
        # a = d / m of the controlled modes, held over the step: the force m a through G
        phi[:nx, nx:nx + n] = plate.G[:, :n] * model.mass[:n]
        phi[nx:nx + n, nx:nx + n] = np.eye(n)
        gamma[:nx] = plate.B
        if nf:
            fa, fb, fc, fd = self._filter_matrices = self._lowpass(dt)
            phi[nx + n:, :nx] = fb @ plate.C
            phi[nx + n:, nx + n:] = fa
            h = np.hstack([fd @ plate.C, np.zeros((p, n)), fc])
        else:
            h = np.hstack([plate.C, np.zeros((p, n))])
            self._filter_matrices = (np.zeros((0, 0)), np.zeros((0, p)), np.zeros((p, 0)),
                                     np.eye(p))
        # Weights (module docstring), densities made per-step variances.
        r_c = 1.0
        column = np.linalg.norm(model.sensor, axis=0)
        column = np.maximum(column, SENSED_FLOOR * column.max())
        w = self.bandwidth
        q = np.zeros((ns, ns))
        q[nx:nx + n, nx:nx + n] = np.diag(w**6 * r_c / column[:n] ** 2 * dt)
        g_res = plate.G[:, n:] * model.mass[n:]  # an acceleration held over the step
        q[:nx, :nx] = g_res @ np.diag(w**4 * r_c / column[n:] ** 2 / dt) @ g_res.T
        r = np.eye(p) * r_c / dt
        # Scaled states (volts at each sensor, volts per step, ...) condition the Riccati
        # equation: q by s_i, q' by s_i dt, a by s_i dt^2; the filter states are volts.
        scale = np.concatenate([column, column * dt, column[:n] * dt * dt, np.ones(nf)])
        phi_s = phi * scale[:, None] / scale[None, :]
        h_s = h / scale[None, :]
        q_s = q * scale[:, None] * scale[None, :]
        try:
            cov = stabilising_riccati(phi_s.T, h_s.T, q_s, r)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise ParameterError(("observer_modes", "sensor_lowpass_hz", "est_bandwidth"),
                                 f"the residual-mode observer has no stabilising Kalman gain at "
                                 f"step {dt:g} s ({exc})") from None
        gain_s = cov @ h_s.T @ np.linalg.inv(h_s @ cov @ h_s.T + r)
        gain = gain_s / scale[:, None]
        self._phi, self._gamma, self._h, self._gain = phi, gamma, h, gain
        self._dt = dt

    def observer_model(self, dt: float, actuator: np.ndarray) -> ObserverModel:
        """The observer and its sensor low-pass as one linear system at step ``dt``
        (``ObserverModel``; it takes the applied voltages, so ``actuator`` is not needed). Its
        state is [p; the low-pass's]; the corrected vector [c; the low-pass's state; y].
        """
        if dt != self._dt:
            self._discretize(dt)
        n, no, ns, nf, p = self.n, self.n_model, self.n_states, self.n_lowpass, self.n_patches
        fa, fb, fc, fd = self._filter_matrices
        gain, h = self._gain, self._h
        m = np.zeros((ns + nf + p, ns + nf))
        m[:ns, :ns] = np.eye(ns) - gain @ h
        m[:ns, ns:] = gain @ fc
        m[ns:ns + nf, ns:] = np.eye(nf)
        big_n = np.vstack([gain @ fd, np.zeros((nf, p)), np.eye(p)])
        pick = np.zeros((2 * n, ns + nf + p))
        pick[:n, :n] = np.eye(n)
        pick[n:, no:no + n] = np.eye(n)
        phi = np.zeros((ns + nf, ns + nf + p))
        phi[:ns, :ns] = self._phi
        phi[ns:, ns:ns + nf] = fa
        phi[ns:, ns + nf:] = fb
        gamma = np.vstack([self._gamma, np.zeros((nf, p))])
        return ObserverModel(m, big_n, pick, phi, gamma)

    def step_matrices(self, dt: float) -> StepMatrices:
        if dt != self._dt:
            self._discretize(dt)
        n, no, nf, p = self.n, self.n_model, self.n_lowpass, self.n_patches
        start = np.zeros((self.n_states, p))
        start[:n] = self.filter
        settled = self.settled_lowpass()
        if nf:
            start[-nf:] = settled
        pick = np.column_stack([np.arange(n), no + np.arange(n), 2 * no + np.arange(n)])
        return StepMatrices(*self._filter_matrices, settled, start, np.eye(p), self._h,
                            self._gain, self._phi, self._gamma, pick, voltage_input=True)

    def _publish(self) -> None:
        n, no = self.n, self.n_model
        c = self.corrected
        self.current = np.column_stack([c[:n], c[no:no + n], c[2 * no:2 * no + n]])

    def correct(self, v_sens: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Estimate (q, q') of the controlled modes at the current sample."""
        if dt != self._dt:
            self._discretize(dt)
        y = np.asarray(v_sens, dtype=float)
        if not self.started:
            # First sample: the controlled modes' positions from the modal filter, the rest at
            # rest, and the low-pass settled on this reading (so it sees no step).
            self.predicted_state = np.zeros(self.n_states)
            self.predicted_state[:self.n] = self.filter @ y
            if self.n_lowpass:
                settled = self.settled_lowpass() @ y
                self.predicted_state[-self.n_lowpass:] = settled
                self.lowpass_state = settled
            self.started = True
        z = self.low_pass(y)
        p = self.predicted_state
        self.corrected = p + self._gain @ (z - self._h @ p)
        self._publish()
        return self.current[:, 0], self.current[:, 1]

    def predict(self, modal_force: np.ndarray, voltages: np.ndarray) -> None:
        """Propagate to the next sample with the voltages applied over the step (P)."""
        self.predicted_state = self._phi @ self.corrected + self._gamma @ voltages


class RollOffEstimator(LowPassedEstimator):
    """The modal estimator behind a sensor low-pass that its per-mode observers model (see
    the module docstring): a roll-off of the controller at the residual modes whose lag at the
    controlled modes the estimate does not have.

    Each sensor sample passes the low-pass (``sensor_lowpass``), the modal filter makes the
    low-passed modal signals z = S^+ LP(v_sens), and per mode a current observer of
    [q, q', a, the low-pass's states driven by q] is corrected by z_i. Its error poles are the
    modal estimator's three (``bandwidth``, ``damping``) and the low-pass's own: the observer
    leaves the filter's dynamics alone instead of undoing them, so the estimate's gain from
    the sensors falls off above the corner as the low-pass does.
    """

    def __init__(self, sensor: np.ndarray, modes: tuple[tuple[int, int], ...],
                 omega: np.ndarray, zeta: np.ndarray, mass: np.ndarray, bandwidth: float,
                 damping: float, lowpass_hz: float, lowpass_order: int) -> None:
        check_poles(bandwidth, damping)
        self.filter = checked_pinv(sensor, "observe", modes)  # (N, P)
        self.omega, self.zeta, self.mass = omega, zeta, mass
        self.bandwidth, self.damping = bandwidth, damping
        self.lowpass_hz, self.lowpass_order = lowpass_hz, lowpass_order
        self.n, self.n_patches = len(modes), sensor.shape[0]
        self.block = 3 + lowpass_order  # states per mode
        self.n_states = self.n * self.block
        self.n_lowpass = lowpass_order * self.n_patches
        self._dt = -1.0
        self.reset()

    def _discretize(self, dt: float) -> None:
        n, k, order = self.n, self.block, self.lowpass_order
        self._filter_matrices = sensor_lowpass(self.lowpass_hz, order, dt, self.n_patches)
        fa, fb, fc, fd = sensor_lowpass(self.lowpass_hz, order, dt, 1)
        poles = np.concatenate([estimator_poles(self.bandwidth, self.damping, dt),
                                np.linalg.eigvals(fa)])
        # Scaled states (q, q' dt, a dt^2, filter states as q) condition the pole placement.
        scale = np.concatenate([[1.0, dt, dt * dt], np.ones(order)])
        phi = np.zeros((n * k, n * k))
        gamma = np.zeros((n * k, n))
        gain = np.zeros((n * k, n))
        h = np.zeros((n, n * k))
        for i in range(n):
            mode_phi, mode_gamma = mode_step(self.omega[i], self.zeta[i], self.mass[i], dt)
            block = np.zeros((k, k))
            block[:3, :3] = mode_phi
            block[3:, 0] = fb[:, 0]
            block[3:, 3:] = fa
            row = np.concatenate([[fd[0, 0], 0.0, 0.0], fc[0]])
            # Error of the current estimator: e+ = A (I - L H) e = (A - K H) e with K = A L,
            # placed as the dual problem; the low-pass's poles stay where they are.
            a_s = block * scale[:, None] / scale[None, :]
            k_gain = observer_gain(a_s, row / scale, poles) / scale
            blk = slice(k * i, k * i + k)
            phi[blk, blk], gamma[k * i:k * i + 3, i] = block, mode_gamma
            gain[blk, i], h[i, blk] = np.linalg.solve(block, k_gain), row
        self._phi, self._gamma, self._gain, self._h = phi, gamma, gain, h
        self._dt = dt

    def observer_model(self, dt: float, actuator: np.ndarray) -> ObserverModel:
        """The estimator and its low-pass as one linear system at step ``dt``
        (``ObserverModel``): state [p; the low-pass's], corrected vector [c; the low-pass's
        state; y]; ``actuator`` (N, P) makes the modal force of the applied voltages.
        """
        if dt != self._dt:
            self._discretize(dt)
        n, k, ns, nf, p = self.n, self.block, self.n_states, self.n_lowpass, self.n_patches
        fa, fb, fc, fd = self._filter_matrices
        gain, h, modal = self._gain, self._h, self.filter
        m = np.zeros((ns + nf + p, ns + nf))
        m[:ns, :ns] = np.eye(ns) - gain @ h
        m[:ns, ns:] = gain @ modal @ fc
        m[ns:ns + nf, ns:] = np.eye(nf)
        big_n = np.vstack([gain @ modal @ fd, np.zeros((nf, p)), np.eye(p)])
        pick = np.zeros((2 * n, ns + nf + p))
        for i in range(n):
            pick[i, k * i], pick[n + i, k * i + 1] = 1.0, 1.0
        phi = np.zeros((ns + nf, ns + nf + p))
        phi[:ns, :ns] = self._phi
        phi[ns:, ns:ns + nf] = fa
        phi[ns:, ns + nf:] = fb
        gamma = np.vstack([self._gamma @ actuator, np.zeros((nf, p))])
        return ObserverModel(m, big_n, pick, phi, gamma)

    def correct(self, v_sens: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Estimate (q, q') at the current sample from the sensor voltages."""
        if dt != self._dt:
            self._discretize(dt)
        y = np.asarray(v_sens, dtype=float)
        k = self.block
        if not self.started:
            # First sample: positions from the modal filter, the low-pass settled on this
            # reading (in the observer's model too), velocity and force unknown (zero).
            self.lowpass_state = self.settled_lowpass() @ y
            q_m = self.filter @ y
            settled = np.linalg.solve(np.eye(self.lowpass_order) - self._phi[3:k, 3:k],
                                      self._phi[3:k, 0])
            self.predicted_state = np.zeros(self.n_states)
            for i in range(self.n):
                self.predicted_state[k * i] = q_m[i]
                self.predicted_state[k * i + 3:k * i + k] = settled * q_m[i]
            self.started = True
        z = self.low_pass(y)
        p = self.predicted_state
        self.corrected = p + self._gain @ (self.filter @ z - self._h @ p)
        c = self.corrected.reshape(self.n, k)
        self.current = c[:, :3].copy()
        return self.current[:, 0], self.current[:, 1]

    def predict(self, modal_force: np.ndarray, voltages: np.ndarray) -> None:
        """Propagate to the next sample with the modal force applied over the step (N)."""
        self.predicted_state = self._phi @ self.corrected + self._gamma @ modal_force

    def step_matrices(self, dt: float) -> StepMatrices:
        if dt != self._dt:
            self._discretize(dt)
        n, k = self.n, self.block
        settled = np.linalg.solve(np.eye(self.lowpass_order) - self._phi[3:k, 3:k],
                                  self._phi[3:k, 0])
        per_mode = np.zeros((self.n_states, n))  # p of the first sample from q_m = S^+ y
        for i in range(n):
            per_mode[k * i, i] = 1.0
            per_mode[k * i + 3:k * i + k, i] = settled
        pick = k * np.arange(n)[:, None] + np.arange(3)[None, :]
        return StepMatrices(*self._filter_matrices, self.settled_lowpass(),
                            per_mode @ self.filter, self.filter, self._h, self._gain,
                            self._phi, self._gamma, pick, voltage_input=False)



Estimator = ModalEstimator | RollOffEstimator | ResidualModeObserver
"""The estimators a controller may have (``laws.base.make_estimator`` picks one)."""
