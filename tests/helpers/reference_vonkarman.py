"""Independent numerical reference for the von Karman cubic Galerkin terms of a plate.

Simply supported rectangular plate [0, a] x [0, b] with modes
psi_i = sin(m_i pi x / a) sin(n_i pi y / b).  The Airy stress function is obtained
numerically: the compatibility right-hand side is sampled on a uniform grid, its cosine
coefficients are taken with a type-1 DCT (exact for the band-limited field), the
biharmonic operator is inverted spectrally, and all Galerkin integrals are evaluated by
tensor Gauss-Legendre quadrature.  No analytic product-to-sum formulas are used.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import permutations

import numpy as np
from numpy.polynomial.legendre import leggauss
from scipy.fft import dctn

Modes = list[tuple[int, int]]


def _gauss_size(kmax: int) -> int:
    """Gauss-Legendre points per direction for trig integrands of frequency <= kmax pi/L.

    On the reference interval [-1, 1] the frequency is w = kmax pi / 2; the n-point rule
    error behaves like (e w / (4 n))^(2n), so n = 3 kmax + 16 gives a ratio < 0.36 and,
    with n >= 28, an error far below 1e-16 (checked empirically against doubled n).
    """
    return 3 * kmax + 16


@dataclass(frozen=True)
class _Setup:
    """Grids, quadrature and sampled mode shapes for one (modes, a, b) configuration."""

    a: float
    b: float
    nx: int  # DCT intervals in x (nodes j a / nx, j = 0..nx)
    ny: int
    alpha: float  # pi / a
    beta: float  # pi / b
    # mode second derivatives on the DCT grid, shape (N, nx+1, ny+1)
    d_xx: np.ndarray
    d_yy: np.ndarray
    d_xy: np.ndarray
    # mode fields on the Gauss grid, shape (N, gx, gy)
    g_psi: np.ndarray
    g_x: np.ndarray
    g_y: np.ndarray
    g_xx: np.ndarray
    g_yy: np.ndarray
    g_xy: np.ndarray
    wts: np.ndarray  # 2D quadrature weights, shape (gx, gy)
    # cosine/sine basis at Gauss nodes: (gx, nx+1), (gy, ny+1)
    cx: np.ndarray
    sx: np.ndarray
    cy: np.ndarray
    sy: np.ndarray
    # biharmonic symbol helpers on the (p, r) spectral grid, shape (nx+1, ny+1)
    kx2: np.ndarray
    ky2: np.ndarray
    kxy: np.ndarray
    inv_bih: np.ndarray


def _gauss(length: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on [0, length]."""
    t, w = leggauss(n)
    return 0.5 * length * (t + 1.0), 0.5 * length * w


