"""Closed-loop tests of the pure controllers on the pure plate (no FMI)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from cosim.metrics import attenuation_db, rms, settling_time, window_mask
from cosim.scenarios import SCENARIOS
from fmu_controller import CONTROLLERS, ModalController, make_controller, run_closed_loop
from fmu_controller.basis import FOLD, RESTART, ChebyshevBasis
from fmu_controller.estimator import ModalEstimator
from fmu_plate import PlateModel, PlateParams

from helpers.tables import RECORDED_TABLES

NAMES = ["vvec", "fbl", "bsc", "dvf", "ppf"]
STEP = 1e-4

# Attenuation (dB, RMS modal amplitude in the scenario's window) each controller must at least
# reach: (FAT laws and DVF, PPF). The measured values are 2-3 dB better (see the printed table);
# PPF, a position-feedback filter, damps less than the velocity-based laws at the same voltage.
REQUIRED_DB = {"paper": (-14.0, -7.0), "amplitude-0.5": (-14.0, -12.5),
               "amplitude-1": (-13.5, -10.0), "sine": (-20.0, -24.0)}


@pytest.fixture(scope="module")
def open_loops() -> dict:
    out = {}
    for name in REQUIRED_DB:
        scenario = SCENARIOS[name]
        out[name] = run_closed_loop(PlateModel(scenario.plate_params()), None,
                                    scenario.stop_time, STEP, scenario.f_ext())
    return out


@pytest.fixture(scope="module")
def closed_loops() -> dict:
    out = {}
    for name in REQUIRED_DB:
        scenario = SCENARIOS[name]
        params = scenario.plate_params()
        for ctrl in NAMES:
            out[name, ctrl] = run_closed_loop(PlateModel(params), make_controller(ctrl, params),
                                              scenario.stop_time, STEP, scenario.f_ext())
    return out


@pytest.mark.slow  # the closed-loop fixture runs 4 scenarios x 5 laws
def test_every_controller_suppresses_vibration(open_loops: dict, closed_loops: dict) -> None:
    lines = [f"{'scenario':<15}{'controller':<11}{'RMS q [m]':>11}{'atten. [dB]':>12}"
             f"{'settling [s]':>13}{'open [s]':>10}{'peak V':>10}"]
    for name, required in REQUIRED_DB.items():
        scenario = SCENARIOS[name]
        ol = open_loops[name]
        mask = window_mask(ol.t, scenario.window_start)
        open_rms = rms(ol.q[mask])
        threshold = 0.05 * np.abs(ol.q[mask]).max()
        open_settle = settling_time(ol.t, ol.q, threshold, scenario.window_start)
        for ctrl in NAMES:
            r = closed_loops[name, ctrl]
            assert np.all(np.isfinite(r.q)), (name, ctrl)
            db = attenuation_db(rms(r.q[mask]), open_rms)
            settle = settling_time(r.t, r.q, threshold, scenario.window_start)
            peak_v = np.abs(r.v_act).max()
            lines.append(f"{name:<15}{ctrl:<11}{rms(r.q[mask]):>11.3e}{db:>12.1f}"
                         f"{settle:>13.3f}{open_settle:>10.3f}{peak_v:>10.0f}")
            assert db < required[ctrl == "ppf"], (name, ctrl, db)
            if scenario.settles:
                # At least four times faster than the open loop (which may never settle).
                assert settle < min(open_settle, scenario.stop_time) / 4, (name, ctrl, settle)
    RECORDED_TABLES.append(("closed-loop metrics (pure models, 1e-4 s step)", lines))
    print("\n".join(lines))


@pytest.mark.slow  # the closed-loop fixture runs 4 scenarios x 5 laws
def test_voltages_needed_are_reported_plainly(closed_loops: dict) -> None:
    """With realistic piezo constants the paper's gains need kilovolts; nothing is rescaled."""
    peak = {ctrl: np.abs(closed_loops["paper", ctrl].v_act).max() for ctrl in NAMES}
    assert all(v > 500 for v in peak.values()), peak


