"""Checks that close gaps found by injecting bugs: anti-windup where adaptation acts, and the
observer's error poles where they were designed."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fmu_controller import make_controller
from fmu_controller.estimator import ModalEstimator
from fmu_plate import PlateModel, PlateParams

STEP = 1e-4


@pytest.mark.parametrize("law", ["vvec", "fbl", "bsc"])
def test_adaptation_freezes_while_saturated_where_it_is_active(law: str) -> None:
    """Q_eta = 1e5 (the weights move by up to 1e-2 N per step): every step that clips keeps the
    weights exactly, every step that does not clip moves them."""
    params = PlateParams()
    plate = PlateModel(params)
    controller = make_controller(law, params, Q_eta=1e5, v_max=150.0)
    x = plate.initial_state()
    moved_while_clipped, moved_while_free, n_clipped, n_free = 0.0, [], 0, 0
    for k in range(5000):
        before = (controller.w_eta.copy(), controller.w_m.copy())
        v = controller.step(k * STEP, STEP, plate.sensor_voltages(x))
        change = max(np.abs(controller.w_eta - before[0]).max(),
                     np.abs(controller.w_m - before[1]).max())
        if controller.last.saturated:
            n_clipped += 1
            moved_while_clipped = max(moved_while_clipped, change)
        else:
            n_free += 1
            moved_while_free.append(change)
        x = plate.step(x, k * STEP, STEP, v)
    assert n_clipped > 100 and n_free > 100, (n_clipped, n_free)
    assert moved_while_clipped == 0.0
    assert np.median(moved_while_free) > 0.0
    assert controller.weight_norm() > 1e-3, "the adaptation acts in this test"


def error_transition(estimator: ModalEstimator, mode: int, n_modes: int) -> np.ndarray:
    """The 3 x 3 map of the prediction error of one mode over one step, measured through the
    estimator's public interface: zero measurement and input, one unit error state at a time."""
    columns = []
    for j in range(3):
        predicted = np.zeros((n_modes, 3))
        predicted[mode, j] = 1.0
        estimator.load_state({"predicted": predicted.tolist(), "started": True})
        estimator.correct(np.zeros(estimator.filter.shape[1]), STEP)
        estimator.predict(np.zeros(n_modes), np.zeros(estimator.filter.shape[1]))
        columns.append(np.array(estimator.state()["predicted"])[mode])
    return np.array(columns).T


@pytest.mark.parametrize("bandwidth_hz, damping", [(1000.0, 0.7), (400.0, 0.9)])
def test_observer_error_poles_are_where_they_were_designed(bandwidth_hz: float,
                                                           damping: float) -> None:
    """The error poles are exp(h w {-zeta +- j sqrt(1 - zeta^2), -1}) (|z| = 0.64 and 0.53 at
    the defaults), for every mode."""
    model = PlateModel(PlateParams(nonlinear=False))
    w = 2 * math.pi * bandwidth_hz
    estimator = ModalEstimator(model.sensor, model.modes, model.omega, model.zeta, model.mass,
                               w, damping)
    root = math.sqrt(1 - damping**2)
    designed = np.sort_complex(np.exp(STEP * w * np.array([complex(-damping, root),
                                                          complex(-damping, -root), -1.0])))
    for mode in range(model.n_modes):
        poles = np.sort_complex(np.linalg.eigvals(error_transition(estimator, mode,
                                                                   model.n_modes)))
        assert np.allclose(poles, designed, atol=1e-9), (mode, poles, designed)
    if (bandwidth_hz, damping) == (1000.0, 0.7):
        assert np.allclose(sorted(np.abs(designed)), [0.533, 0.644, 0.644], atol=1e-3)
