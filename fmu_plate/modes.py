"""Mode selection and linear modal properties of the simply supported rectangular plate.

Mode shapes psi_mn(x, y) = sin(m pi x / a) sin(n pi y / b); the Navier closed form gives
omega_mn = pi^2 ((m/a)^2 + (n/b)^2) sqrt(D / (rho h)).
"""

from __future__ import annotations

import math

import numpy as np

from fmu_runtime.errors import ParameterError

from .params import Mode


def natural_frequency(m: int, n: int, a: float, b: float, D: float, rho_h: float) -> float:
    """Navier closed form omega_mn (rad/s) of the simply supported plate."""
    return math.pi**2 * ((m / a) ** 2 + (n / b) ** 2) * math.sqrt(D / rho_h)


def lowest_modes(n_modes: int, a: float, b: float) -> tuple[Mode, ...]:
    """The ``n_modes`` modes (m, n) of lowest frequency, in ascending order.

    Frequency is proportional to (m/a)^2 + (n/b)^2; ties (for example on a square plate) are
    broken by (m, n) so the choice is deterministic.
    """
    if n_modes < 1:
        raise ParameterError("n_modes", f"must be an integer >= 1 (got {n_modes!r})")
    # Every mode among the n lowest has m <= n_modes and n <= n_modes.
    candidates = [(m, n) for m in range(1, n_modes + 1) for n in range(1, n_modes + 1)]
    candidates.sort(key=lambda mn: ((mn[0] / a) ** 2 + (mn[1] / b) ** 2, mn))
    return tuple(candidates[:n_modes])


def wavenumbers(modes: tuple[Mode, ...], a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
    """alpha_i = m_i pi / a and beta_i = n_i pi / b (1/m)."""
    m = np.array([mn[0] for mn in modes], dtype=float)
    n = np.array([mn[1] for mn in modes], dtype=float)
    return m * math.pi / a, n * math.pi / b


def shapes_at(modes: tuple[Mode, ...], a: float, b: float, x: float, y: float) -> np.ndarray:
    """psi_i(x, y) for every mode."""
    alpha, beta = wavenumbers(modes, a, b)
    return np.sin(alpha * x) * np.sin(beta * y)
