"""The exact cosine-series von Karman coupling against an independent numerical method."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_plate import PlateModel, PlateParams
from fmu_plate.membrane import Membrane

import helpers.reference_vonkarman as ref
from helpers.plates import square_params

COUPLED = ((1, 1), (2, 1), (1, 2), (3, 1), (2, 2), (1, 3), (3, 3))


def membrane_for(p: PlateParams, modes: tuple[tuple[int, int], ...]) -> Membrane:
    return Membrane(modes, p.a, p.b, p.h, p.E, p.nu, p.inplane)


@pytest.mark.parametrize("inplane", [0, 1])
def test_cubic_coefficients_match_numerical_galerkin(inplane: int) -> None:
    p = PlateParams(inplane=inplane)
    exact = membrane_for(p, COUPLED).cubic_tensor()
    numerical = ref.cubic_tensor(COUPLED, p.a, p.b, p.h, p.E, p.nu, inplane)
    scale = np.abs(numerical).max()
    assert np.abs(exact - numerical).max() <= 1e-8 * scale
    significant = np.abs(numerical) > 1e-6 * scale
    assert np.all(np.abs(exact - numerical)[significant]
                  <= 1e-8 * np.abs(numerical)[significant])
    # Modes with different parity couple: the set is not diagonal.
    assert np.abs(exact[0, 1, 1, 0]) > 1e-3 * scale


@pytest.mark.parametrize("inplane", [0, 1])
def test_force_matches_numerical_galerkin(inplane: int) -> None:
    p = PlateParams(inplane=inplane)
    membrane = membrane_for(p, COUPLED)
    q = np.random.default_rng(7).normal(size=len(COUPLED)) * p.h
    exact = membrane.force(q)
    numerical = ref.nonlinear_force(q, COUPLED, p.a, p.b, p.h, p.E, p.nu, inplane)
    assert np.allclose(exact, numerical, rtol=1e-8, atol=1e-10 * np.abs(numerical).max())
    tensor = np.einsum("kijl,i,j,l->k", membrane.cubic_tensor(), q, q, q)
    assert np.allclose(exact, tensor, rtol=1e-10, atol=1e-12 * np.abs(exact).max())


@pytest.mark.parametrize("inplane", [0, 1])
def test_force_is_gradient_of_membrane_energy(inplane: int) -> None:
    p = PlateParams(inplane=inplane)
    membrane = membrane_for(p, COUPLED)
    q = np.random.default_rng(3).normal(size=len(COUPLED)) * p.h
    # The energy itself against quadrature of the membrane strain energy density.
    assert membrane.energy(q) == pytest.approx(
        ref.membrane_energy(q, COUPLED, p.a, p.b, p.h, p.E, p.nu, inplane), rel=1e-10)
    step = 1e-4 * p.h
    gradient = np.empty(len(q))
    for k in range(len(q)):
        dq = np.zeros(len(q))
        dq[k] = step
        # fourth-order central difference
        gradient[k] = (8 * (membrane.energy(q + dq) - membrane.energy(q - dq))
                       - (membrane.energy(q + 2 * dq) - membrane.energy(q - 2 * dq))) / (12 * step)
    assert np.allclose(membrane.force(q), gradient, rtol=1e-7,
                       atol=1e-9 * np.abs(gradient).max())
    # Euler's theorem for a quartic form: q . sigma(q) = 4 U(q).
    assert q @ membrane.force(q) == pytest.approx(4 * membrane.energy(q), rel=1e-12)


def test_single_mode_closed_forms() -> None:
    # Textbook single-mode Duffing coefficients of the (1,1) mode (e.g. Chia, Nonlinear Analysis
    # of Plates, 1980): movable  E h a b W^3 (alpha^4 + beta^4) / 64,
    # immovable adds E h a b W^3 (alpha^4 + beta^4 + 2 nu alpha^2 beta^2) / (32 (1 - nu^2)).
    p = PlateParams()
    al, be, w = math.pi / p.a, math.pi / p.b, 1.3e-3
    movable = p.E * p.h * p.a * p.b * w**3 * (al**4 + be**4) / 64
    extra = p.E * p.h * p.a * p.b * w**3 * (al**4 + be**4 + 2 * p.nu * al**2 * be**2) / (
        32 * (1 - p.nu**2))
    q = np.array([w])
    assert membrane_for(p.with_(inplane=0), ((1, 1),)).force(q)[0] == pytest.approx(
        movable, rel=1e-13)
    assert membrane_for(p, ((1, 1),)).force(q)[0] == pytest.approx(movable + extra, rel=1e-13)


def test_movable_edges_stay_straight() -> None:
    """The movable cosine series keeps every edge straight and free of mean normal stress.

    u(a, y) - u(0, y) = int_0^a [(sigma_x - nu sigma_y)/E - w_x^2/2] dx must not depend on y.
    """
    p = PlateParams(inplane=0)
    modes = ((1, 1), (2, 1), (1, 2), (2, 2))
    membrane = membrane_for(p, modes)
    q = np.array([1.0, -0.6, 0.4, 0.3]) * p.h
    coeffs = membrane.stress_function(q)
    xs, wx = np.polynomial.legendre.leggauss(60)
    x = (xs + 1) * p.a / 2
    wx = wx * p.a / 2
    ys = np.linspace(0.01, p.b - 0.01, 9)
    opening = []
    for y in ys:
        sx = sum(-c * (r * math.pi / p.b) ** 2 * np.cos(pp * math.pi * x / p.a)
                 * math.cos(r * math.pi * y / p.b) for (pp, r), c in coeffs.items())
        sy = sum(-c * (pp * math.pi / p.a) ** 2 * np.cos(pp * math.pi * x / p.a)
                 * math.cos(r * math.pi * y / p.b) for (pp, r), c in coeffs.items())
        w_x = sum(qi * (m * math.pi / p.a) * np.cos(m * math.pi * x / p.a)
                  * math.sin(n * math.pi * y / p.b) for qi, (m, n) in zip(q, modes, strict=True))
        opening.append(float(wx @ ((sx - p.nu * sy) / p.E - 0.5 * w_x**2)))
    opening = np.array(opening)
    assert np.ptp(opening) <= 1e-10 * np.abs(opening).max()


def test_evaluation_cost_scaling_is_stated() -> None:
    """Twenty modes keep a modest number of stress terms (O(N)), as the docs state."""
    p = square_params()
    model = PlateModel(p.with_(n_modes=20))
    assert model.membrane.n_terms <= 12 * 20


@pytest.mark.parametrize("inplane", [0, 1])
def test_stress_matrices_are_exactly_symmetric_with_exact_zeros(inplane: int) -> None:
    """G_s is symmetric to the bit, and a pair of proportional modes (m_i n_j = m_j n_i) has
    exactly zero on the two cosine terms whose coefficient is -(alpha_i beta_j - alpha_j
    beta_i)^2 / 2, not a rounding residue (the native kernel relies on both)."""
    p = PlateParams(inplane=inplane)
    modes = ((1, 1), (2, 2), (3, 3), (2, 1), (4, 2))
    g = membrane_for(p, modes)._g
    assert all(np.array_equal(gs, gs.T) for gs in g)
    for i, j in [(0, 1), (0, 2), (1, 2), (3, 4)]:  # proportional pairs
        assert np.count_nonzero(g[:, i, j]) == 2
    assert np.count_nonzero(g[:, 0, 3]) == 4  # (1,1) and (2,1): all four terms
    # at most four stress terms on any pair of modes, diagonal included (uniform stresses)
    many = membrane_for(p, tuple((m, n) for m in range(1, 7) for n in range(1, 7)))._g
    assert np.count_nonzero(many, axis=0).max() == 4
