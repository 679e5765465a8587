"""LQG: LQR on the design model with a Kalman filter of the sensor voltages."""

from __future__ import annotations

import numpy as np
import pytest

from cosim.frf import LinearLoop
from cosim.metrics import attenuation_db, rms, window_mask
from cosim.scenarios import SCENARIOS
from fmu_controller import make_controller, run_closed_loop
from fmu_plate import PlateModel, PlateParams

STEP = 1e-4


def riccati_by_iteration(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray,
                         steps: int = 200000) -> np.ndarray:
    """The LQR gain from the Riccati difference equation run to convergence (not scipy's
    DARE solver: an independent route to the same fixed point)."""
    x = q.copy()
    for _ in range(steps):
        k = np.linalg.solve(r + b.T @ x @ b, b.T @ x @ a)
        new = q + a.T @ x @ (a - b @ k)
        new = 0.5 * (new + new.T)
        if np.max(np.abs(new - x)) <= 1e-13 * np.max(np.abs(new)):
            return np.linalg.solve(r + b.T @ new @ b, b.T @ new @ a)
        x = new
    raise AssertionError("the Riccati iteration did not converge")


def matched(found: np.ndarray, expected: np.ndarray, tol: float) -> bool:
    """Every expected eigenvalue has its own found eigenvalue within tol (greedy pairing)."""
    left = list(found)
    for value in expected:
        k = int(np.argmin([abs(value - f) for f in left]))
        if abs(value - left[k]) > tol:
            return False
        left.pop(k)
    return True


@pytest.mark.parametrize("voltage", [30.0, 300.0])
def test_closed_loop_poles_are_the_regulators_and_the_filters(voltage: float) -> None:
    """Separation principle: on the design model the closed loop of the plate (the analysis's
    own sampled plate) and LQG has the poles of A - B K and of A (I - L C), K and L found here
    by iterating the two Riccati difference equations; the shared estimator's poles (it runs
    for the outputs, outside the loop) make up the rest."""
    plate = PlateParams()
    law = make_controller("lqg", plate, lqr_voltage=voltage)
    m = law.sampled_model(STEP)
    n, p = law.n_modes, law.n_patches
    g = law.gains
    q = np.diag(np.concatenate([np.ones(n), 1 / law.nominal.omega**2])) / g.lqr_deflection**2
    k = riccati_by_iteration(m.A, m.B, q, np.eye(p) / g.lqr_voltage**2)
    # the filter's gain is the dual regulator's: L^T = the gain of (A^T, C^T, G W G^T, R)
    kalman = riccati_by_iteration(m.A.T, m.C.T, g.kf_force**2 * m.G @ m.G.T,
                                  g.kf_noise**2 * np.eye(p))  # = (A S C^T (..)^-1)^T
    dual = np.linalg.eigvals(m.A - kalman.T @ m.C)  # = eig(A (I - L C))
    expected = np.concatenate([np.linalg.eigvals(m.A - m.B @ k), dual])
    poles = np.linalg.eigvals(LinearLoop(plate, law, STEP).A)
    assert matched(poles, expected, 1e-9)
    assert np.max(np.abs(poles)) < 1.0
    # the law's own gains: K equal, and its filter's poles those of the dual regulator
    law_k, ell, _m = law.gains_at(STEP)
    assert law_k == pytest.approx(k, rel=1e-6, abs=1e-9 * np.abs(k).max())
    assert matched(np.linalg.eigvals(m.A @ (np.eye(2 * n) - ell @ m.C)), dual, 1e-9)


def test_a_cheaper_voltage_buys_more_attenuation_for_more_volts() -> None:
    scenario = SCENARIOS["paper"]
    params = scenario.plate_params()
    open_loop = run_closed_loop(PlateModel(params), None, scenario.stop_time, STEP)
    mask = window_mask(open_loop.t, scenario.window_start)
    rows = []
    for voltage in (30.0, 300.0):
        run = run_closed_loop(PlateModel(params), make_controller("lqg", params,
                                                                  lqr_voltage=voltage),
                              scenario.stop_time, STEP)
        rows.append((attenuation_db(rms(run.q[mask]), rms(open_loop.q[mask])),
                     float(np.abs(run.v_act).max())))
    (cheap_db, cheap_v), (default_db, default_v) = rows
    assert default_db < cheap_db - 5.0 < -5.0 and default_v > 3 * cheap_v


@pytest.mark.parametrize("weights", [{}, {"lqr_deflection": 2e-5, "kf_noise": 3e-3},
                                     {"lqr_voltage": 1e5}, {"kf_force": 0.01}],
                         ids=["defaults", "stiff", "cheap-voltage", "quiet-plate"])
def test_the_riccati_solutions_satisfy_their_equations_to_rounding(weights: dict) -> None:
    """Both Riccati equations' residuals at the law's solutions, at the default weights and at
    their extremes (where scipy's solution alone leaves a residual of 1e-10 of itself): at
    rounding, the level the standalone FMU's doubling reaches as well."""
    from fmu_controller.estimator import stabilising_riccati

    law = make_controller("lqg", PlateParams(), **weights)
    m = law.sampled_model(STEP)
    n, p, g = law.n_modes, law.n_patches, law.gains
    q = np.diag(np.concatenate([np.ones(n), 1 / law.nominal.omega**2])) / g.lqr_deflection**2
    problems = [(m.A, m.B, q, np.eye(p) / g.lqr_voltage**2),
                (m.A.T, m.C.T, g.kf_force**2 * m.G @ m.G.T, g.kf_noise**2 * np.eye(p))]
    for a, b, q_, r in problems:
        x = stabilising_riccati(a, b, q_, r)
        t = a.T @ x @ b
        residual = a.T @ x @ a - x - t @ np.linalg.solve(r + b.T @ x @ b, t.T) + q_
        assert np.abs(residual).max() <= 1e-14 * np.abs(x).max()
        assert np.all(np.abs(np.linalg.eigvals(a - b @ np.linalg.solve(
            r + b.T @ x @ b, t.T))) < 1)  # the stabilising one
