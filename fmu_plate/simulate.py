"""Open-loop runs of the pure plate model (no FMI), for scripts, the demo and tests."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .model import PlateModel


@dataclass
class Trajectory:
    """Time series of an open-loop run, sampled at every communication step (SI units)."""

    t: np.ndarray  # (T,) s
    q: np.ndarray  # (T, N) m
    qd: np.ndarray  # (T, N) m/s
    v_sens: np.ndarray  # (T, P) V
    w_probe: np.ndarray  # (T,) m


def communication_steps(stop_time: float, step: float, start_time: float = 0.0) -> int:
    """The number of fixed steps from start to stop; raises ValueError unless the span is a
    positive whole multiple of a positive, finite step.
    """
    if not (math.isfinite(step) and step > 0):
        raise ValueError(f"the step must be > 0 s and finite (got {step!r})")
    span = stop_time - start_time
    if not math.isfinite(span):
        raise ValueError(f"start and stop time must be finite (got {start_time!r}, "
                         f"{stop_time!r})")
    n_steps = int(round(span / step))
    if n_steps < 1 or abs(n_steps * step - span) > 1e-9 * max(abs(stop_time), step):
        raise ValueError(f"stop time {stop_time!r} - start {start_time!r} must be a positive "
                         f"multiple of the step {step!r}")
    return n_steps


def run_open_loop(model: PlateModel, stop_time: float, step: float,
                  v_act: Callable[[float], np.ndarray] | None = None,
                  f_ext: Callable[[float], float] | None = None) -> Trajectory:
    """Integrate from the initial state; ``v_act(t)`` and ``f_ext(t)`` are held over each step."""
    n_steps = communication_steps(stop_time, step)
    n = model.n_modes
    x = model.initial_state()
    states = np.empty((n_steps + 1, 2 * n))
    states[0] = x
    zero = np.zeros(model.n_patches)
    for k in range(n_steps):
        t = k * step
        x = model.step(x, t, step, v_act(t) if v_act else zero, f_ext(t) if f_ext else 0.0)
        states[k + 1] = x
    t = np.arange(n_steps + 1) * step
    q = states[:, :n]
    return Trajectory(t=t, q=q, qd=states[:, n:], v_sens=q @ model.sensor.T,
                      w_probe=q @ model.probe_shape)
