"""Exact von Karman membrane coupling for any set of simply supported modes.

For w = sum_i q_i sin(alpha_i x) sin(beta_i y) the compatibility equation

    lap^2 F = E (w_xy^2 - w_xx w_yy)

has a right-hand side that is a *finite* double cosine series: every product of two sines or two
cosines is a sum of two cosines with half-wave numbers abs(m_i - m_j) and m_i + m_j (in x) and
abs(n_i - n_j), n_i + n_j (in y). So the Airy stress function is solved term by term, exactly:

    F = sum_{p,r} F_pr cos(p pi x/a) cos(r pi y/b),  F_pr = E R_pr(q) / k_pr^4,
    k_pr^2 = (p pi/a)^2 + (r pi/b)^2,  R_pr(q) = q^T A_pr q,

with no truncation (the constant (0,0) term of the right-hand side is identically zero).

In-plane edge conditions:

* movable (``inplane=0``): the cosine series alone. It has zero shear stress on the edges, zero
  mean normal stress along each edge, and keeps the edges straight.
* immovable (``inplane=1``): the cosine series plus uniform membrane stresses sigma_x0, sigma_y0
  that make the mean in-plane edge displacement zero,
  (sigma_x0 - nu sigma_y0)/E = e_x := (1/(2ab)) int w_x^2 dA = sum_i alpha_i^2 q_i^2 / 8
  (and likewise in y).

The membrane strain energy U(q) = (h/2E) int [(sigma_x + sigma_y)^2 - 2(1+nu)(sigma_x sigma_y -
tau_xy^2)] dA is then a quartic form. Because the in-plane field is in equilibrium and satisfies
the edge conditions, the Galerkin projection of the von Karman coupling term,
sigma_k(q) = -h int (F_yy w_xx + F_xx w_yy - 2 F_xy w_xy) psi_k dA, equals dU/dq_k. We write

    U(q) = sum_s (q^T G_s q)^2,    sigma(q) = 4 sum_s (q^T G_s q) G_s q,

with one symmetric N x N matrix G_s per cosine term (p, r) (weights folded in) and two for the
uniform stresses. There are O(N) terms s, so one evaluation costs O(N^3) flops with dense G_s
(two matrix-vector products), against O(N^4) for the cubic coefficient tensor.
"""

from __future__ import annotations

import math

import numpy as np

from fmu_runtime.errors import ParameterError

from .modes import wavenumbers
from .params import Mode


