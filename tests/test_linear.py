"""Linear part against closed forms: Navier frequencies and the Navier static series."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_plate import PlateModel, PlateParams
from fmu_plate.modes import lowest_modes

from helpers.plates import square_params


def test_papers_frequencies(paper_plate: PlateModel) -> None:
    assert paper_plate.modes == ((1, 1), (2, 1))
    f = paper_plate.omega / (2 * math.pi)
    assert f[0] == pytest.approx(106.6, abs=0.05)
    assert f[1] == pytest.approx(245.4, abs=0.05)


def test_frequencies_equal_navier_closed_form() -> None:
    p = PlateParams(a=0.7, b=0.3, h=2e-3, E=70e9, rho=2700, nu=0.33, n_modes=12)
    model = PlateModel(p)
    D = 70e9 * 2e-3**3 / (12 * (1 - 0.33**2))
    for (m, n), omega in zip(model.modes, model.omega, strict=True):
        navier = math.pi**2 * ((m / 0.7) ** 2 + (n / 0.3) ** 2) * math.sqrt(D / (2700 * 2e-3))
        assert omega == pytest.approx(navier, rel=1e-13)
    assert np.all(np.diff(model.omega) >= 0), "modes come in ascending frequency"


def test_lowest_modes_are_the_lowest() -> None:
    a, b = 0.4, 0.35
    chosen = lowest_modes(10, a, b)
    key = [(m / a) ** 2 + (n / b) ** 2 for m, n in chosen]
    others = [(m / a) ** 2 + (n / b) ** 2 for m in range(1, 30) for n in range(1, 30)
              if (m, n) not in chosen]
    assert max(key) <= min(others)


def test_modal_mass_stiffness_damping(paper_plate: PlateModel) -> None:
    p = paper_plate.params
    m_modal = p.rho * p.h * p.a * p.b / 4
    assert np.allclose(np.diag(paper_plate.M), m_modal)
    assert np.allclose(np.diag(paper_plate.K), m_modal * paper_plate.omega**2)
    assert np.allclose(np.diag(paper_plate.C), 2 * 0.005 * paper_plate.omega * m_modal)


def navier_point_load_deflection(p: PlateParams, x: float, y: float, terms: int) -> float:
    """Navier double series for a point force P at (load_x, load_y), m, n = 1..terms."""
    m = np.arange(1, terms + 1)[:, None]
    n = np.arange(1, terms + 1)[None, :]
    sx, sy = np.sin(m * np.pi * p.load_x / p.a), np.sin(n * np.pi * p.load_y / p.b)
    num = sx * sy * np.sin(m * np.pi * x / p.a) * np.sin(n * np.pi * y / p.b)
    return float(4 * p.pulse_F / (np.pi**4 * p.a * p.b * p.D)
                 * np.sum(num / ((m / p.a) ** 2 + (n / p.b) ** 2) ** 2))


def static_centre_deflection(p: PlateParams) -> float:
    model = PlateModel(p)
    q = model.modal_force(p.pulse_t0) / model.stiffness
    return model.probe(np.concatenate([q, 0 * q]))


def test_static_point_load_converges_to_navier_series() -> None:
    p = PlateParams(nonlinear=False)
    reference = navier_point_load_deflection(p, p.probe_x, p.probe_y, 2000)
    errors = [abs(static_centre_deflection(p.with_(n_modes=n)) / reference - 1)
              for n in (1, 4, 16, 64, 256)]
    # Modes with a node at the centre add nothing, so the error never grows and shrinks overall.
    assert all(e2 <= e1 for e1, e2 in zip(errors, errors[1:], strict=False)), errors
    assert errors[2] < errors[0] / 4 and errors[-1] < 2e-3, errors


def test_square_plate_matches_timoshenko_coefficient() -> None:
    # Timoshenko & Woinowsky-Krieger, Theory of Plates and Shells, 2nd ed., Table 23:
    # central point load on a simply supported square plate, w = 0.01160 P a^2 / D.
    p = square_params(nonlinear=False)
    reference = 0.01160 * p.pulse_F * p.a**2 / p.D
    assert navier_point_load_deflection(p, p.a / 2, p.b / 2, 2000) == pytest.approx(
        reference, rel=1e-3)
    assert static_centre_deflection(p.with_(n_modes=256)) == pytest.approx(reference, rel=3e-3)
