"""Laminate patches (``patch_model = 1``): the patches' mass and stiffness in the modal model,
checked against quadrature, closed forms for a plate covered whole, energy conservation and
the reciprocity of the collocated pairs.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_plate import PlateModel, PlateParams
from fmu_plate.params import PATCH_IDEAL, PATCH_LAMINATE
from fmu_plate.piezo import layer_bending_stiffness, patch_capacitance, patch_matrices


def gauss_patch_integral(p: PlateParams, k: int, integrand, points: int = 24) -> float:
    """int over patch k of integrand(x, y) by Gauss-Legendre quadrature (a second method)."""
    nodes, weights = np.polynomial.legendre.leggauss(points)
    hx, hy = p.patch_a / 2, p.patch_b / 2
    x = p.patch_x[k] + hx * nodes
    y = p.patch_y[k] + hy * nodes
    xx, yy = np.meshgrid(x, y, indexing="ij")
    return float(hx * hy * np.einsum("i,j,ij", weights, weights, integrand(xx, yy)))


def test_patch_matrices_equal_quadrature_of_the_mode_shapes() -> None:
    p = PlateParams(patch_x=(0.09, 0.27), patch_y=(0.12, 0.2), patch_a=0.06, patch_b=0.045,
                    nu_p=0.31, patch_model=PATCH_LAMINATE)
    modes = ((1, 1), (2, 1), (1, 2), (3, 2), (2, 3))
    dm, dk = patch_matrices(p, modes)
    d_layer, m_layer = layer_bending_stiffness(p), p.rho_p * p.patch_h
    nu = p.nu_p
    for i, (mi, ni) in enumerate(modes):
        ai, bi = mi * math.pi / p.a, ni * math.pi / p.b
        for j, (mj, nj) in enumerate(modes):
            aj, bj = mj * math.pi / p.a, nj * math.pi / p.b

            def mass(x, y, ai=ai, bi=bi, aj=aj, bj=bj):
                return np.sin(ai * x) * np.sin(bi * y) * np.sin(aj * x) * np.sin(bj * y)

            def energy(x, y, ai=ai, bi=bi, aj=aj, bj=bj):
                si, sj = np.sin(ai * x) * np.sin(bi * y), np.sin(aj * x) * np.sin(bj * y)
                ci, cj = np.cos(ai * x) * np.cos(bi * y), np.cos(aj * x) * np.cos(bj * y)
                xx_i, yy_i, xy_i = -ai**2 * si, -bi**2 * si, ai * bi * ci
                xx_j, yy_j, xy_j = -aj**2 * sj, -bj**2 * sj, aj * bj * cj
                return (xx_i * xx_j + yy_i * yy_j + nu * (xx_i * yy_j + yy_i * xx_j)
                        + 2 * (1 - nu) * xy_i * xy_j)

            expected_m = sum(2 * m_layer * gauss_patch_integral(p, k, mass) for k in range(2))
            expected_k = sum(2 * d_layer * gauss_patch_integral(p, k, energy) for k in range(2))
            assert dm[i, j] == pytest.approx(expected_m, rel=1e-10, abs=1e-14 * dm[0, 0])
            assert dk[i, j] == pytest.approx(expected_k, rel=1e-10, abs=1e-14 * dk[0, 0])
    # both are symmetric, positive definite Gram matrices
    assert np.allclose(dm, dm.T, rtol=1e-14) and np.allclose(dk, dk.T, rtol=1e-14)
    assert np.all(np.linalg.eigvalsh(dm) > 0) and np.all(np.linalg.eigvalsh(dk) > 0)


def test_the_layer_stiffness_is_that_of_a_layer_off_the_mid_plane() -> None:
    p = PlateParams()
    half, hp = p.h / 2, p.patch_h
    # parallel axes: own stiffness plus the layer's area times its offset squared
    own = p.E_p * hp**3 / (12 * (1 - p.nu_p**2))
    offset = p.E_p * hp * (half + hp / 2) ** 2 / (1 - p.nu_p**2)
    assert layer_bending_stiffness(p) == pytest.approx(own + offset, rel=1e-12)


def test_a_plate_covered_whole_has_the_navier_frequencies_of_the_laminate() -> None:
    """One patch pair over the whole plate: a uniform laminate, whose frequencies are the Navier
    closed form with D + 2 D_p and rho h + 2 rho_p h_p, whatever Poisson's ratio the layers have.
    """
    a, b = 0.4, 0.35
    p = PlateParams(a=a, b=b, n_modes=8, patch_x=(a / 2,), patch_y=(b / 2,), patch_a=a,
                    patch_b=b, patch_h=0.5e-3, nu_p=0.34, patch_model=PATCH_LAMINATE)
    model = PlateModel(p)
    stiffness = p.D + 2 * layer_bending_stiffness(p)
    mass = p.rho * p.h + 2 * p.rho_p * p.patch_h
    for i, (m, n) in enumerate(model.modes):
        navier = math.pi**2 * ((m / a) ** 2 + (n / b) ** 2) * math.sqrt(stiffness / mass)
        assert model.omega[i] == pytest.approx(navier, rel=1e-12)
    assert np.allclose(model.basis, np.diag(np.diag(model.basis)), atol=1e-12)
    # the static response to the actuator shrinks by exactly the stiffness ratio
    ideal = PlateModel(p.with_(patch_model=PATCH_IDEAL))
    static_laminate = model.actuator[:, 0] / model.stiffness * model.basis.diagonal()
    static_ideal = ideal.actuator[:, 0] / ideal.stiffness
    assert np.allclose(static_laminate, static_ideal * p.D / stiffness, rtol=1e-12)


def test_laminate_modes_are_mass_normalised_and_keep_the_collocated_reciprocity() -> None:
    p = PlateParams(n_modes=12, patch_a=0.1, patch_b=0.1, patch_model=PATCH_LAMINATE)
    model = PlateModel(p)
    ideal = PlateModel(p.with_(patch_model=PATCH_IDEAL))
    dm, dk = patch_matrices(p, model.modes)
    basis = model.basis
    assert np.allclose(basis.T @ (ideal.M + dm) @ basis, model.M, rtol=0,
                       atol=1e-12 * model.mass[0])
    assert np.allclose(basis.T @ (ideal.K + dk) @ basis, model.K, rtol=0,
                       atol=1e-10 * model.stiffness.max())
    assert np.allclose(model.sensor, -model.actuator.T / patch_capacitance(p), rtol=1e-12)
    # each mode keeps the label of its main sine mode, with a positive component there
    assert np.all(np.argmax(np.abs(basis), axis=0) == np.arange(12))
    assert np.all(np.diag(basis) > 0)
    # heavier than stiffer on (1,1) and (2,1): 100 mm patches lower them (4.4 % / 7.2 % mass)
    assert np.all(model.omega[:2] < ideal.omega[:2])


def test_the_frequency_shift_converges_with_the_modes_of_the_ritz_basis() -> None:
    shifts = []
    for n in (6, 24, 48):
        p = PlateParams(n_modes=n, patch_a=0.1, patch_b=0.1, patch_model=PATCH_LAMINATE)
        model = PlateModel(p, native=False)
        shifts.append(model.omega[:2] / PlateModel(p.with_(patch_model=PATCH_IDEAL),
                                                   native=False).omega[:2] - 1)
    shift_6, shift_24, shift_48 = (np.asarray(s) for s in shifts)
    assert np.all(shift_48 < 0)
    # a Ritz basis only lowers the frequencies as it grows, and the change has settled
    assert np.all(shift_48 <= shift_24 + 1e-12) and np.all(shift_24 <= shift_6 + 1e-12)
    assert np.all(np.abs(shift_48 - shift_24) < 0.1 * np.abs(shift_48))


def test_undamped_free_vibration_with_laminate_patches_conserves_energy() -> None:
    """The cubic force in the laminate basis is the gradient of the membrane energy there."""
    p = PlateParams(n_modes=4, zeta=0.0, pulse_F=0.0, q0=(3e-3, -2e-3, 1e-3, 0.0),
                    patch_a=0.1, patch_b=0.1, patch_model=PATCH_LAMINATE)
    model = PlateModel(p)
    x = model.initial_state()
    energy0 = model.total_energy(x)
    assert model.energies(x)["membrane"] > 0.2 * model.energies(x)["bending"]
    drift = 0.0
    for k in range(1500):
        x = model.step(x, k * 1e-4, 1e-4)
        drift = max(drift, abs(model.total_energy(x) / energy0 - 1))
    assert drift < 5e-4
