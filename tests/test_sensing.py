"""Measurement delay and sensor noise between the plate's v_sens and the controller's inputs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from cosim.master import CoSimulation
from cosim.sensing import SensorPath
from fmu_controller.laws import make_controller
from fmu_plate import PlateModel, PlateParams

STEP = 1e-4
SETTINGS = ["plate.q0[1]=0.001", "plate.pulse_F=0"]


def test_sensor_path_delays_whole_steps_and_adds_seeded_noise() -> None:
    delayed = SensorPath(delay_steps=3).channel(2)
    inputs = [np.array([k, -k], dtype=float) for k in range(1, 9)]
    got = [delayed(v) for v in inputs]
    # The first true value is held until the delay has passed, then values arrive 3 steps late.
    assert [g[0] for g in got] == [1, 1, 1, 1, 2, 3, 4, 5]
    assert [g[1] for g in got] == [-1, -1, -1, -1, -2, -3, -4, -5]

    def noise(seed: int) -> np.ndarray:
        channel = SensorPath(noise_rms=0.02, seed=seed).channel(2)
        return np.array([channel(np.zeros(2)) for _ in range(20000)])

    first = noise(7)
    assert np.array_equal(first, noise(7))
    assert not np.allclose(first, noise(8))
    assert np.sqrt(np.mean(first**2)) == pytest.approx(0.02, rel=0.02)
    assert abs(first.mean()) < 0.02 * 4 / np.sqrt(first.size)
    assert abs(np.corrcoef(first[:, 0], first[:, 1])[0, 1]) < 0.05  # independent channels


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"noise_rms": -1.0}, "sensor noise must be a finite RMS voltage >= 0 V"),
    ({"noise_rms": float("nan")}, "sensor noise must be a finite RMS voltage >= 0 V"),
    ({"delay_steps": -2}, "measurement delay must be a whole number of communication steps"),
    ({"delay_steps": 1.5}, "measurement delay must be a whole number of communication steps"),
])
def test_sensor_path_refuses_bad_values(kwargs: dict, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        SensorPath(**kwargs)


def _independent_loop(n_steps: int, measure) -> tuple[np.ndarray, np.ndarray]:  # noqa: ANN001
    """The pure plate and DVF law, stepped by hand with ``measure`` in the sensor path."""
    plate = PlateModel(PlateParams(q0=(0.001, 0.0), pulse_F=0.0))
    law = make_controller("dvf", PlateParams())
    x = plate.initial_state()
    q, v_act = [x[:2].copy()], [np.zeros(2)]
    for k in range(n_steps):
        command = law.step(k * STEP, STEP, measure(k, plate.sensor_voltages(x)))
        x = plate.step(x, k * STEP, STEP, command, 0.0)
        q.append(x[:2].copy())
        v_act.append(command.copy())
    return np.array(q), np.array(v_act)


def test_the_master_feeds_the_controller_through_the_sensor_path(fmu_dir: Path) -> None:
    n = 200

    def run(sensor: SensorPath | None):  # noqa: ANN202
        return CoSimulation(fmu_dir / "Plate.fmu", fmu_dir / "ControllerDVF.fmu", SETTINGS,
                            leave_unconnected=["f_ext"], sensor=sensor).run(n * STEP, STEP)

    def check(results, q, v_act) -> None:  # noqa: ANN001
        for i in range(2):
            scale = np.abs(q[:, i]).max()
            assert np.abs(results[f"plate.q[{i + 1}]"] - q[:, i]).max() <= 1e-10 * scale
            scale = np.abs(v_act[:, i]).max()
            assert np.abs(results[f"ctrl.v_act[{i + 1}]"] - v_act[:, i]).max() <= 1e-10 * scale

    direct = run(None)
    check(direct, *_independent_loop(n, lambda _k, v: v))  # the hand loop is the master's loop
    assert "ctrl.v_sens[1]" not in direct.columns

    history: list[np.ndarray] = []

    def late(k: int, v: np.ndarray) -> np.ndarray:
        history.append(v)
        return history[max(0, k - 4)]

    delayed = run(SensorPath(delay_steps=4))
    check(delayed, *_independent_loop(n, late))
    assert not np.allclose(delayed["plate.q[1]"], direct["plate.q[1]"])
    assert delayed.metadata["sensor_delay_steps"] == 4

    noisy = run(SensorPath(noise_rms=0.05, seed=3))
    measured = np.column_stack([noisy["ctrl.v_sens[1]"], noisy["ctrl.v_sens[2]"]])
    true = np.column_stack([noisy["plate.v_sens[1]"], noisy["plate.v_sens[2]"]])
    error = measured - true
    assert np.sqrt(np.mean(error**2)) == pytest.approx(0.05, rel=0.15)
    # The recorded inputs are what the controller read: replaying them reproduces the run.
    check(noisy, *_independent_loop(n, lambda k, _v: measured[k]))
    assert np.array_equal(run(SensorPath(noise_rms=0.05, seed=3))["plate.q[1]"],
                          noisy["plate.q[1]"])
    assert not np.allclose(run(SensorPath(noise_rms=0.05, seed=4))["plate.q[1]"],
                           noisy["plate.q[1]"])
