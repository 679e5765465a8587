"""The FAT laws (function approximation technique): FAT-VVEC, FAT-FBL and FAT-BSC.

Regulation to q_d = 0: e = q^, s = e' + Lambda e, r = -Lambda e, r' = -Lambda e'.
The plant (paper Eq. 11a) is M q'' + eta(q, q', t) = u with eta = C q' + K q + sigma(q) + d.

FAT-VVEC (paper Eqs. 26-30, signs corrected)::

    u = M^ r' + eta^ - K_ds s - kappa sat(s / Phi),
    W^_eta' = -Q_eta phi s^T,   w^_M,ij' = -Q_M phi s_i r'_j.

With V = s^T M s / 2 + sum w~^T Q^-1 w~ / 2 the paper's printed '+' makes V' grow by
2 s^T W~^T phi; '-' cancels it, leaving V' = -s^T K_ds s - kappa s^T sat(s/Phi) + (approximation
error terms).

FAT-FBL (Eqs. 12-19): u = M^ v + eta^, v = q_d'' - K_d e' - K_p e; with x = [e; e'],
A = [[0, I], [-K_p, -K_d]], B = [0; I] and A^T P + P A = -Theta I (scipy), the updates are driven
by y = B^T P x: W^_eta' = -Q_eta phi y^T, w^_M,ij' = -Q_M phi y_i v_j. M^ starts at the nominal
modal mass (M^(0) = 0 would remove all feedback) and is projected to stay >= m_min_ratio M_nom.

FAT-BSC (Eqs. 37-45, corrected: f = -M^-1 eta, g = M^-1): z1 = e, alpha = -c1 z1,
z2 = q' - alpha, nu = alpha' - z1 - c2 z2 with alpha' = -c1 e'::

    u = M^ nu + eta^ - kappa sat(z2 / Phi)   (M^ is never inverted),
    W^_eta' = -Q_eta phi z2^T, w^_M,ij' = -Q_M phi z2_i nu_j,

from V = z1^T M z1 / 2 + z2^T M z2 / 2 + sum w~^T Q^-1 w~ / 2. M^ starts nominal, projected as FBL.

Defaults. The paper's gains where it gives them: Lambda = 20, Q_M = 0.01, Q_eta = 75,
K_ds = 300 (all times I). FBL (K_p, K_d) and BSC (c1, c2) default to the values whose
linear feedback with the nominal mass equals VVEC's: M_nom K_d = K_ds, M_nom K_p = K_ds Lambda,
c1 = Lambda, M_nom (c1 + c2) = K_ds; so the comparison is between adaptation schemes, not gains.
Robust term: kappa = 0.5 N with boundary layer Phi = 0.01 m/s (sat instead of sgn).

Drift protection of the weights (``drift``): 1 = projection (default): each W^_eta column is
kept in the ball norm(w) <= w_max (N), each M^ weight vector in norm(w) <= m_max (kg); 2 = sigma
modification, W' = (adaptation term) - sigma_leak (W - W(0)) (eta^ leaks to 0, M^ to its
start), sigma_leak a rate (1/s), the same for both weight sets whatever Q_eta and Q_M are: a
weight left without a driver decays with the time constant 1/sigma_leak. The leak is applied
exactly over the step, W - W(0) times exp(-sigma_leak h), so it is stable for every step size;
0 = none.

Adaptation under actuator limits (``saturation_adaptation``, FAT laws). 0 = freeze (default):
no update on a step where a limit acted (anti-windup; the weights learn only from unclipped
steps). 1 = augmented error (after Karason and Annaswamy, "Adaptive control in the presence of
input constraints", IEEE TAC 39(11), 1994): with the shortfall du = B (v - v_desired), the modal
force the limits took away, enters the error dynamics like the weight errors do (VVEC:
M s' = -K_ds s + (weight-error terms) + du), so learning on the driver y = D [e; e'] (VVEC: s)
of a clipped step integrates a force that was never applied (windup). Filter du through the
loop it passes: chi = [chi_e; chi_e'] per mode with::

    m chi_e'' + c chi_e' + k chi_e = F_fb chi + du

(the law's linear loop around the nominal plate, F_fb = ``linear_parts`` feedback: for VVEC
F_fb chi = -(K_ds + kappa/Phi)(chi_e' + Lambda chi_e)), integrated exactly for du held over the
step, and adapt on y_aug = y - D chi (VVEC: s_aug = s - chi_s, chi_s = chi_e' + Lambda chi_e):
the driver the unclipped command would have produced. If eta^ cancelled the plate's stiffness
and damping too, this would reduce to Karason-Annaswamy's chi_s' = -(K_ds/m) chi_s + du/m; but
eta^ is a function of time, so the deviation a shortfall causes meets the plate's own k and c,
and the filter keeps them (the reduced filter, tried, wound the weights up within 1 s where
the demand stays above the limit). chi is a stable linear filter of a bounded shortfall; drift
protection acts on the augmented update as on the plain one, and it is needed: where the
demand stays infeasible (most steps clipped) the weights still grow slowly, so set the
projection bound w_max to the size of the load (a few times the unclipped loop's weights).
Without a limit acting du = 0, chi stays 0 and the law is freeze's exactly.

Gains in physical terms (alternatives to the raw gains; 0 = use the raw gain):

* ``adapt_time`` tau (FAT laws): the time constant of the adaptation's integral action against a
  quasi-static load. With the driver y = d_p q + d_v q' (VVEC: s, d_p = Lambda, d_v = 1) and the
  law's position gain k_fb, the quasi-static loop (k + k_fb) q + Q C (d_p + d_v s) q / s = f has
  its pole at -1/tau for Q_eta_i = (k_i + k_fb_i) / (C (d_p tau - d_v)), C = sum_m c_m /
  (1 + (omega_m tau)^2) the basis's resonator bank seen at that pole (``kernel_weight``:
  1 for fold when tau is long against the window, 1.12 for restart). So Q_eta becomes a per-mode
  vector (W^_eta column i adapts with Q_eta_i); Q_M = Q_eta_1 0.01/75, the paper's ratio. This is
  the pole of the linear equivalent, which holds when tau spans several periods of the basis, so
  the kernel averages (below 5 periods it is refused): with the fold mapping the simulated decay
  matches it (tested within 10 %); with the restarted window the basis's jump at each restart
  makes a ripple at the window's harmonics, near the plate's modes, and the decay is only roughly
  exponential, so there the mapping is indicative. FBL's driver B^T P x is mostly velocity
  (d_v / d_p = 20 s at the defaults): its adapt_time must exceed that.
* ``period`` (FAT laws): the disturbance period; > 0 selects the restarted window of that length
  (``fat_mapping = 1``, ``fat_window = period``), which makes the basis's resonators sit on the
  disturbance's harmonics (a repetitive controller).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from scipy.linalg import block_diag, expm, solve_continuous_lyapunov

from fmu_runtime.errors import ParameterError
from fmu_runtime.parameters import parameter

from ..basis import FOLD, MAX_BASIS, RESTART, ChebyshevBasis
from ..native_laws import KernelBinding
from ..registry import register_law
from .base import CommonGains, LinearLaw, ModalController, damping_gains

DRIFT_NONE, DRIFT_PROJECTION, DRIFT_SIGMA = 0, 1, 2
SATURATION_FREEZE, SATURATION_AUGMENTED = 0, 1


def sat(x: np.ndarray) -> np.ndarray:
    """Saturation to [-1, 1] (np.clip is slow on tiny arrays)."""
    return np.minimum(np.maximum(x, -1.0), 1.0)


Q_M_PER_Q_ETA = 0.01 / 75.0
"""Q_M / Q_eta when ``adapt_time`` sets the adaptation gains: the paper's ratio."""