def test_v_max_is_never_exceeded() -> None:
    scenario = SCENARIOS["paper"]
    params = scenario.plate_params()
    for ctrl in NAMES:
        r = run_closed_loop(PlateModel(params), make_controller(ctrl, params, v_max=150.0), 1.5,
                            STEP)
        assert np.abs(r.v_act).max() <= 150.0 + 1e-12, ctrl
        assert r.saturated.any(), "the limit is active in this scenario"
        assert np.all(np.isfinite(r.q)) and np.abs(r.q[-2000:]).max() < 1e-4


@pytest.mark.parametrize("factor", [0.8, 1.2])
def test_robust_to_20_percent_plant_errors(factor: float) -> None:
    nominal = PlateParams(pulse_F=0.0, q0=(1.5e-3, 7.5e-4))
    true = nominal.with_(E=nominal.E * factor, h=nominal.h * factor, zeta=0.005 * factor)
    open_loop = run_closed_loop(PlateModel(true), None, 0.3, STEP)
    open_rms = rms(open_loop.q)
    for ctrl in NAMES:
        r = run_closed_loop(PlateModel(true), make_controller(ctrl, nominal), 0.3, STEP)
        assert np.all(np.isfinite(r.q)), ctrl
        assert np.abs(r.q[-500:]).max() < 0.05 * np.abs(r.q).max(), ctrl
        assert attenuation_db(rms(r.q), open_rms) < -8.0, ctrl


@pytest.mark.parametrize("mapping", [FOLD, RESTART])
def test_runs_much_longer_than_the_fat_window_stay_bounded(mapping: int) -> None:
    params = PlateParams(pulse_F=2.0, pulse_T=0.3)
    for ctrl in ["vvec", "fbl", "bsc"]:
        controller = make_controller(ctrl, params, fat_window=0.05, fat_mapping=mapping,
                                     Q_eta=1e4)
        r = run_closed_loop(PlateModel(params), controller, 0.6, STEP)  # 12 windows
        assert np.all(np.isfinite(r.q)) and np.abs(r.q[-1000:]).max() < 2e-6, ctrl
        assert controller.weight_norm() < 1e2, ctrl


def test_chebyshev_basis_never_leaves_its_interval() -> None:
    for mapping in (FOLD, RESTART):
        basis = ChebyshevBasis(15, 0.7, mapping)
        for t in np.concatenate([np.linspace(0, 5, 2001), [1e6 + 0.123, 3.5e9]]):
            phi = basis(float(t))
            assert np.all(np.abs(phi) <= 1.0 + 1e-12)
    # fold: T_k(cos(pi t / T)) = cos(k pi t / T)
    basis = ChebyshevBasis(6, 0.7, FOLD)
    t = 0.31
    assert np.allclose(basis(t), np.cos(np.arange(6) * math.pi * t / 0.7), atol=1e-12)


def test_estimator_recovers_modal_state_from_sensor_voltages() -> None:
    """Open-loop nonlinear plate (W/h = 0.5) with an unknown 10 N pulse: after 10 ms the
    estimates are within 1 % (q) and 5 % (q') RMS of the true values."""
    params = PlateParams(q0=(1.5e-3, 5e-4), pulse_t0=0.05, pulse_T=0.1)
    model = PlateModel(params)
    nominal = PlateModel(params.with_(nonlinear=False))
    estimator = ModalEstimator(nominal.sensor, nominal.modes, nominal.omega, nominal.zeta,
                               nominal.mass)
    x = model.initial_state()
    errors, truth = [], []
    for k in range(3000):
        q_hat, qd_hat = estimator.correct(model.sensor_voltages(x), STEP)
        if k >= 100:
            errors.append(np.concatenate([q_hat - x[:2], qd_hat - x[2:]]))
            truth.append(x)
        estimator.predict(np.zeros(2), np.zeros(2))
        x = model.step(x, k * STEP, STEP)
    errors, truth = np.array(errors), np.array(truth)
    for i in range(2):
        assert rms(errors[:, i]) < 0.01 * rms(truth[:, i])
        assert rms(errors[:, 2 + i]) < 0.05 * rms(truth[:, 2 + i])