class Membrane:
    """Precomputed quartic membrane energy and cubic restoring force for a mode set."""

    def __init__(self, modes: tuple[Mode, ...], a: float, b: float, h: float, E: float,
                 nu: float, inplane: int) -> None:
        if inplane not in (0, 1):
            raise ParameterError("inplane", f"must be 0 or 1 (got {inplane!r})")
        self.modes = modes
        self.inplane = inplane
        n = len(modes)
        alpha, beta = wavenumbers(modes, a, b)
        m_idx = [mn[0] for mn in modes]
        n_idx = [mn[1] for mn in modes]

        # R_pr coefficient matrices of the compatibility right-hand side (divided by E).
        rhs: dict[tuple[int, int], np.ndarray] = {}

        def add(p: int, r: int, i: int, j: int, value: float) -> None:
            mat = rhs.setdefault((p, r), np.zeros((n, n)))
            mat[i, j] += value

        # alpha_i beta_j = m_i n_j pi^2 / (a b)
        unit = math.pi**2 / (a * b)
        for i in range(n):
            for j in range(n):
                # w_xy^2 -> c1 = alpha_i beta_i alpha_j beta_j cos cos cos cos, and
                # -w_xx w_yy -> -gam sin sin sin sin, gam = (alpha_i^2 beta_j^2 + alpha_j^2
                # beta_i^2) / 2. With x = alpha_i beta_j, y = alpha_j beta_i the combinations are
                # c1 -+ gam = -+(x -+ y)^2 / 2, formed from the integers m_i n_j -+ m_j n_i: the
                # matrices come out exactly symmetric, and exactly zero where x = y (modes with
                # m_i / n_i = m_j / n_j) instead of a rounding residue the kernel would carry.
                minus = -0.5 * ((m_idx[i] * n_idx[j] - m_idx[j] * n_idx[i]) * unit) ** 2
                plus = 0.5 * ((m_idx[i] * n_idx[j] + m_idx[j] * n_idx[i]) * unit) ** 2
                px = (abs(m_idx[i] - m_idx[j]), m_idx[i] + m_idx[j])  # (difference, sum)
                ry = (abs(n_idx[i] - n_idx[j]), n_idx[i] + n_idx[j])
                # cos*cos = (D + S)/2 and sin*sin = (D - S)/2 in each direction.
                add(px[0], ry[0], i, j, 0.25 * minus)
                add(px[0], ry[1], i, j, 0.25 * plus)
                add(px[1], ry[0], i, j, 0.25 * plus)
                add(px[1], ry[1], i, j, 0.25 * minus)

        zero = rhs.pop((0, 0), None)
        if zero is not None and np.abs(zero).max() > 1e-9 * max(np.abs(c).max()
                                                               for c in rhs.values()):
            raise AssertionError("constant term of the compatibility equation must vanish")

        self.terms: list[tuple[int, int]] = []
        """Cosine terms (p, r) of the Airy stress function."""
        self.rhs_matrices: list[np.ndarray] = []
        """A_pr with R_pr(q) = q^T A_pr q."""
        self.k4: list[float] = []
        g_mats: list[np.ndarray] = []
        for (p, r), mat in sorted(rhs.items()):
            if not np.any(mat):
                continue
            k2 = (p * math.pi / a) ** 2 + (r * math.pi / b) ** 2
            # int cos^2(p pi x/a) dx = a/2 for p > 0, a for p = 0
            eps = (0.5 if p else 1.0) * (0.5 if r else 1.0)
            weight = 0.5 * h * E * a * b * eps / k2**2
            self.terms.append((p, r))
            self.rhs_matrices.append(mat)
            self.k4.append(k2**2)
            g_mats.append(math.sqrt(weight) * mat)

        # Uniform stresses: mean strains e_x = q^T Ax q, e_y = q^T Ay q,
        # U0 = K0 (e_x^2 + e_y^2 + 2 nu e_x e_y) = K0 [(1+nu)/2 (e_x+e_y)^2 + (1-nu)/2 (e_x-e_y)^2].
        self.strain_x = np.diag(alpha**2 / 8.0)
        self.strain_y = np.diag(beta**2 / 8.0)
        self.E, self.nu = E, nu
        if inplane == 1:
            k0 = h * a * b * E / (2.0 * (1.0 - nu**2))
            g_mats.append(math.sqrt(k0 * (1 + nu) / 2) * (self.strain_x + self.strain_y))
            g_mats.append(math.sqrt(k0 * (1 - nu) / 2) * (self.strain_x - self.strain_y))

        self.n_terms = len(g_mats)
        g = np.array(g_mats).reshape(self.n_terms, n, n)
        # Stacked as (S*N, N) so one matvec gives every G_s q at once; term_shape = (S, N)
        # reshapes that product into the rows G_s q.
        self.g_stacked = np.ascontiguousarray(g.reshape(self.n_terms * n, n))
        self._g = g
        self.term_shape = (self.n_terms, n)

    def energy(self, q: np.ndarray) -> float:
        """Membrane strain energy U(q) (J)."""
        gq = (self.g_stacked @ q).reshape(self.term_shape)
        return float(np.sum((gq @ q) ** 2))

    def force(self, q: np.ndarray) -> np.ndarray:
        """Cubic restoring force sigma(q) = dU/dq (N), the Galerkin von Karman term."""
        gq = (self.g_stacked @ q).reshape(self.term_shape)
        return 4.0 * ((gq @ q) @ gq)

    def stiffening_bound(self) -> float:
        """c with ``||d sigma/dq|| <= 12 c ||q||^2`` (spectral norms), ``c = sum_s ||G_s||^2``."""
        return float(sum(np.linalg.norm(g, 2) ** 2 for g in self._g))

    def cubic_tensor(self) -> np.ndarray:
        """Gamma[k, i, j, l], symmetric in (i, j, l), with sigma_k = sum Gamma_kijl q_i q_j q_l."""
        g = self._g
        t = np.einsum("skl,sij->kijl", g, g)
        return (4.0 / 3.0) * (t + t.transpose(0, 2, 3, 1) + t.transpose(0, 3, 1, 2))

    def stress_function(self, q: np.ndarray) -> dict[tuple[int, int], float]:
        """Cosine coefficients F_pr (N) of the Airy stress function (without uniform part)."""
        return {pr: self.E * float(q @ mat @ q) / k4
                for pr, mat, k4 in zip(self.terms, self.rhs_matrices, self.k4, strict=True)}
