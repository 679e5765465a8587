"""Collocated piezoelectric patch pairs: actuator and sensor matrices.

Each patch location k carries an actuator on the top face (z > 0) and an identical sensor right
below it on the bottom face. Both are thin PZT layers (thickness h_p, modulus E_p, Poisson nu_p,
strain constant d31, permittivity eps33) poled through the thickness.

Laminate model (actuator). A voltage V across the actuator gives the free, isotropic induced strain
Lambda = d31 V / h_p. The thin, perfectly bonded patch on a much stiffer plate is blocked, so it
applies the plane-stress resultant E_p Lambda h_p / (1 - nu_p) at the lever arm
z_c = (h + h_p)/2 from the plate's mid-plane: a uniform bending moment per unit length

    m = lambda V,   lambda = E_p d31 (h + h_p) / (2 (1 - nu_p))   (N/V)

in x and y over the patch area. This is the stiff-substrate (blocked-force) limit of the
induced-strain models of Crawley & de Luis (AIAA J. 25(10), 1987, beams) and Dimitriadis, Fuller &
Rogers (J. Vib. Acoust. 113, 1991, plates); the patch's own stiffness and mass are neglected: on the
paper's steel plate this overstates the collocated coupling by 1.5-4 % with its 25 mm patches and
by about 11 % with 100 mm ones (``benchmarks/patch_shifts.py``; the laminate model below keeps
both). The in-plane resultant of a one-sided patch is neglected as well.

The moment enters the plate equation as p_piezo = -lap(m chi_patch); the Galerkin modal force is
then (integrating by parts twice, psi = 0 on the edges and inside-the-patch calculus)

    u_i = sum_k lambda mu_ik v_k,   mu_ik = (alpha_i^2 + beta_i^2) int_patch psi_i dA,

the paper's Eqs. (7)-(9). Sign: for d31 < 0 (PZT), a positive actuator voltage contracts the top
face and pushes a mode whose shape is positive under the patch (mu_ik > 0) in the negative
direction (u_i < 0).

Sensor. The bottom-face sensor sees the surface strain eps_x + eps_y = +z_c lap w (mid-plane
membrane strain neglected). Open circuit, its charge is Q = e31 int (eps_x + eps_y) dA with
e31 = E_p d31 / (1 - nu_p), and its voltage Q / C_p with C_p = eps33 A_p / h_p:

    v_sens_k = sum_i S_ki q_i,   S_ki = -lambda h_p / (eps33 A_p) mu_ik

so S = -B^T / C_p with B_ik = lambda mu_ik: collocated pairs are reciprocal.
With d31 < 0 a mode bulging upwards under a patch (q_i > 0, mu_ik > 0) gives a positive sensor
voltage.

Laminate patches (``patch_model = 1``). The ideal patches above add neither mass nor stiffness.
The laminate model adds both, for the two layers of every pair (actuator on top, sensor below):
the laminate is symmetric, so its neutral surface stays at the plate's mid-plane and bending
and stretching stay uncoupled. Each layer, a Kirchhoff plate between the distances h/2 and
h/2 + h_p from the mid-plane, adds the bending stiffness and the mass per area

    D_p = E_p ((h/2 + h_p)^3 - (h/2)^3) / (3 (1 - nu_p^2)),   m_p = rho_p h_p

over its patch, so the modal matrices gain (exact integrals of the sine modes over the
patch)::

    dM_ij = 2 m_p int psi_i psi_j dA,
    dK_ij = 2 D_p int [psi_i,xx psi_j,xx + psi_i,yy psi_j,yy
                       + nu_p (psi_i,xx psi_j,yy + psi_i,yy psi_j,xx)
                       + 2 (1 - nu_p) psi_i,xy psi_j,xy] dA,

full matrices: the patches couple the plate's modes. In this Euler-Bernoulli laminate model
(Crawley & de Luis 1987 for beams) the actuator's induced-strain moment about the neutral surface
is still lambda V; what the blocked-force model overstates is the response, because it drives
a plate without the patches' stiffness. The in-plane force of the one active layer, and the
patches' share of the membrane stiffness, are neglected.
"""

from __future__ import annotations

import math

import numpy as np

from .modes import wavenumbers
from .params import PlateParams


def moment_per_volt(p: PlateParams) -> float:
    """lambda (N m / m / V = N/V): actuator bending moment per unit length and volt."""
    return p.E_p * p.d31 * (p.h + p.patch_h) / (2.0 * (1.0 - p.nu_p))


def patch_curvature_integrals(p: PlateParams, modes: tuple[tuple[int, int], ...]) -> np.ndarray:
    """mu[i, k] = int over patch k of -lap(psi_i) dA (dimensionless)."""
    alpha, beta = wavenumbers(modes, p.a, p.b)
    px = np.asarray(p.patch_x)[None, :]
    py = np.asarray(p.patch_y)[None, :]
    al, be = alpha[:, None], beta[:, None]
    x1, x2 = px - p.patch_a / 2, px + p.patch_a / 2
    y1, y2 = py - p.patch_b / 2, py + p.patch_b / 2
    ix = (np.cos(al * x1) - np.cos(al * x2)) / al
    iy = (np.cos(be * y1) - np.cos(be * y2)) / be
    return (al**2 + be**2) * ix * iy