def test_estimator_refuses_layouts_that_cannot_observe_the_modes() -> None:
    # Both patches on the nodal line x = a/2 of mode (2,1).
    with pytest.raises(ValueError, match="cannot observe the modes.*\\(2, 1\\)"):
        make_controller("dvf", PlateParams(patch_x=(0.2, 0.2), patch_y=(0.1, 0.25)))
    with pytest.raises(ValueError, match="1 patch\\(es\\) cannot observe 2 modes"):
        make_controller("dvf", PlateParams(patch_x=(0.1,), patch_y=(0.175,)))


def vvec_ideal_case(sign: float, steps: int = 20000, dt: float = 1e-5) -> tuple[list, float]:
    """VVEC on M q'' + eta(t) = u with the true state and eta exactly in the basis span.

    Returns V(t) = s^T M s / 2 + sum |w~|^2 / (2 Q) and the final weight norm."""
    params = PlateParams()
    controller = make_controller("vvec", params, drift=0, kappa=0.0, fat_window=0.1,
                                 Q_eta=2e3, Q_M=1.0)
    controller.adaptation_sign = sign
    n, nb = controller.n_modes, controller.basis.n
    rng = np.random.default_rng(5)
    w_eta_true = rng.normal(size=(nb, n)) * 0.2  # N
    m_true = np.diag(controller.m_nom)
    w_m_true = np.zeros((nb, n, n))
    w_m_true[0] = m_true
    w_m_true = w_m_true.reshape(nb, n * n)  # the controller's storage layout
    q, qd = np.array([1e-4, -5e-5]), np.array([0.0, 0.01])
    g = controller.gains
    history = []
    for k in range(steps):
        t = k * dt
        u = controller.command(t, q, qd)
        s = qd + g.Lambda * q
        v = 0.5 * s @ m_true @ s + 0.5 * (np.sum((w_eta_true - controller.w_eta) ** 2) / g.Q_eta
                                         + np.sum((w_m_true - controller.w_m) ** 2) / g.Q_M)
        history.append((v, 0.5 * s @ m_true @ s))
        controller.saturated = False
        controller.adapt(t, dt)
        acc = np.linalg.solve(m_true, u - controller.basis(t) @ w_eta_true)
        q, qd = q + dt * qd + 0.5 * dt * dt * acc, qd + dt * acc
    return history, controller.weight_norm()


def test_vvec_lyapunov_function_is_non_increasing_in_the_ideal_case() -> None:
    history, _ = vvec_ideal_case(sign=-1.0)
    v, kinetic = np.array(history).T
    assert np.all(np.diff(v) <= 1e-6 * v[0]), np.diff(v).max() / v[0]
    assert kinetic[-1] < 2e-2 * kinetic[0], "s -> 0: the tracking error decays"
    # The paper's printed '+' sign makes the same function grow, and s with it.
    wrong, _ = vvec_ideal_case(sign=+1.0)
    v_wrong, kinetic_wrong = np.array(wrong).T
    assert v_wrong[-1] > v_wrong[0] and np.mean(np.diff(v_wrong) > 0) > 0.8
    assert kinetic_wrong[-1] > 10 * kinetic[-1]


def test_vvec_weights_bounded_with_tenfold_q_eta_and_the_wrong_sign_drifts() -> None:
    scenario = SCENARIOS["sine"]
    params = scenario.plate_params()

    def final_weights(q_eta: float, sign: float) -> float:
        controller = make_controller("vvec", params, Q_eta=q_eta, drift=0)
        controller.adaptation_sign = sign
        try:
            run_closed_loop(PlateModel(params), controller, 1.0, STEP, scenario.f_ext())
        except FloatingPointError:
            return math.inf
        return controller.weight_norm()

    # Tenfold the paper's Q_eta: bounded. (In SI units the paper's value barely adapts.)
    assert final_weights(750.0, -1.0) < 1.0
    # Where the adaptation acts (Q_eta = 3e4), the corrected law stays bounded and the
    # paper's printed sign drifts.
    assert final_weights(3e4, -1.0) < 5.0
    assert final_weights(3e4, +1.0) > 100.0