def _setup(modes: Modes, a: float, b: float) -> _Setup:
    """Build grids and sampled mode shapes."""
    mm = np.array([int(m) for m, _ in modes], dtype=float)
    nn = np.array([int(n) for _, n in modes], dtype=float)
    if mm.size == 0 or np.any(mm < 1) or np.any(nn < 1):
        raise ValueError("modes must be a non-empty list of positive (m, n) pairs")
    mmax, nmax = int(mm.max()), int(nn.max())
    alpha, beta = np.pi / a, np.pi / b
    # RHS contains cos(p alpha x) cos(r beta y) with p <= 2 mmax, r <= 2 nmax; DCT-I with
    # nx intervals resolves p <= nx exactly (aliasing only for p > nx).
    nx, ny = 2 * mmax + 2, 2 * nmax + 2
    xd = a * np.arange(nx + 1) / nx
    yd = b * np.arange(ny + 1) / ny

    def trig(x: np.ndarray, k: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
        arg = np.outer(k * s, x)
        return np.sin(arg), np.cos(arg)

    sxd, cxd = trig(xd, mm, alpha)
    syd, cyd = trig(yd, nn, beta)
    am, bn = (mm * alpha)[:, None, None], (nn * beta)[:, None, None]
    ss_d = np.einsum("ix,iy->ixy", sxd, syd)
    cc_d = np.einsum("ix,iy->ixy", cxd, cyd)

    # Integrand frequency: F (<= 2 mmax) * w (<= mmax) * psi (<= mmax) -> 4 mmax.
    xg, wx = _gauss(a, _gauss_size(4 * mmax))
    yg, wy = _gauss(b, _gauss_size(4 * nmax))
    sxg, cxg = trig(xg, mm, alpha)
    syg, cyg = trig(yg, nn, beta)
    ss = np.einsum("ix,iy->ixy", sxg, syg)
    cs = np.einsum("ix,iy->ixy", cxg, syg)
    sc = np.einsum("ix,iy->ixy", sxg, cyg)
    cc = np.einsum("ix,iy->ixy", cxg, cyg)

    p = np.arange(nx + 1) * alpha
    r = np.arange(ny + 1) * beta
    kx2 = np.broadcast_to((p**2)[:, None], (nx + 1, ny + 1)).copy()
    ky2 = np.broadcast_to((r**2)[None, :], (nx + 1, ny + 1)).copy()
    bih = (kx2 + ky2) ** 2
    inv_bih = np.zeros_like(bih)
    inv_bih[bih > 0] = 1.0 / bih[bih > 0]
    return _Setup(
        a=a,
        b=b,
        nx=nx,
        ny=ny,
        alpha=alpha,
        beta=beta,
        d_xx=-(am**2) * ss_d,
        d_yy=-(bn**2) * ss_d,
        d_xy=am * bn * cc_d,
        g_psi=ss,
        g_x=am * cs,
        g_y=bn * sc,
        g_xx=-(am**2) * ss,
        g_yy=-(bn**2) * ss,
        g_xy=am * bn * cc,
        wts=np.outer(wx, wy),
        cx=np.cos(np.outer(xg, p)),
        sx=np.sin(np.outer(xg, p)),
        cy=np.cos(np.outer(yg, r)),
        sy=np.sin(np.outer(yg, r)),
        kx2=kx2,
        ky2=ky2,
        kxy=np.outer(p, r),
        inv_bih=inv_bih,
    )


def _airy_derivs(s: _Setup, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solve lap^2 F = rhs (sampled on the DCT grid, last two axes) by a cosine series.

    Returns F_xx, F_yy, F_xy at the Gauss nodes (leading axes of rhs are kept).
    """
    coef = dctn(rhs, type=1, axes=(-2, -1)) / (s.nx * s.ny)
    coef[..., 0, :] *= 0.5
    coef[..., -1, :] *= 0.5
    coef[..., :, 0] *= 0.5
    coef[..., :, -1] *= 0.5
    scale = np.max(np.abs(coef)) if coef.size else 0.0
    if abs(coef[..., 0, 0]).max() > 1e-11 * max(scale, 1e-300):
        raise AssertionError("compatibility RHS has a non-negligible mean component")
    fc = coef * s.inv_bih

    def ev(c: np.ndarray, bx: np.ndarray, by: np.ndarray) -> np.ndarray:
        return np.einsum("xp,...pr,yr->...xy", bx, c, by, optimize=True)

    f_xx = -ev(fc * s.kx2, s.cx, s.cy)
    f_yy = -ev(fc * s.ky2, s.cx, s.cy)
    f_xy = ev(fc * s.kxy, s.sx, s.sy)
    return f_xx, f_yy, f_xy


def _is_immovable(inplane: int | str) -> bool:
    """Interpret the in-plane boundary-condition flag (0/'movable', 1/'immovable')."""
    if isinstance(inplane, str):
        key = inplane.strip().lower()
        if key not in ("movable", "immovable"):
            raise ValueError(f"unknown inplane condition {inplane!r}")
        return key == "immovable"
    if int(inplane) not in (0, 1):
        raise ValueError(f"inplane must be 0 or 1, got {inplane!r}")
    return int(inplane) == 1


def _uniform_stress(
    ix: np.ndarray, iy: np.ndarray, a: float, b: float, E: float, nu: float
) -> tuple[np.ndarray, np.ndarray]:
    """Uniform membrane stresses cancelling the mean edge displacement.

    Solves (sx0 - nu sy0)/E a b = ix/2 and (sy0 - nu sx0)/E a b = iy/2.
    """
    c = E / ((1.0 - nu**2) * 2.0 * a * b)
    return c * (ix + nu * iy), c * (iy + nu * ix)


def _fields(
    q: np.ndarray, s: _Setup, E: float, nu: float, immovable: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
    """Total stress-function derivatives F_xx, F_yy, F_xy at Gauss nodes for deflection q.

    Also returns the uniform stresses (sigma_x0, sigma_y0) (already included).
    """
    w_xx = np.tensordot(q, s.d_xx, axes=1)
    w_yy = np.tensordot(q, s.d_yy, axes=1)
    w_xy = np.tensordot(q, s.d_xy, axes=1)
    f_xx, f_yy, f_xy = _airy_derivs(s, E * (w_xy**2 - w_xx * w_yy))
    sx0 = sy0 = 0.0
    if immovable:
        wgx = np.tensordot(q, s.g_x, axes=1)
        wgy = np.tensordot(q, s.g_y, axes=1)
        ix = float(np.sum(s.wts * wgx**2))
        iy = float(np.sum(s.wts * wgy**2))
        sx0, sy0 = (float(v) for v in _uniform_stress(ix, iy, s.a, s.b, E, nu))
    return f_xx + sy0, f_yy + sx0, f_xy, sx0, sy0


def nonlinear_force(
    q: np.ndarray,
    modes: Modes,
    a: float,
    b: float,
    h: float,
    E: float,
    nu: float,
    inplane: int | str,
) -> np.ndarray:
    """Generalized force sigma_k(q) = -h int (F_yy w_xx + F_xx w_yy - 2 F_xy w_xy) psi_k dA."""
    s = _setup(modes, a, b)
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.size != len(modes):
        raise ValueError("q must have one entry per mode")
    f_xx, f_yy, f_xy, _, _ = _fields(q, s, E, nu, _is_immovable(inplane))
    w_xx = np.tensordot(q, s.g_xx, axes=1)
    w_yy = np.tensordot(q, s.g_yy, axes=1)
    w_xy = np.tensordot(q, s.g_xy, axes=1)
    bracket = f_yy * w_xx + f_xx * w_yy - 2.0 * f_xy * w_xy
    return -h * np.einsum("xy,kxy->k", s.wts * bracket, s.g_psi)


def cubic_tensor(
    modes: Modes,
    a: float,
    b: float,
    h: float,
    E: float,
    nu: float,
    inplane: int | str,
) -> np.ndarray:
    """Cubic coefficients Gamma[k, i, j, l], symmetric in (i, j, l).

    sigma_k(q) = sum_{ijl} Gamma[k, i, j, l] q_i q_j q_l.  Built from bilinear stress
    functions F_ij (compatibility RHS E (psi_i,xy psi_j,xy - (psi_i,xx psi_j,yy +
    psi_j,xx psi_i,yy)/2)) and the trilinear Galerkin integral with psi_l, psi_k.
    """
    s = _setup(modes, a, b)
    rhs = E * (
        np.einsum("ixy,jxy->ijxy", s.d_xy, s.d_xy)
        - 0.5
        * (np.einsum("ixy,jxy->ijxy", s.d_xx, s.d_yy) + np.einsum("ixy,jxy->ijxy", s.d_yy, s.d_xx))
    )
    f_xx, f_yy, f_xy = _airy_derivs(s, rhs)  # (N, N, gx, gy)
    if _is_immovable(inplane):
        ix = np.einsum("xy,ixy,jxy->ij", s.wts, s.g_x, s.g_x)
        iy = np.einsum("xy,ixy,jxy->ij", s.wts, s.g_y, s.g_y)
        sx0, sy0 = _uniform_stress(ix, iy, a, b, E, nu)
        f_xx = f_xx + sy0[:, :, None, None]
        f_yy = f_yy + sx0[:, :, None, None]
    wp = s.wts * s.g_psi  # (k, x, y)
    t_xx = np.einsum("kxy,lxy->klxy", wp, s.g_xx)
    t_yy = np.einsum("kxy,lxy->klxy", wp, s.g_yy)
    t_xy = np.einsum("kxy,lxy->klxy", wp, s.g_xy)
    raw = -h * (
        np.einsum("ijxy,klxy->kijl", f_yy, t_xx, optimize=True)
        + np.einsum("ijxy,klxy->kijl", f_xx, t_yy, optimize=True)
        - 2.0 * np.einsum("ijxy,klxy->kijl", f_xy, t_xy, optimize=True)
    )
    sym = np.zeros_like(raw)
    for perm in permutations((1, 2, 3)):
        sym += np.transpose(raw, (0, *perm))
    return sym / 6.0


def membrane_energy(
    q: np.ndarray,
    modes: Modes,
    a: float,
    b: float,
    h: float,
    E: float,
    nu: float,
    inplane: int | str,
) -> float:
    """Membrane energy (h/(2E)) int [(s_x + s_y)^2 - 2 (1 + nu)(s_x s_y - t_xy^2)] dA."""
    s = _setup(modes, a, b)
    q = np.asarray(q, dtype=float).reshape(-1)
    if q.size != len(modes):
        raise ValueError("q must have one entry per mode")
    f_xx, f_yy, f_xy, _, _ = _fields(q, s, E, nu, _is_immovable(inplane))
    sig_x, sig_y, tau = f_yy, f_xx, -f_xy
    dens = (sig_x + sig_y) ** 2 - 2.0 * (1.0 + nu) * (sig_x * sig_y - tau**2)
    return float(h / (2.0 * E) * np.sum(s.wts * dens))