@dataclass(frozen=True)
class FatGains(CommonGains):
    """Settings of the function-approximation adaptation (VVEC, FBL, BSC)."""

    Q_M: float = parameter(0.01, "kg.s2/m2", "adaptation gain of the inertia weights (Q_M I, "
                           "positive semi-definite)", ge=0.0)
    Q_eta: float = parameter(75.0, "N/m", "adaptation gain of the eta weights (Q_eta I, "
                             "positive semi-definite)", ge=0.0)
    kappa: float = parameter(0.5, "N", "robust term amplitude, kappa sat(s/Phi)", ge=0.0)
    Phi: float = parameter(0.01, "m/s", "boundary layer of the robust term", gt=0.0)
    fat_n: int = parameter(15, None, "number of Chebyshev basis functions", ge=1,
                           le=MAX_BASIS)
    fat_window: float = parameter(2.0, "s", "time window mapped onto [-1, 1] for the Chebyshev "
                                  "basis", gt=0.0)
    fat_mapping: int = parameter(
        FOLD, None, "time mapping: 0 fold tau = cos(pi t/T), 1 restart every window",
        items=(("fold", "tau = cos(pi t / fat_window), smooth for every t"),
               ("restart", "tau restarts every fat_window (a repetitive basis)")))
    drift: int = parameter(
        DRIFT_PROJECTION, None, "weight drift protection: 0 none, 1 projection, 2 sigma "
                                "modification",
        items=(("none", "no drift protection"),
               ("projection", "weights kept in balls of radius w_max, m_max"),
               ("sigma", "sigma modification: leakage sigma_leak toward the start")))
    saturation_adaptation: int = parameter(
        SATURATION_FREEZE, None, "adaptation while the actuator clips: 0 freeze, 1 augmented "
                                 "error (Karason-Annaswamy)",
        items=(("freeze", "no learning on a clipped or slew-limited step (anti-windup)"),
               ("augmented", "keep learning on the error minus the filtered force shortfall")))
    w_max: float = parameter(1e3, "N", "projection bound of each eta weight vector", gt=0.0)
    m_max: float = parameter(1e2, "kg", "projection bound of each inertia weight vector",
                             gt=0.0)
    sigma_leak: float = parameter(0.75, "1/s", "sigma-modification leakage rate toward the "
                                  "start weights, both weight sets (drift = 2)", ge=0.0)
    adapt_time: float = parameter(0.0, "s", "adaptation time constant against a quasi-static "
                                  "load; > 0 sets Q_eta per mode and Q_M = Q_eta 0.01/75; 0 = "
                                  "use Q_eta, Q_M", ge=0.0, zero_means="use Q_eta and Q_M")
    period: float = parameter(0.0, "s", "disturbance period; > 0 selects the restarted window "
                              "(fat_mapping = 1) of this length; 0 = use fat_window", ge=0.0,
                              zero_means="use fat_window and fat_mapping")