def test_invalid_gains_are_rejected_with_the_parameter_name() -> None:
    cases = [("vvec", {"K_ds": -1.0}, "'K_ds'"), ("vvec", {"Lambda": 0.0}, "'Lambda'"),
             ("vvec", {"Q_eta": -75.0}, "'Q_eta'"), ("vvec", {"Phi": 0.0}, "'Phi'"),
             ("vvec", {"fat_n": 0}, "'fat_n'"), ("vvec", {"fat_window": -1.0}, "'fat_window'"),
             ("vvec", {"fat_mapping": 3}, "'fat_mapping'"), ("vvec", {"drift": 5}, "'drift'"),
             ("fbl", {"Theta": 0.0}, "'Theta'"), ("bsc", {"c1": -2.0}, "'c1'"),
             ("dvf", {"G_v": 0.0}, "'G_v'"), ("ppf", {"g": 1.0}, "'g'"),
             ("ppf", {"zeta_f": -0.1}, "'zeta_f'"), ("ppf", {"filter_ratio": 11.0},
                                                        "'filter_ratio'"),
             ("dvf", {"v_max": -5.0}, "'v_max'"),
             ("dvf", {"est_bandwidth": 0.0}, "'est_bandwidth'")]
    for name, gains, message in cases:
        with pytest.raises(ValueError, match=message):
            make_controller(name, PlateParams(), **gains)
    with pytest.raises(ValueError, match="unknown controller"):
        make_controller("pid", PlateParams())
    with pytest.raises(ValueError, match="has no gain"):
        make_controller("dvf", PlateParams(), K_ds=3.0)


def continue_run(controller: ModalController, plate: PlateModel, x0: np.ndarray) -> np.ndarray:
    """Voltages of 100 more closed-loop steps from plate state x0."""
    x = x0.copy()
    out = []
    for k in range(200, 300):
        v = controller.step(k * STEP, STEP, plate.sensor_voltages(x))
        out.append(v)
        x = plate.step(x, k * STEP, STEP, v)
    return np.array(out)


def run_steps(controller: Any, plate: PlateModel, steps: int) -> np.ndarray:
    """The plate's state after ``steps`` closed-loop steps from its initial state."""
    x = plate.initial_state()
    for k in range(steps):
        x = plate.step(x, k * STEP, STEP, controller.step(k * STEP, STEP,
                                                          plate.sensor_voltages(x)))
    return x


def test_state_save_and_restore_continue_identically() -> None:
    params = PlateParams()
    for name in CONTROLLERS:
        plate = PlateModel(params)
        controller = make_controller(name, params)
        x = run_steps(controller, plate, 200)
        saved_state = controller.state()
        reference = continue_run(controller, plate, x)
        fresh = make_controller(name, params)
        fresh.load_state(saved_state)
        assert np.array_equal(continue_run(fresh, plate, x), reference), name


@pytest.mark.parametrize("native", [True, False])
def test_a_restored_state_continues_the_slew_limit_from_the_saved_voltages(native: bool) -> None:
    """The slew limit starts from the last voltages, so a state carries them: without them the
    restored controller's first step would jump (tested to differ)."""
    params = PlateParams()
    for name in CONTROLLERS:
        plate = PlateModel(params)
        # a slew rate that binds for this law: a third of its fastest change unlimited
        free = make_controller(name, params)
        x = run_steps(free, plate, 200)
        slew = float(np.abs(np.diff(continue_run(free, plate, x), axis=0)).max()) / STEP / 3
        controller = make_controller(name, params, slew_rate=slew)
        if not native:
            controller.kernel = None
        x = run_steps(controller, plate, 200)
        saved_state = controller.state()
        reference = continue_run(controller, plate, x)
        fresh = make_controller(name, params, slew_rate=slew)
        without = make_controller(name, params, slew_rate=slew)
        if not native:
            fresh.kernel = without.kernel = None
        fresh.load_state(saved_state)
        assert np.array_equal(continue_run(fresh, plate, x), reference), name
        without.load_state({key: value for key, value in saved_state.items() if key != "last_v"})
        assert not np.array_equal(continue_run(without, plate, x), reference), name
