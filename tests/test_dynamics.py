"""Time stepping: energy conservation, the nonlinear backbone, determinism and step independence."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.special import ellipk

from fmu_plate import PlateModel, PlateParams

from helpers.plates import square_params


def free_vibration(model: PlateModel, duration: float, step: float) -> np.ndarray:
    x = model.initial_state()
    out = [x]
    for k in range(int(round(duration / step))):
        x = model.step(x, k * step, step)
        out.append(x)
    return np.array(out)


def test_undamped_nonlinear_free_vibration_conserves_energy() -> None:
    p = PlateParams(zeta=0.0, pulse_F=0.0, q0=(3e-3, -3e-3), qd0=(0.0, 0.5))  # W/h = 1
    model = PlateModel(p)
    states = free_vibration(model, 0.2, 1e-4)
    energy = np.array([model.total_energy(x) for x in states])
    e = model.energies(states[0])
    assert e["membrane"] > e["bending"] / 2, "the cubic terms matter at W/h = 1"
    drift = np.abs(energy / energy[0] - 1).max()
    assert drift < 5e-4
    # The drift is integrator error: it falls at RK4's rate as the substep shrinks.
    fine = PlateModel(p.with_(max_phase_step=p.max_phase_step / 2))
    fine_energy = np.array([fine.total_energy(x) for x in free_vibration(fine, 0.2, 1e-4)])
    assert np.abs(fine_energy / fine_energy[0] - 1).max() < drift / 4


def test_damped_energy_balance() -> None:
    """E(0) - E(T) equals the energy dissipated by modal damping, int q'^T C q' dt."""
    p = PlateParams(pulse_F=0.0, q0=(1.5e-3, -1e-3), zeta=(0.01, 0.02))
    model = PlateModel(p)
    step = 2e-5
    states = free_vibration(model, 0.1, step)
    energy = np.array([model.total_energy(x) for x in states])
    assert np.all(np.diff(energy) <= 1e-12 * energy[0])
    qd = states[:, model.n_modes:]
    dissipated = np.trapezoid((qd**2) @ model.damping, dx=step)
    assert energy[0] - energy[-1] == pytest.approx(dissipated, rel=1e-4)


def measured_frequency(model: PlateModel, periods: int = 6) -> float:
    """Mean angular frequency from upward zero crossings of q1 in free vibration."""
    omega_guess = model.omega[0]
    step = 2 * math.pi / omega_guess / 400
    states = free_vibration(model, periods * 2 * math.pi / omega_guess, step)
    q = states[:, 0]
    t = np.arange(len(q)) * step
    idx = np.nonzero((q[:-1] < 0) & (q[1:] >= 0))[0]
    crossings = t[idx] - q[idx] * step / (q[idx + 1] - q[idx])
    return 2 * math.pi / np.mean(np.diff(crossings))


def duffing_exact_frequency(omega0: float, eps: float, amplitude: float) -> float:
    """Exact frequency of x'' + omega0^2 x + eps x^3 = 0 released from rest at x = amplitude."""
    w2 = omega0**2 + eps * amplitude**2
    return 2 * math.pi * math.sqrt(w2) / (4 * ellipk(eps * amplitude**2 / (2 * w2)))


# Chu & Herrmann (1956), square plate with immovable edges, nu = 0.3, omega_NL/omega_L: the values
# later comparisons quote (for example Han & Petyt, Comput. Struct. 63, 1997). They equal the
# exact single-mode elliptic solution for nu = 0.3; with nu = 0.316 the ratio at W/h = 1 would be
# 1.4045, so the Poisson ratio of a source matters at this precision.
CHU_HERRMANN = {0.2: 1.0195, 0.4: 1.0757, 0.6: 1.1625, 0.8: 1.2734, 1.0: 1.4024}


@pytest.mark.parametrize("w_over_h", sorted(CHU_HERRMANN))
def test_backbone_matches_duffing_and_chu_herrmann(w_over_h: float) -> None:
    p = square_params(modes=((1, 1),), zeta=0.0, pulse_F=0.0, q0=w_over_h * 2e-3)
    model = PlateModel(p)
    omega0 = model.omega[0]
    eps = model.membrane.force(np.array([1.0]))[0] / model.mass[0]  # sigma = m eps q^3
    amplitude = w_over_h * p.h
    measured = measured_frequency(model)
    exact = duffing_exact_frequency(omega0, eps, amplitude)
    harmonic_balance = omega0 * math.sqrt(1 + 0.75 * eps * amplitude**2 / omega0**2)
    assert measured == pytest.approx(exact, rel=2e-5)
    assert measured == pytest.approx(harmonic_balance, rel=6e-3)
    assert measured / omega0 == pytest.approx(CHU_HERRMANN[w_over_h], abs=6e-5)


def test_backbone_softer_with_movable_edges() -> None:
    base = square_params(modes=((1, 1),), zeta=0.0, pulse_F=0.0, q0=2e-3)
    ratios = [measured_frequency(PlateModel(base.with_(inplane=k))) / PlateModel(base).omega[0]
              for k in (0, 1)]
    # Movable: omega^2/omega0^2 = 1 + 3/4 * (3/8)(1 - nu^2) (W/h)^2 by harmonic balance.
    assert ratios[0] == pytest.approx(math.sqrt(1 + 0.75 * 0.375 * (1 - 0.09)), rel=6e-3)
    assert ratios[0] < ratios[1]


def forced_nonlinear_run(max_phase_step: float) -> tuple[np.ndarray, np.ndarray]:
    """(stepped, DOP853 at rtol 1e-12) final states of a strong forced nonlinear response."""
    p = PlateParams(pulse_F=2000.0, pulse_T=0.02, pulse_t0=0.005, load_x=0.13, load_y=0.15,
                    max_phase_step=max_phase_step)
    model = PlateModel(p)
    v = np.array([40.0, -25.0])
    step = 1e-3
    state = model.initial_state()
    for k in range(40):
        state = model.step(state, k * step, step, v, 3.0)
    edges = [0.0, 0.005, 0.025, 0.04]
    x = model.initial_state()
    for t0, t1 in zip(edges, edges[1:], strict=False):
        t_mid = 0.5 * (t0 + t1)  # the pulse is constant on each piece

        def rhs(t: float, y: np.ndarray, t_mid: float = t_mid) -> np.ndarray:
            return model.derivative(t_mid, y, v, 3.0)

        sol = solve_ivp(rhs, (t0, t1), x, method="DOP853", rtol=1e-12, atol=1e-16)
        x = sol.y[:, -1]
    assert np.abs(state[:2]).max() > 0.3 * p.h, "large enough for the cubic terms"
    return state, x


def test_forced_response_matches_adaptive_reference_solver() -> None:
    """The pulse response of the nonlinear 2-mode plate (W/h ~ 0.8) against scipy's DOP853."""
    stepped, reference = forced_nonlinear_run(PlateParams().max_phase_step)
    scale = np.abs(reference).max()
    assert np.allclose(stepped, reference, rtol=5e-4, atol=5e-4 * scale)
    # Converges at RK4's rate when the substeps shrink.
    fine, _ = forced_nonlinear_run(0.04)
    assert np.abs(fine - reference).max() < np.abs(stepped - reference).max() / 50


