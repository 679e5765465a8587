"""Piezo actuator and sensor matrices: closed forms, reciprocity and documented signs."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import dblquad, quad

from fmu_plate import PlateModel, PlateParams
from fmu_plate.piezo import (
    moment_per_volt,
    patch_capacitance,
    patch_curvature_integrals,
    static_sensor_gain,
)


def test_curvature_integrals_by_quadrature_and_by_the_boundary() -> None:
    p = PlateParams(patch_x=(0.07, 0.26), patch_y=(0.11, 0.2))
    modes = ((1, 1), (2, 1), (1, 2), (3, 2))
    mu = patch_curvature_integrals(p, modes)
    for i, (m, n) in enumerate(modes):
        al, be = m * math.pi / p.a, n * math.pi / p.b
        for k in range(2):
            x1, x2 = p.patch_x[k] - p.patch_a / 2, p.patch_x[k] + p.patch_a / 2
            y1, y2 = p.patch_y[k] - p.patch_b / 2, p.patch_y[k] + p.patch_b / 2

            def minus_laplacian(y: float, x: float, al: float = al, be: float = be) -> float:
                return (al**2 + be**2) * math.sin(al * x) * math.sin(be * y)

            area, _ = dblquad(minus_laplacian, x1, x2, y1, y2, epsabs=1e-14, epsrel=1e-12)
            assert mu[i, k] == pytest.approx(area, rel=1e-9)

            # Divergence theorem: int lap(psi) dA = flux of grad(psi) through the patch edges.
            assert mu[i, k] == pytest.approx(-gradient_flux(al, be, x1, x2, y1, y2), rel=1e-9)


def gradient_flux(al: float, be: float, x1: float, x2: float, y1: float, y2: float) -> float:
    """Outward flux of grad(sin(al x) sin(be y)) through the rectangle's edges."""
    east_west = quad(lambda y: al * (math.cos(al * x2) - math.cos(al * x1)) * math.sin(be * y),
                     y1, y2)[0]
    north_south = quad(lambda x: be * math.sin(al * x) * (math.cos(be * y2) - math.cos(be * y1)),
                       x1, x2)[0]
    return east_west + north_south


def test_collocated_matrices_are_reciprocal(paper_plate: PlateModel) -> None:
    capacitance = patch_capacitance(paper_plate.params)
    assert np.allclose(paper_plate.sensor, -paper_plate.actuator.T / capacitance, rtol=1e-14)
    p = paper_plate.params
    assert capacitance == pytest.approx(p.eps33 * p.patch_a * p.patch_b / p.patch_h)


def test_laminate_moment_per_volt() -> None:
    p = PlateParams()
    # lambda = E_p d31 (h + h_p) / (2 (1 - nu_p)) for the default PZT-5A-like patch on 3 mm steel.
    assert moment_per_volt(p) == pytest.approx(63e9 * -171e-12 * 3.25e-3 / 1.4, rel=1e-14)
    assert moment_per_volt(p) < 0


def test_signs_as_documented(paper_plate: PlateModel) -> None:
    """With d31 < 0 a positive voltage on patch 1 pushes mode (1,1) down; sensors read +q."""
    force = paper_plate.actuator @ np.array([1.0, 0.0])
    assert force[0] < 0
    q_static = force / paper_plate.stiffness
    assert paper_plate.deflection(q_static, *[paper_plate.params.patch_x[0], 0.175]) < 0
    # Upward bulge of mode (1,1): both symmetric sensors read the same positive voltage.
    v = paper_plate.sensor_voltages(np.array([1e-4, 0.0, 0.0, 0.0]))
    assert v[0] > 0 and v[0] == pytest.approx(v[1], rel=1e-12)
    # Mode (2,1) is antisymmetric about x = a/2: the two patches see opposite signs.
    v2 = paper_plate.sensor_voltages(np.array([0.0, 1e-4, 0.0, 0.0]))
    assert v2[0] == pytest.approx(-v2[1], rel=1e-12)
    # Reversing d31 reverses both.
    flipped = PlateModel(PlateParams(d31=171e-12))
    assert np.allclose(flipped.actuator, -paper_plate.actuator)
    assert np.allclose(flipped.sensor, -paper_plate.sensor)


def test_sensor_voltage_magnitude(paper_plate: PlateModel) -> None:
    """Open-circuit voltage from charge e31 * strain * area over the patch capacitance."""
    p = paper_plate.params
    q = 1e-4
    e31 = p.E_p * p.d31 / (1 - p.nu_p)
    z = (p.h + p.patch_h) / 2
    # strain sum at the bottom face = z lap(w); patch 1 integral of -lap(psi_11):
    mu = patch_curvature_integrals(p, paper_plate.modes)[0, 0]
    expected = e31 * z * (-mu * q) / patch_capacitance(p)
    assert paper_plate.sensor_voltages(np.array([q, 0, 0, 0]))[0] == pytest.approx(expected)


def test_the_static_sensor_gain_is_the_whole_plates() -> None:
    """The static patch-to-patch gain summed over 1600 modes: negative definite (reciprocal
    collocated pairs), rising with the modes summed, and 25 times what the 2 lowest modes
    give, the share CPPF's gain must not be set on."""
    params = PlateParams()
    model = PlateModel(params)
    two = model.sensor @ (model.actuator / model.stiffness[:, None])  # the 2 lowest modes
    whole = static_sensor_gain(params)
    assert np.allclose(whole, whole.T, rtol=1e-12)
    assert np.all(np.linalg.eigvalsh(whole) < 0)
    largest = float(np.linalg.eigvalsh(-whole).max())
    assert largest / float(np.linalg.eigvalsh(-two).max()) == pytest.approx(24.5, rel=0.01)
    assert float(np.linalg.eigvalsh(-static_sensor_gain(params, 400)).max()) < largest
