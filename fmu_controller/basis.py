"""Function-approximation basis: orthogonal Chebyshev polynomials of a bounded time argument.

The FAT controllers approximate unknown time functions as W^T phi(t) with phi_k = T_k(tau(t)),
k = 0 .. n-1 (n = 15 in the paper). Chebyshev polynomials grow like (2|tau|)^k outside
[-1, 1], so tau must never leave it, however long a run is. Two documented mappings of time
onto [-1, 1] with a window length T (``fat_window``):

* ``fold`` (default, 0): tau = cos(pi t / T). Continuous and smooth for all t; then
  T_k(tau) = cos(k pi t / T), so the basis is a cosine series of period 2 T.
* ``restart`` (1): tau = 2 (t mod T) / T - 1, the paper's window restarted every T seconds; the
  basis jumps back at each restart (the weights are kept).

Linear equivalent (``harmonics``). An adaptation w' = -Q phi(t) s with estimate phi(t)^T w has
the kernel sum_k phi_k(t) phi_k(tau). Both mappings make phi periodic (period 2 T for fold, T for
restart), and the part of the kernel that depends on t - tau only is its average over t,
K(d) = sum_m c_m cos(omega_m d): a bank of undamped resonators at the harmonics omega_m of the
basis's period, one of them (m = 0) an integrator. For fold, c_0 = 1 and c_k = 1/2 at
omega_k = k pi / T; for restart the c_m come from the Fourier series of the sampled basis. The
rest of the kernel moves a response at omega to other frequencies (omega + omega_m + omega_k);
it is what a linear, time-invariant model leaves out.
"""

from __future__ import annotations

import math

import numpy as np

from fmu_runtime.errors import ParameterError

FOLD, RESTART = 0, 1
MAX_BASIS = 100
"""The most basis functions a law may use (beyond it the weights outnumber any useful harmonic)."""


class ChebyshevBasis:
    """phi(t) = [T_0(tau), ..., T_{n-1}(tau)] with tau(t) in [-1, 1] for every t."""

    def __init__(self, n: int = 15, window: float = 2.0, mapping: int = FOLD) -> None:
        if not (isinstance(n, int | np.integer) and not isinstance(n, bool)
                and 1 <= n <= MAX_BASIS):
            raise ParameterError("fat_n", f"must be an integer in [1, {MAX_BASIS}] (got {n!r})")
        if not (math.isfinite(window) and window > 0):
            raise ParameterError("fat_window", f"must be > 0 s (got {window!r})")
        if mapping not in (FOLD, RESTART):
            raise ParameterError("fat_mapping", f"must be 0 (fold) or 1 (restart) "
                                                f"(got {mapping!r})")
        self.n, self.window, self.mapping = int(n), window, mapping
        self._k = np.arange(n, dtype=float)

    def argument(self, t: float) -> float:
        if self.mapping == FOLD:
            return math.cos(math.pi * t / self.window)
        return 2.0 * math.fmod(max(t, 0.0), self.window) / self.window - 1.0

    @property
    def period(self) -> float:
        """The period of phi(t) in s: 2 T for fold, T for restart."""
        return 2.0 * self.window if self.mapping == FOLD else self.window

    def harmonics(self, step: float) -> tuple[np.ndarray, np.ndarray]:
        """(omega_m in rad/s, c_m) of the time-invariant kernel K(d) = sum c_m cos(omega_m d)
        of the basis sampled every ``step`` s, harmonics below the Nyquist frequency.
        """
        if self.mapping == FOLD:
            omega = self._k * math.pi / self.window
            weights = np.where(self._k == 0, 1.0, 0.5)
            keep = omega < math.pi / step
            return omega[keep], weights[keep]
        samples = self.window / step
        # Exact for a whole number of samples per window (the basis repeats every window);
        # otherwise the continuous window, finely sampled, truncated at the Nyquist frequency.
        count = round(samples) if abs(samples - round(samples)) < 1e-6 * samples else 4096
        t = (np.arange(count) + (0.0 if count == round(samples) else 0.5)) / count
        table = np.cos(np.outer(np.arccos(np.clip(2.0 * t - 1.0, -1.0, 1.0)), self._k))
        spectrum = np.fft.rfft(table, axis=0) / count
        power = np.sum(np.abs(spectrum) ** 2, axis=1)
        m = np.arange(len(power))
        weights = np.where(m == 0, 1.0, 2.0) * power
        if count % 2 == 0:
            weights[-1] = power[-1]  # the Nyquist term appears once in a real series
        omega = 2 * math.pi * m / self.window
        keep = omega < math.pi / step + 1e-9
        return omega[keep], weights[keep]

    def __call__(self, t: float) -> np.ndarray:
        tau = min(1.0, max(-1.0, self.argument(t)))
        # T_k(tau) = cos(k arccos tau) on [-1, 1]: bounded by 1, one vectorized call.
        return np.cos(self._k * math.acos(tau))