def test_accuracy_does_not_depend_on_the_communication_step() -> None:
    """Free vibration at W/h = 1 (tangent frequency up to 3x the linear one): every
    communication step gives the DOP853 solution to the same accuracy, also when a step starts
    near a zero crossing and reaches the peak inside the step."""
    p = PlateParams(q0=(3e-3, 1.5e-3), pulse_F=0.0, zeta=0.0)
    model = PlateModel(p)
    reference = solve_ivp(lambda t, y: model.derivative(t, y), (0.0, 0.1),
                          model.initial_state(), method="DOP853", rtol=1e-12,
                          atol=1e-15).y[:, -1]
    for step in (1e-5, 1e-4, 1e-3, 1e-2):
        x = model.initial_state()
        for k in range(int(round(0.1 / step))):
            x = model.step(x, k * step, step)
        assert np.abs(x[:2] - reference[:2]).max() < 1.5e-4 * p.h, step


def test_steps_are_split_at_the_pulse_edges() -> None:
    model = PlateModel(PlateParams(pulse_t0=0.00125, pulse_T=0.0025, zeta=0.0, nonlinear=False))
    one = model.step(model.initial_state(), 0.0, 0.005)
    many = model.initial_state()
    for k in range(4):
        many = model.step(many, k * 0.00125, 0.00125)
    assert np.allclose(one, many, rtol=1e-6, atol=1e-6 * np.abs(many).max())


def test_deterministic_bit_identical() -> None:
    p = PlateParams(q0=(1e-3, 5e-4))
    a = free_vibration(PlateModel(p), 0.05, 1e-4)
    b = free_vibration(PlateModel(p), 0.05, 1e-4)
    assert np.array_equal(a, b)


def test_quasi_static_deflection_under_the_papers_pulse(paper_plate: PlateModel) -> None:
    p = paper_plate.params
    x = paper_plate.initial_state()
    step = 1e-4
    history = []
    for k in range(int(0.9 / step)):
        x = paper_plate.step(x, k * step, step)
        history.append(x[0])
    static = p.pulse_F / paper_plate.stiffness[0]  # psi_11 = 1 at the centre
    late = np.array(history[-2000:])
    assert late.mean() == pytest.approx(static, rel=2e-3)
    assert np.ptp(late) < 0.2 * static, "the step-on transient has decayed by 0.9 s"
