"""The amplifier between the controller's commands and the patches: its exact step against an
independent ODE solution, its frequency response, its current and field limits, and its place
in a co-simulation.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cosim.actuation import AMPLIFIER, Amplifier
from cosim.cli import main as cli
from cosim.master import CoSimulation
from fmu_plate import PlateParams
from fmu_plate.piezo import patch_capacitance

CAPACITANCE = 100e-9  # F
PATCH_H = 0.25e-3  # m


def ode_mean_and_end(amplifier: Amplifier, v0: float, command: float, dt: float
                     ) -> tuple[float, float]:
    """The amplifier's ODE solved numerically over one held step: (mean, end)."""
    tau = 1 / (2 * math.pi * amplifier.bandwidth)
    slew = amplifier.current_limit / CAPACITANCE
    u = min(max(command, amplifier.field_min * PATCH_H), amplifier.field_max * PATCH_H)

    def rhs(_t: float, y: np.ndarray) -> list[float]:
        rate = (u - y[0]) / tau
        return [min(max(rate, -slew), slew), y[0]]

    sol = solve_ivp(rhs, (0, dt), [v0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12)
    return sol.y[1, -1] / dt, sol.y[0, -1]


@pytest.mark.parametrize("amplifier", [
    Amplifier(bandwidth=2e3),
    Amplifier(bandwidth=2e3, current_limit=0.02),
    Amplifier(bandwidth=500.0, current_limit=5e-3, field_max=1e6, field_min=-0.3e6),
])
def test_each_step_is_the_exact_solution_of_the_amplifiers_ode(amplifier: Amplifier) -> None:
    rng = np.random.default_rng(3)
    drive = amplifier.channel(1, CAPACITANCE, PATCH_H)
    dt = 1e-4
    for command in rng.uniform(-400, 400, 40):
        v0 = float(drive.v[0])
        mean, end = ode_mean_and_end(amplifier, v0, float(command), dt)
        got = drive(np.array([command]), dt)
        assert got[0] == pytest.approx(mean, abs=1e-8 * 400)
        assert drive.v[0] == pytest.approx(end, abs=1e-8 * 400)
        assert drive.current[0] <= amplifier.current_limit * (1 + 1e-12)


def test_the_small_signal_response_has_its_corner_at_the_bandwidth() -> None:
    bandwidth, dt = 1e3, 1e-6
    drive = Amplifier(bandwidth=bandwidth).channel(1, CAPACITANCE, PATCH_H)
    t = np.arange(0, 0.01, dt)
    command = np.sin(2 * np.pi * bandwidth * t)
    out = np.array([drive(np.array([c]), dt)[0] for c in command])
    late = t > 0.005  # steady state: five periods, 31 time constants
    gain = np.sqrt(2 * np.mean(out[late] ** 2))
    assert gain == pytest.approx(1 / math.sqrt(2), rel=1e-3)
    lag = np.angle(np.sum(out[late] * np.exp(-2j * np.pi * bandwidth * t[late])))
    assert lag == pytest.approx(-math.pi / 4 - math.pi / 2, abs=2e-3)  # -45 degrees on a sine


def test_the_current_limit_is_a_slew_rate_into_the_patch_capacitance() -> None:
    amplifier = Amplifier(bandwidth=1e5, current_limit=0.01)
    drive = amplifier.channel(1, CAPACITANCE, PATCH_H)
    dt = 1e-4
    drive(np.array([1000.0]), dt)
    assert drive.v[0] == pytest.approx(0.01 / CAPACITANCE * dt)  # 10 V in 0.1 ms
    assert drive.current[0] == pytest.approx(0.01)


def test_the_field_limits_are_asymmetric_and_scale_with_the_patch_thickness() -> None:
    drive = Amplifier(field_max=2e6, field_min=-0.35e6).channel(2, CAPACITANCE, PATCH_H)
    got = drive(np.array([1e4, -1e4]), 1e-4)
    assert got.tolist() == [pytest.approx(500.0), pytest.approx(-87.5)]
    assert drive(np.array([100.0, -50.0]), 1e-4).tolist() == [100.0, -50.0]


@pytest.mark.parametrize(("settings", "named"), [
    ({"bandwidth": 0.0}, "bandwidth"), ({"current_limit": -1.0}, "current_limit"),
    ({"field_max": math.nan}, "field_max"), ({"field_min": 0.1}, "field_min")])
def test_impossible_settings_name_the_setting(settings: dict, named: str) -> None:
    with pytest.raises(ValueError, match=named):
        Amplifier(**settings)


def test_an_amplifier_without_limits_is_not_in_the_loop() -> None:
    assert not Amplifier().active
    assert Amplifier(bandwidth=1e3).active and Amplifier(field_min=-1e5).active


def test_the_co_simulation_drives_the_patches_through_the_amplifier(fmu_dir: Path) -> None:
    """The plate gets the amplifier's output, recorded as amp.v_act[k]; a fast, unlimited one
    changes nothing, a field limit clips what DVF asks for."""
    plate, ctrl = fmu_dir / "Plate.fmu", fmu_dir / "ControllerDVF.fmu"
    ideal = CoSimulation(plate, ctrl, leave_unconnected=["f_ext"]).run(0.05, 1e-4)
    fast = CoSimulation(plate, ctrl, leave_unconnected=["f_ext"],
                        amplifier=Amplifier(bandwidth=1e9)).run(0.05, 1e-4)
    scale = np.abs(ideal["plate.q[1]"]).max()
    assert np.abs(fast["plate.q[1]"] - ideal["plate.q[1]"]).max() < 1e-6 * scale
    assert fast.metadata["amplifier_bandwidth_Hz"] == 1e9
    clipped = CoSimulation(plate, ctrl, leave_unconnected=["f_ext"],
                           amplifier=Amplifier(field_max=0.4e6, field_min=-0.2e6)).run(0.05, 1e-4)
    patch = clipped[f"{AMPLIFIER}.v_act[1]"][:-1]
    assert patch.max() == pytest.approx(100.0) and patch.min() == pytest.approx(-50.0)
    assert np.abs(clipped["ctrl.v_act[1]"]).max() > 100.0  # the command was larger
    # the metrics' voltages are what the patches got; the command's peak is kept beside them
    from cosim.results import run_metrics
    from cosim.scenarios import SCENARIOS

    metrics = run_metrics(clipped, None, SCENARIOS["paper"])
    assert metrics["peak_voltage_V"] == pytest.approx(np.abs(patch).max(), rel=1e-12)
    assert metrics["peak_command_V"] == pytest.approx(
        np.abs(clipped.matrix("ctrl", "v_act")).max(), rel=1e-12)
    assert metrics["peak_command_V"] > metrics["peak_voltage_V"]
    assert "peak_command_V" not in run_metrics(ideal, None, SCENARIOS["paper"])
    # the capacitance the current limit meets is the plate's own
    limited = CoSimulation(plate, ctrl, leave_unconnected=["f_ext"],
                           amplifier=Amplifier(bandwidth=2e3, current_limit=1e-3)).run(0.02, 1e-4)
    current = limited[f"{AMPLIFIER}.i[1]"]
    assert current.max() == pytest.approx(1e-3)
    slew = np.abs(np.diff(limited[f"{AMPLIFIER}.v_act[1]"][:-1])).max() / 1e-4
    assert slew <= 1e-3 / patch_capacitance(PlateParams()) * (1 + 1e-9)


def test_cosim_run_takes_the_amplifier_options_and_export_refuses_them(
        fmu_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert cli(["run", "--controller", "dvf", "--fmus", str(fmu_dir), "--out", str(out),
                "--stop-time", "0.05", "--quiet", "--amp-bandwidth", "2000",
                "--amp-field=-0.35e6:2e6"]) == 0
    header = (out / "dvf.csv").read_text().splitlines()[0]
    assert "amp.v_act[1]" in header and "amp.i[1]" in header
    assert cli(["run", "--controller", "dvf", "--fmus", str(fmu_dir), "--out", str(out),
                "--quiet", "--amp-field", "1e6"]) == 2
    assert "--amp-field '1e6': give MIN:MAX" in capsys.readouterr().err
    assert cli(["export", "--controller", "dvf", "--fmus", str(fmu_dir), "--out",
                str(tmp_path / "ssp"), "--quiet", "--amp-bandwidth", "2000"]) == 2
    assert "cannot express the amplifier" in capsys.readouterr().err