def layer_bending_stiffness(p: PlateParams) -> float:
    """D_p (N m): bending stiffness about the plate's mid-plane of one piezo layer."""
    half = p.h / 2.0
    return p.E_p * ((half + p.patch_h) ** 3 - half**3) / (3.0 * (1.0 - p.nu_p**2))


def _interval_products(k: np.ndarray, lo: np.ndarray, hi: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
    """int_lo^hi sin(k_i s) sin(k_j s) ds and int_lo^hi cos(k_i s) cos(k_j s) ds for every
    pair (i, j) and interval: arrays (intervals, N, N), in closed form.
    """
    def cos_integral(w: np.ndarray) -> np.ndarray:  # int_lo^hi cos(w s) ds, w >= 0
        safe = np.where(w > 0.0, w, 1.0)
        return np.where(w > 0.0, (np.sin(safe * hi) - np.sin(safe * lo)) / safe, hi - lo)

    lo, hi = lo[:, None, None], hi[:, None, None]
    minus = cos_integral(np.abs(k[:, None] - k[None, :])[None])
    plus = cos_integral((k[:, None] + k[None, :])[None])
    return 0.5 * (minus - plus), 0.5 * (minus + plus)


def patch_matrices(p: PlateParams, modes: tuple[tuple[int, int], ...]
                   ) -> tuple[np.ndarray, np.ndarray]:
    """(dM, dK): the mass (kg) and stiffness (N/m) the laminate patches add to the modal
    matrices of the sine modes, both layers of every pair (see the module docstring).
    """
    alpha, beta = wavenumbers(modes, p.a, p.b)
    px, py = np.asarray(p.patch_x), np.asarray(p.patch_y)
    sx, cx = _interval_products(alpha, px - p.patch_a / 2, px + p.patch_a / 2)
    sy, cy = _interval_products(beta, py - p.patch_b / 2, py + p.patch_b / 2)
    ss, cc = (sx * sy).sum(axis=0), (cx * cy).sum(axis=0)
    a2, b2 = alpha**2, beta**2
    curvature = (np.outer(a2, a2) + np.outer(b2, b2)
                 + p.nu_p * (np.outer(a2, b2) + np.outer(b2, a2)))
    twist = 2.0 * (1.0 - p.nu_p) * np.outer(alpha * beta, alpha * beta)
    dm = 2.0 * p.rho_p * p.patch_h * ss
    dk = 2.0 * layer_bending_stiffness(p) * (curvature * ss + twist * cc)
    return dm, dk


def actuator_matrix(p: PlateParams, modes: tuple[tuple[int, int], ...]) -> np.ndarray:
    """B[i, k]: modal force (N) on mode i per volt on actuator k."""
    return moment_per_volt(p) * patch_curvature_integrals(p, modes)


def sensor_matrix(p: PlateParams, modes: tuple[tuple[int, int], ...]) -> np.ndarray:
    """S[k, i]: open-circuit voltage (V) of sensor k per metre of modal amplitude q_i."""
    return -actuator_matrix(p, modes).T / patch_capacitance(p)


def patch_capacitance(p: PlateParams) -> float:
    """C_p = eps33 A_p / h_p (F) of one patch."""
    return p.eps33 * p.patch_a * p.patch_b / p.patch_h


STATIC_TERMS = 1600
"""Modes in ``static_sensor_gain``'s sum. It converges slowly (a patch's moment acts on the
plate as line moments along its edges): for the default plate 1600 modes give 0.0173 V/V,
3200 give 0.0180 and 6400 give 0.0187, against 0.0007 for the 2 lowest modes."""


def static_sensor_gain(p: PlateParams, n_terms: int = STATIC_TERMS) -> np.ndarray:
    """G_0[k, l]: the open-circuit voltage of sensor k per volt held on actuator l, at rest
    (V/V), summed over about ``n_terms`` modes of the simply supported plate: those inside the
    ellipse (m/a)^2 + (n/b)^2 <= R^2 of that many lattice points. Negative semi-definite:
    S = -B^T / C_p makes G_0 = -B^T K^-1 B / C_p.
    """
    radius = math.sqrt(4.0 * n_terms / (math.pi * p.a * p.b))
    m, n = np.meshgrid(np.arange(1, int(radius * p.a) + 1), np.arange(1, int(radius * p.b) + 1),
                       indexing="ij")
    inside = (m / p.a) ** 2 + (n / p.b) ** 2 <= radius**2
    modes = tuple(zip(m[inside].tolist(), n[inside].tolist(), strict=True))
    alpha, beta = wavenumbers(modes, p.a, p.b)
    rho_h = p.rho * p.h
    stiffness = rho_h * p.a * p.b / 4.0 * (p.D / rho_h) * (alpha**2 + beta**2) ** 2
    actuator = actuator_matrix(p, modes)
    return -(actuator.T / patch_capacitance(p)) @ (actuator / stiffness[:, None])