@dataclass(frozen=True)
class VvecGains(FatGains):
    Lambda: float = parameter(20.0, "1/s", "sliding-surface slope, s = e' + Lambda e (Lambda I)",
                              gt=0.0)
    K_ds: float = parameter(300.0, "N.s/m", "feedback gain on s (K_ds I)", gt=0.0)
    zeta_add: float = parameter(0.0, "1", "added damping ratio of every mode; > 0 sets K_ds per "
                                "mode; 0 = use K_ds", ge=0.0, lt=1.0, zero_means="use K_ds")


@dataclass(frozen=True)
class NominalMassGains(FatGains):
    """Laws whose inertia estimate starts at the nominal mass and is kept above a floor."""

    m_min_ratio: float = parameter(0.1, "1", "floor of the inertia estimate as a fraction of "
                                   "the nominal mass", gt=0.0, le=1.0)


@dataclass(frozen=True)
class FblGains(NominalMassGains):
    K_p: float = parameter(0.0, "1/s2", "position gain of v = -K_d e' - K_p e; 0 = "
                           "VVEC-equivalent default K_ds Lambda / M_nom", ge=0.0,
                           zero_means="the VVEC-equivalent default")
    K_d: float = parameter(0.0, "1/s", "velocity gain of v = -K_d e' - K_p e; 0 = "
                           "VVEC-equivalent default K_ds / M_nom", ge=0.0,
                           zero_means="the VVEC-equivalent default")
    Theta: float = parameter(1.0, "1", "right-hand side of A^T P + P A = -Theta I", gt=0.0)


@dataclass(frozen=True)
class BscGains(NominalMassGains):
    c1: float = parameter(20.0, "1/s", "backstepping gain of z1", gt=0.0)
    c2: float = parameter(0.0, "1/s", "backstepping gain of z2; 0 = VVEC-equivalent default "
                          "K_ds / M_nom - c1", ge=0.0, zero_means="the VVEC-equivalent default")


