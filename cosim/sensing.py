"""The measurement path between the plate's ``v_sens[k]`` outputs and the controller's inputs.

A real controller sees its sensors through an acquisition chain: ``SensorPath`` models the two
effects that matter for robustness studies, a measurement delay of whole communication steps
and additive, seeded Gaussian white noise (``noise_rms`` volts RMS on every channel,
independent between channels and steps). With both at zero the path is the identity and the
master connects the FMUs directly.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

__all__ = ["SensorChannel", "SensorPath"]


@dataclass(frozen=True)
class SensorPath:
    """Measurement delay (communication steps) and sensor noise (V RMS), seeded."""

    noise_rms: float = 0.0  # V
    delay_steps: int = 0
    seed: int = 0

    def __post_init__(self) -> None:
        if not (isinstance(self.noise_rms, int | float) and math.isfinite(self.noise_rms)
                and self.noise_rms >= 0):
            raise ValueError(f"sensor noise must be a finite RMS voltage >= 0 V "
                             f"(got {self.noise_rms!r})")
        if isinstance(self.delay_steps, bool) or not isinstance(self.delay_steps, int) \
                or self.delay_steps < 0:
            raise ValueError(f"measurement delay must be a whole number of communication steps "
                             f">= 0 (got {self.delay_steps!r})")

    @property
    def active(self) -> bool:
        return self.noise_rms > 0 or self.delay_steps > 0

    def channel(self, n_channels: int) -> SensorChannel:
        """A fresh measurement chain for one run."""
        return SensorChannel(self, n_channels)


class SensorChannel:
    """One run's measurement chain: call it once per communication point, in order.

    The value measured at step k is the true value of step k - delay (the first true value
    before that: the sensors show the initial state) plus noise.
    """

    def __init__(self, path: SensorPath, n_channels: int) -> None:
        self.path = path
        self._rng = np.random.default_rng(path.seed)
        self._history: deque[np.ndarray] = deque(maxlen=path.delay_steps + 1)
        self._n = n_channels

    def __call__(self, true_values: np.ndarray) -> np.ndarray:
        current = np.array(true_values, dtype=float)
        if not self._history:
            self._history.extend(current.copy() for _ in range(self.path.delay_steps))
        self._history.append(current)
        measured = self._history[0].copy()
        if self.path.noise_rms > 0:
            measured += self.path.noise_rms * self._rng.standard_normal(self._n)
        return measured
