"""Vibration-suppression metrics on sampled time histories (SI units)."""

from __future__ import annotations

import math

import numpy as np


def window_mask(t: np.ndarray, start: float, stop: float | None = None) -> np.ndarray:
    stop = t[-1] if stop is None else stop
    return (t >= start - 1e-12) & (t <= stop + 1e-12)


def rms(values: np.ndarray) -> float:
    """Root mean square over all samples (and all columns) of ``values``."""
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(values**2))) if values.size else 0.0


def settling_time(t: np.ndarray, y: np.ndarray, threshold: float, start: float = 0.0,
                  hold: float = 0.05) -> float:
    """Time from ``start`` until abs(y) stays below ``threshold`` for good (inf if it never does).

    "For good" means for the rest of the run and at least ``hold`` (a fraction of the window):
    an oscillation that merely passes near zero at the last samples has not settled.
    """
    mask = t >= start - 1e-12
    tt, yy = t[mask], np.abs(np.asarray(y)[mask])
    if yy.ndim > 1:
        yy = yy.max(axis=1)
    above = np.nonzero(yy > threshold)[0]
    if above.size == 0:
        return 0.0
    settled = float(tt[above[-1] + 1] - start) if above[-1] < len(tt) - 1 else math.inf
    if tt[-1] - start - settled < hold * (tt[-1] - start):
        return math.inf
    return settled


def attenuation_db(controlled_rms: float, open_loop_rms: float) -> float:
    """20 log10(controlled / open loop): negative means attenuation."""
    if open_loop_rms <= 0:
        return math.nan
    if controlled_rms <= 0:
        return -math.inf
    return 20.0 * math.log10(controlled_rms / open_loop_rms)