def resonator_bank(driver: np.ndarray, feedback: np.ndarray, q_eta: np.ndarray,
                   basis: ChebyshevBasis, h: float) -> LinearLaw:
    """u = feedback e + eta^ with the LTI part of eta^_k = -Q_eta h sum_{j<k} K(t_k - t_j)
    y_j, y = driver e (N x 2N, mode i adapts on y_i): per mode and harmonic a state
    r_{k+1} = a (r_k + y_k), a = exp(j omega_m h), in real form (two states, one for m = 0).
    """
    n = driver.shape[0]
    omega, weights = basis.harmonics(h)
    keep = weights > 1e-9 * weights.max()  # a weightless resonator is not part of the law
    omega, weights = omega[keep], weights[keep]
    blocks_a, rows_b, cols_c = [], [], []
    for i in range(n):
        for w_m, c_m in zip(omega, weights, strict=True):
            theta = w_m * h
            if abs(math.sin(theta)) < 1e-12:  # 0 Hz or the Nyquist frequency: a real pole
                a = np.array([[math.cos(theta)]])
                b = a[:, 0]
                c = np.array([c_m])
            else:
                a = np.array([[math.cos(theta), -math.sin(theta)],
                              [math.sin(theta), math.cos(theta)]])
                b = a[:, 0]
                c = np.array([c_m, 0.0])
            blocks_a.append(a)
            rows_b.append(np.outer(b, driver[i]))
            col = np.zeros((n, len(c)))
            col[i] = -q_eta[i] * h * c
            cols_c.append(col)
    a_all = block_diag(*blocks_a) if blocks_a else np.zeros((0, 0))
    b_all = np.vstack(rows_b) if rows_b else np.zeros((0, 2 * n))
    c_all = np.hstack(cols_c) if cols_c else np.zeros((n, 0))
    return LinearLaw(a_all, b_all, c_all, feedback, exact=bool(np.all(q_eta == 0.0)))


def kernel_weight(basis: ChebyshevBasis, time_constant: float) -> float:
    """The basis's resonator bank seen by a pole at -1/time_constant: sum c_m /
    (1 + (omega_m tau)^2) (the integrator counts fully, fast harmonics average out).
    """
    omega, weights = basis.harmonics(basis.window / 4096)
    return float(np.sum(weights / (1.0 + (omega * time_constant) ** 2)))


def adaptation_gains(parts: tuple[np.ndarray, np.ndarray], stiffness: np.ndarray,
                     basis: ChebyshevBasis, time_constant: float) -> np.ndarray:
    """Per-mode Q_eta whose integral action against a quasi-static load has this time constant.

    With the driver y = d_p q + d_v q' and the law's position gain k_fb, the quasi-static loop
    (k + k_fb) q + Q C (d_p + d_v s) q / s = f has its pole at s = -1/tau for
    Q = (k + k_fb) / (C (d_p tau - d_v)), C = ``kernel_weight`` at tau.
    """
    driver, feedback = parts
    n = len(stiffness)
    d_p, d_v = np.diag(driver[:, :n]), np.diag(driver[:, n:])
    k_total = stiffness - np.diag(feedback[:, :n])
    lever = d_p * time_constant - d_v
    if np.any(lever <= 0):
        raise ParameterError("adapt_time", f"= {time_constant:g} s is too short: it must "
                             f"exceed {float(np.max(d_v / d_p)):.3g} s (the sliding surface's "
                             "own time constant)")
    return k_total / (kernel_weight(basis, time_constant) * lever)


FatGainsT = TypeVar("FatGainsT", bound=FatGains)


