"""The sampled-data closed loop of the pure plate and a pure controller (no FMI).

Gauss-Seidel ordering, the same as the co-simulation master's default: at each communication
point t the controller reads v_sens(t) and returns the voltages held over [t, t + h]; then the
plate integrates over [t, t + h] with them (zero-delay sampled-data control). Jacobi ordering
gives the plate the voltages the controller computed one step earlier.

The plate is the truth and the controller's nominal plate its design model: they meet only in
the patch voltages, so the plate may have more (or other) modes than the controller was
designed for (spillover); only the patch count must agree.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fmu_plate import PlateModel
from fmu_plate.simulate import communication_steps, run_open_loop

from .laws import ModalController

GAUSS_SEIDEL, JACOBI = "gauss-seidel", "jacobi"


@dataclass
class ClosedLoopResult:
    """Sampled at the communication points t_0 .. t_K (SI units)."""

    t: np.ndarray  # (K+1,)
    q: np.ndarray  # (K+1, N) plate modal amplitudes
    qd: np.ndarray  # (K+1, N)
    v_sens: np.ndarray  # (K+1, P)
    v_act: np.ndarray  # (K+1, P): voltage held over [t_k, t_k+1] (last row repeats)
    command: np.ndarray  # (K+1, P): controller output at t_k (= v_act for Gauss-Seidel)
    q_hat: np.ndarray  # (K+1, N_c) controller's estimate at t_k, of its own N_c design modes
    qd_hat: np.ndarray  # (K+1, N_c)
    saturated: np.ndarray  # (K+1,) bool


def run_closed_loop(plate: PlateModel, controller: ModalController | None, stop_time: float,
                    step: float, f_ext: Callable[[float], float] | None = None,
                    ordering: str = GAUSS_SEIDEL,
                    open_loop_voltage: np.ndarray | None = None) -> ClosedLoopResult:
    """Closed loop from the plate's initial state; ``controller=None`` is the open loop, with
    ``open_loop_voltage`` (default 0 V) on the actuators.
    """
    if ordering not in (GAUSS_SEIDEL, JACOBI):
        raise ValueError(f"ordering must be {GAUSS_SEIDEL!r} or {JACOBI!r} (got {ordering!r})")
    n, p = plate.n_modes, plate.n_patches
    if controller is None:
        return _open_loop(plate, stop_time, step, f_ext, open_loop_voltage)
    if controller.n_patches != p:
        raise ValueError(f"the controller is designed for {controller.n_patches} patches, the "
                         f"plate has {p}: they must have the same patches")
    n_steps = communication_steps(stop_time, step)
    x = plate.initial_state()
    t = np.arange(n_steps + 1) * step
    q, qd = np.zeros((n_steps + 1, n)), np.zeros((n_steps + 1, n))
    v_sens, v_act = np.zeros((n_steps + 1, p)), np.zeros((n_steps + 1, p))
    n_c = controller.n_modes
    q_hat, qd_hat = np.zeros((n_steps + 1, n_c)), np.zeros((n_steps + 1, n_c))
    commands = np.zeros((n_steps + 1, p))
    saturated = np.zeros(n_steps + 1, dtype=bool)
    held = np.zeros(p)
    for k in range(n_steps + 1):
        q[k], qd[k] = x[:n], x[n:]
        v_sens[k] = plate.sensor_voltages(x)
        if k == n_steps:
            break
        tk = t[k]
        command = controller.step(tk, step, v_sens[k])
        last = controller.last
        q_hat[k], qd_hat[k], saturated[k] = last.q_hat, last.qd_hat, last.saturated
        commands[k] = command
        applied = command if ordering == GAUSS_SEIDEL else held
        held = command
        v_act[k] = applied
        x = plate.step(x, tk, step, applied, f_ext(tk) if f_ext else 0.0)
    v_act[-1] = v_act[-2]
    return ClosedLoopResult(t, q, qd, v_sens, v_act, commands, q_hat, qd_hat, saturated)


def _open_loop(plate: PlateModel, stop_time: float, step: float,
               f_ext: Callable[[float], float] | None,
               voltage: np.ndarray | None) -> ClosedLoopResult:
    """The plate's one open-loop runner, in the closed loop's result layout."""
    held = np.zeros(plate.n_patches) if voltage is None else np.asarray(voltage, dtype=float)
    traj = run_open_loop(plate, stop_time, step, v_act=lambda _t: held, f_ext=f_ext)
    rows, n, p = len(traj.t), plate.n_modes, plate.n_patches
    return ClosedLoopResult(traj.t, traj.q, traj.qd, traj.v_sens, np.tile(held, (rows, 1)),
                            np.zeros((rows, p)), np.zeros((rows, n)), np.zeros((rows, n)),
                            np.zeros(rows, dtype=bool))
