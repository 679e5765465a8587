"""Vibration metrics of a run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cosim.metrics import settling_time


def test_settling_time_needs_the_signal_to_stay_settled() -> None:
    t = np.linspace(0.0, 1.0, 10001)
    ringing = np.sin(2 * np.pi * 50 * t)  # never settles, but ends at zero
    assert settling_time(t, ringing, 0.1) == math.inf
    decaying = np.exp(-20 * t) * np.sin(2 * np.pi * 50 * t)
    assert settling_time(t, decaying, 0.05) == pytest.approx(math.log(20) / 20, abs=0.01)