class FatController(ModalController[FatGainsT]):
    """Adaptive weights W^_eta (n x N) and W^_M (n x N x N) on a Chebyshev basis of time."""

    gains_type = FatGains
    initial_mass_ratio: float = 0.0  # M^(0) = ratio * M_nom (1 for NominalMassGains laws)
    # The adaptation sign of the Lyapunov design; the paper prints +1 for VVEC (unstable).
    adaptation_sign: float = -1.0

    def setup(self) -> None:
        g = self.gains
        if g.period > 0:
            self.basis = ChebyshevBasis(g.fat_n, g.period, RESTART)
        else:
            self.basis = ChebyshevBasis(g.fat_n, g.fat_window, g.fat_mapping)
        self.q_eta = np.full(self.n_modes, g.Q_eta)
        self.q_m = g.Q_M
        if isinstance(g, NominalMassGains):
            self.m_floor = g.m_min_ratio * self.m_nom
            self.initial_mass_ratio = 1.0
        else:
            self.m_floor = np.zeros(self.n_modes)
        # VVEC-equivalent linear feedback per unit nominal mass, for the laws' defaults.
        vvec = VvecGains()
        m_ref = float(np.mean(self.m_nom))
        self.equivalent_damping = vvec.K_ds / m_ref  # 1/s
        self.equivalent_stiffness = vvec.K_ds * vvec.Lambda / m_ref  # 1/s^2

    def linear_parts(self) -> tuple[np.ndarray, np.ndarray]:
        """(driver, feedback), both N x 2N on e = [q^; q^']: the weights adapt on y = driver e,
        and the law without its adaptation is u = feedback e (robust term linearized).
        """
        raise NotImplementedError

    def derive_gains(self) -> None:
        g = self.gains
        self.driver_matrix = self.linear_parts()[0]  # driver = D [e; e']
        self._filter_step = -1.0
        if g.adapt_time > 0:
            if g.adapt_time < 5 * self.basis.period:
                raise ParameterError(
                    "adapt_time", f"= {g.adapt_time:g} s is shorter than 5 periods of the "
                    f"basis ({5 * self.basis.period:g} s; the period is 2 fat_window for fold, "
                    "the window for restart): the adaptation's kernel does not average over "
                    "it; shorten 'fat_window' or choose a longer 'adapt_time'",
                    also=("fat_window",))
            self.q_eta = adaptation_gains(self.linear_parts(), self.nominal.stiffness,
                                          self.basis, g.adapt_time)
            self.q_m = float(self.q_eta[0]) * Q_M_PER_Q_ETA

    def linear_law(self, h: float) -> LinearLaw:
        driver, feedback = self.linear_parts()
        return resonator_bank(driver, feedback, self.q_eta, self.basis, h)

    def reset_law(self) -> None:
        n, nb = self.n_modes, self.basis.n
        self.w_eta = np.zeros((nb, n))
        # W^_M stored as (n_basis, N*N): M^ = (phi @ W^_M) reshaped to N x N.
        w_m = np.zeros((nb, n, n))
        w_m[0] = np.diag(self.initial_mass_ratio * self.m_nom)  # T_0 = 1
        self.w_m = w_m.reshape(nb, n * n)
        self.w_m_start = self.w_m.copy()
        self.driver = np.zeros(n)  # s, y or z2: what the weights adapt on
        self.regressor = np.zeros(n)  # r', v or nu: what multiplies M^
        self.phi = self.basis(0.0)
        self._diag = np.arange(n) * (n + 1)  # flat indices of M^'s diagonal
        self.has_floor = bool(np.any(self.m_floor > 0))
        # The augmented error's filter state [chi_q; chi_q'] (2 x N), zero until a limit acts.
        self.chi = np.zeros((2, n))
        self.chi_active = False

    def estimates(self, phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(M^, eta^) at basis values phi; the diagonal of M^ kept >= the floor."""
        m_flat = phi @ self.w_m
        if self.has_floor:
            m_flat[self._diag] = np.maximum(m_flat[self._diag], self.m_floor)
        n = self.n_modes
        return m_flat.reshape(n, n), phi @ self.w_eta

    def shortfall_dynamics(self) -> np.ndarray:
        """(N, 2, 2): per mode, the state matrix on [e; e'] of the law's linear loop around the
        nominal plate, m e'' + c e' + k e = feedback [e; e'] + du (the path of a force
        shortfall du / m to the adaptation's driver).
        """
        n = self.n_modes
        feedback = self.linear_parts()[1]
        m, nominal = self.m_nom, self.nominal
        stiffness = nominal.stiffness - np.diag(feedback[:, :n])
        damping = nominal.damping - np.diag(feedback[:, n:])
        a = np.zeros((n, 2, 2))
        a[:, 0, 1] = 1.0
        a[:, 1, 0], a[:, 1, 1] = -stiffness / m, -damping / m
        return a

    def shortfall_filter(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """(Phi (N, 2, 2), Gamma (N, 2)): chi_{k+1} = Phi chi_k + Gamma du_k / m, exact for a
        shortfall held over the step.
        """
        if h != self._filter_step:
            a = self.shortfall_dynamics()
            n = self.n_modes
            self._filter = (np.empty((n, 2, 2)), np.empty((n, 2)))
            for i in range(n):
                aug = np.zeros((3, 3))
                aug[:2, :2] = a[i]
                aug[1, 2] = 1.0
                e = expm(aug * h)
                self._filter[0][i], self._filter[1][i] = e[:2, :2], e[:2, 2]
            self._filter_step = h
        return self._filter

    def adapt(self, t: float, h: float) -> None:
        g = self.gains
        augmented = g.saturation_adaptation == SATURATION_AUGMENTED
        if self.saturated and not augmented:
            return  # anti-windup: no learning from a force that was not applied
        phi, s, r = self.phi, self.driver, self.regressor
        if augmented:
            shortfall = self.force_shortfall
            if self.chi_active:
                # The error the commanded (unclipped) force would have left: s - D chi.
                s = s - self.driver_matrix @ self.chi.ravel()
            if shortfall is not None or self.chi_active:
                self.chi_active = True
                transition, gamma = self.shortfall_filter(h)
                chi = np.einsum("nij,jn->in", transition, self.chi)
                if shortfall is not None:
                    chi += gamma.T * (shortfall / self.m_nom)
                self.chi = chi
        step_eta = (self.adaptation_sign * h) * phi
        step_m = (self.adaptation_sign * h * self.q_m) * phi
        if g.drift == DRIFT_SIGMA:
            # Leak toward the start values (eta^ toward 0, M^ toward its start) at the rate
            # sigma_leak, exact over the step; math.exp, as the kernel's libm exp.
            kept = math.exp(-g.sigma_leak * h)
            self.w_eta *= kept
            self.w_m -= (1.0 - kept) * (self.w_m - self.w_m_start)
        self.w_eta += np.multiply.outer(step_eta, self.q_eta * s)
        self.w_m += np.multiply.outer(step_m, np.multiply.outer(s, r).ravel())
        if g.drift == DRIFT_PROJECTION:
            _project_columns(self.w_eta, g.w_max)
            _project_columns(self.w_m, g.m_max)
        if self.has_floor:
            # Projection onto {w : w . phi >= m_floor} for each diagonal entry of M^.
            deficit = self.m_floor - phi @ self.w_m[:, self._diag]
            if np.any(deficit > 0):
                self.w_m[:, self._diag] += np.multiply.outer(phi / (phi @ phi),
                                                             np.maximum(deficit, 0.0))

    def law_state(self) -> dict[str, Any]:
        return {"w_eta": self.w_eta.tolist(), "w_m": self.w_m.tolist(),
                "driver": self.driver.tolist(), "regressor": self.regressor.tolist(),
                "phi": self.phi.tolist(), "chi": self.chi.tolist(),
                "chi_active": self.chi_active}

    def load_law_state(self, state: dict[str, Any]) -> None:
        self.w_eta = np.array(state["w_eta"], dtype=float)
        self.w_m = np.array(state["w_m"], dtype=float)
        self.driver = np.array(state["driver"], dtype=float)
        self.regressor = np.array(state["regressor"], dtype=float)
        self.phi = np.array(state["phi"], dtype=float)
        self.chi = np.array(state["chi"], dtype=float).reshape(2, self.n_modes)
        self.chi_active = bool(state["chi_active"])

    def weight_norm(self) -> float:
        return float(np.sqrt(np.sum(self.w_eta**2) + np.sum(self.w_m**2)))


    def fat_binding(self, law: str, **scalars: float) -> KernelBinding:
        """The kernel binding the three FAT laws share; ``scalars``: the law's own gains."""
        g = self.gains
        basis = self.basis  # the restarted window when ``period`` is set

        def for_step(h: float) -> dict[str, Any]:
            if not g.saturation_adaptation:
                return {}
            transition, gamma = self.shortfall_filter(h)  # the numpy law's own matrices
            return {"chi_phi": transition, "chi_gamma": gamma}

        return KernelBinding(
            law,
            scalars={"n_basis": basis.n, "mapping": basis.mapping, "window": basis.window,
                     "Q_M": self.q_m, "kappa": g.kappa, "Phi": g.Phi, "drift": g.drift,
                     "w_max": g.w_max, "m_max": g.m_max, "sigma_leak": g.sigma_leak,
                     "has_floor": int(self.has_floor),
                     "saturation_adaptation": g.saturation_adaptation, **scalars},
            arrays={"m_floor": self.m_floor, "driver_matrix": self.driver_matrix,
                    "mass": self.m_nom},
            shared=(("w_eta", "w_eta"), ("w_m", "w_m"), ("driver", "driver"),
                    ("regressor", "regressor"), ("phi", "phi"), ("q_eta", "q_eta"),
                    ("chi", "chi")),
            inputs=(("w_m_start", "w_m_start"),),
            flags=(("chi_active", "chi_active"),),
            live=(("adaptation_sign", "adaptation_sign"),),
            for_step=for_step)


def _project_columns(w: np.ndarray, bound: float) -> None:
    """Scale every column of w back into the ball of radius ``bound``."""
    flat = w.ravel()
    if flat @ flat <= bound * bound:
        return  # no column can be outside: the usual case, one dot product
    squares = np.einsum("ij,ij->j", w, w)
    if squares.max() > bound * bound:
        over = squares > bound * bound
        w[:, over] *= bound / np.sqrt(squares[over])


@register_law
class VvecController(FatController[VvecGains]):
    """FAT-based virtual velocity error control (the paper's recommended controller)."""

    name = "vvec"
    model_identifier = "ControllerVVEC"
    title = "FAT-based virtual velocity error control (FAT-VVEC), the paper's recommended law"
    gains_type = VvecGains
    tuning = ("K_ds=30:3e4", "Q_eta=10:1e5")

    def setup(self) -> None:
        super().setup()
        g = self.gains
        self.k_ds = np.full(self.n_modes, g.K_ds)
        if g.zeta_add > 0:
            self.k_ds = damping_gains(g.zeta_add, self.m_nom, self.nominal.stiffness, g.Lambda,
                                      g.kappa / g.Phi)

    def delivered_damping(self, amplitude: np.ndarray) -> np.ndarray:
        """Per mode, about the damping ratio ``zeta_add`` delivers when the sliding variable
        s = q' + Lambda q of the mode swings with ``amplitude`` (m/s).

        ``zeta_add`` counts the robust term at its slope kappa / Phi, which it has only inside
        its boundary layer ``|s| < Phi``; beyond it the term acts as its describing function,
        ``(2 kappa / (pi Phi)) (asin r + r sqrt(1 - r^2))``, ``r = Phi / |s|``, smaller. The damping
        coefficient ``K_ds + N(|s|)`` then delivers that share of zeta_add. Without zeta_add (or
        with kappa = 0) the law promises no damping ratio and this is zeta_add itself.
        """
        g = self.gains
        amplitude = np.asarray(amplitude, dtype=float)
        if g.zeta_add <= 0 or g.kappa <= 0:
            return np.full(amplitude.shape, g.zeta_add)
        slope = g.kappa / g.Phi
        ratio = np.minimum(1.0, g.Phi / np.maximum(amplitude, 1e-300))
        robust = 2 * slope / math.pi * (np.arcsin(ratio) + ratio * np.sqrt(1 - ratio**2))
        return g.zeta_add * (self.k_ds + robust) / (self.k_ds + slope)

    def command(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        g = self.gains
        s = qd + g.Lambda * q
        r_dot = -g.Lambda * qd
        phi = self.basis(t)
        m_hat, eta_hat = self.estimates(phi)
        self.phi, self.driver, self.regressor = phi, s, r_dot
        return m_hat @ r_dot + eta_hat - self.k_ds * s - g.kappa * sat(s / g.Phi)

    def to_kernel(self) -> KernelBinding:
        g = self.gains
        binding = self.fat_binding("vvec", Lambda=g.Lambda)
        binding.shared += (("k_ds", "k_ds"),)
        return binding

    def linear_parts(self) -> tuple[np.ndarray, np.ndarray]:
        g = self.gains
        eye = np.eye(self.n_modes)
        surface = np.hstack([g.Lambda * eye, eye])  # s = q' + Lambda q
        m0 = self.initial_mass_ratio * np.diag(self.m_nom)
        feedback = m0 @ np.hstack([0 * eye, -g.Lambda * eye]) \
            - np.diag(self.k_ds + g.kappa / g.Phi) @ surface
        return surface, feedback


@register_law
class FblController(FatController[FblGains]):
    """FAT-based feedback linearization with a Lyapunov-matrix driven update."""

    name = "fbl"
    model_identifier = "ControllerFBL"
    title = "FAT-based adaptive feedback linearization (FAT-FBL)"
    gains_type = FblGains
    tuning = ("K_d=30:3e4", "Q_eta=10:1e5")

    def setup(self) -> None:
        super().setup()
        g = self.gains
        self.K_d = g.K_d if g.K_d > 0 else self.equivalent_damping
        self.K_p = g.K_p if g.K_p > 0 else self.equivalent_stiffness
        n = self.n_modes
        eye, zero = np.eye(n), np.zeros((n, n))
        a = np.block([[zero, eye], [-self.K_p * eye, -self.K_d * eye]])
        self.P = solve_continuous_lyapunov(a.T, -g.Theta * np.eye(2 * n))
        if np.min(np.linalg.eigvalsh(0.5 * (self.P + self.P.T))) <= 0:
            raise ParameterError(("K_p", "K_d"), "the error dynamics are not stable (the "
                                 "Lyapunov matrix P is not positive definite)")
        self.PB = self.P[:, n:]  # P B with B = [0; I]

    def command(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        v = -self.K_d * qd - self.K_p * q
        y = self.PB.T @ np.concatenate([q, qd])  # B^T P x
        phi = self.basis(t)
        m_hat, eta_hat = self.estimates(phi)
        self.phi, self.driver, self.regressor = phi, y, v
        return m_hat @ v + eta_hat

    def to_kernel(self) -> KernelBinding:
        binding = self.fat_binding("fbl", K_p=self.K_p, K_d=self.K_d)
        binding.arrays["PB"] = self.PB
        return binding

    def linear_parts(self) -> tuple[np.ndarray, np.ndarray]:
        eye = np.eye(self.n_modes)
        feedback = np.diag(self.m_nom) @ np.hstack([-self.K_p * eye, -self.K_d * eye])
        return self.PB.T, feedback


@register_law
class BscController(FatController[BscGains]):
    """FAT-based adaptive backstepping; M^ multiplies, never inverted."""

    name = "bsc"
    model_identifier = "ControllerBSC"
    title = "FAT-based adaptive backstepping control (FAT-BSC)"
    gains_type = BscGains
    tuning = ("c2=30:3e4", "Q_eta=10:1e5")

    def setup(self) -> None:
        super().setup()
        g = self.gains
        self.c1 = g.c1
        self.c2 = g.c2 if g.c2 > 0 else max(self.equivalent_damping - g.c1, 1.0)

    def command(self, t: float, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        g = self.gains
        z1 = q
        z2 = qd + self.c1 * z1  # q' - alpha, alpha = -c1 z1
        nu = -self.c1 * qd - z1 - self.c2 * z2  # alpha' - z1 - c2 z2
        phi = self.basis(t)
        m_hat, eta_hat = self.estimates(phi)
        self.phi, self.driver, self.regressor = phi, z2, nu
        return m_hat @ nu + eta_hat - g.kappa * sat(z2 / g.Phi)

    def to_kernel(self) -> KernelBinding:
        return self.fat_binding("bsc", c1=self.c1, c2=self.c2)

    def linear_parts(self) -> tuple[np.ndarray, np.ndarray]:
        g = self.gains
        eye = np.eye(self.n_modes)
        z2 = np.hstack([self.c1 * eye, eye])
        nu = np.hstack([-eye, -self.c1 * eye]) - self.c2 * z2
        feedback = np.diag(self.m_nom) @ nu - (g.kappa / g.Phi) * z2
        return z2, feedback


def adaptation_time(controller: ModalController, mode: int = 0,
                    stiffness: np.ndarray | None = None) -> float:
    """The time constant (s) of a FAT law's integral action against a quasi-static load on one
    mode (the inverse of ``adapt_time``'s mapping); inf for laws without adaptation.
    ``stiffness``: the plate's modal stiffness (N/m) where it differs from the design model's,
    e.g. the tangent stiffness of the cubic plate at a deflection.
    """
    if not isinstance(controller, FatController) or controller.q_eta[mode] <= 0:
        return math.inf
    from scipy.optimize import brentq

    parts = controller.linear_parts()
    basis = controller.basis
    stiffness = controller.nominal.stiffness if stiffness is None else np.asarray(stiffness)
    driver = parts[0]
    n = controller.n_modes
    shortest = float(driver[mode, n + mode] / driver[mode, mode]) * (1 + 1e-9)
    target = float(controller.q_eta[mode])

    def mismatch(log_tau: float) -> float:
        gains = adaptation_gains(parts, stiffness, basis, math.exp(log_tau))
        return math.log(gains[mode] / target)

    low, high = math.log(shortest), math.log(1e9)
    if mismatch(high) > 0:
        return math.inf
    return math.exp(brentq(mismatch, low, high, xtol=1e-12))
