"""The cosim command line: run, compare, demo, validate, help."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from fmpy.util import read_csv

from cosim.cli import main as cli
from fmu_controller.registry import model_identifiers


def test_cli_run_writes_results_metrics_and_figures(fmu_dir: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    assert cli(["run", "--controller", "dvf", "--fmus", str(fmu_dir), "--out", str(out),
                "--stop-time", "1.2", "--set", "G_v=200", "--quiet"]) == 0
    table = capsys.readouterr().out
    assert "open-loop" in table and "dvf" in table and "atten. [dB]" in table
    for name in ("open-loop.csv", "dvf.csv", "metrics.json", "fig2_modal_amplitudes.png",
                 "fig3_sensor_voltages.png", "fig4_actuator_voltages.png"):
        assert (out / name).stat().st_size > 0, name
    data = read_csv(out / "dvf.csv")
    assert data.dtype.names[0] == "time [s]" and "plate.q[1] [m]" in data.dtype.names
    assert "ctrl.v_act[1] [V]" in data.dtype.names and len(data) == 12001
    record = json.loads((out / "metrics.json").read_text())
    assert "--set G_v=200" in record["command"]
    assert record["metrics"]["dvf"]["attenuation_dB"] < -10
    assert record["runs"]["dvf"]["parameters"][-1] == "G_v=200"


def test_cli_compare_scenario_and_failures(fmu_dir: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cmp"
    assert cli(["compare", "--controllers", "vvec,ppf", "--scenario", "sine", "--stop-time",
                "0.3", "--fmus", str(fmu_dir), "--out", str(out), "--quiet"]) == 0
    metrics = json.loads((out / "metrics.json").read_text())["metrics"]
    assert set(metrics) == {"open-loop", "vvec", "ppf"}
    assert all(m["attenuation_dB"] < -5 for k, m in metrics.items() if k != "open-loop")
    capsys.readouterr()
    assert cli(["run", "--controller", "vvec", "--fmus", str(fmu_dir), "--out", str(out),
                "--set", "nu=0.9", "--quiet"]) == 2
    assert "parameter 'nu' must be in (0, 0.5)" in capsys.readouterr().err
    assert cli(["run", "--controller", "dvf", "--fmus", str(fmu_dir), "--out", str(out),
                "--set", "plate.pulse_F=1e9", "--step", "1e-3", "--quiet"]) == 1
    assert (out / "failed_run.csv").exists()
    assert "failed at t = 0" in capsys.readouterr().err


def test_cli_validate(fmu_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """(Every command's --help is the documentation's command-line reference, tested in
    test_docs.)"""
    assert cli(["validate", "--fmus", str(fmu_dir)]) == 0
    assert capsys.readouterr().out.count(": ok") == 1 + len(model_identifiers())


def test_demo_writes_the_papers_figures(tmp_path: Path, fmu_dir: Path,
                                        capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["demo", "--fmus", str(fmu_dir), "--out", str(tmp_path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "vvec" in out and "kV peak" in out
    metrics = json.loads((tmp_path / "metrics.json").read_text())["metrics"]
    assert metrics["vvec"]["attenuation_dB"] < -12
    assert metrics["vvec"]["settling_time_s"] < metrics["open-loop"]["settling_time_s"] / 4
    assert math.isfinite(metrics["vvec"]["peak_voltage_V"])


def test_cli_parameters_lists_what_set_can_change(capsys: pytest.CaptureFixture[str]) -> None:
    """``cosim parameters`` lists every declared parameter with its range; a controller's
    nominal plate is fixed there, whatever the plate FMU allows."""
    from fmu_controller import CONTROLLERS
    from fmu_plate import PlateParams
    from fmu_runtime.parameters import declared

    assert cli(["parameters"]) == 0
    listing = capsys.readouterr().out
    for p in declared(PlateParams):
        assert f"\n  {p.name}" in listing and p.allowed() in listing, p.name
    assert "zeta[mode]: modal damping ratio of each mode; in [0, 1), tunable" in listing
    for name, law in CONTROLLERS.items():
        assert cli(["parameters", "--controller", name]) == 0
        listing = capsys.readouterr().out
        assert law.model_identifier in listing.splitlines()[0]
        for p in declared(law.gains_type):
            assert f"\n  {p.name}" in listing and p.allowed() in listing, (name, p.name)
        assert "tunable" not in listing  # a controller's parameters are all fixed
    assert cli(["parameters", "--controller", "lqr"]) == 2
    assert "unknown controller 'lqr'" in capsys.readouterr().err


def test_cli_sweep_defaults_to_every_registered_law() -> None:
    from cosim.cli import parser
    from fmu_controller import CONTROLLERS

    args = parser().parse_args(["sweep"])
    assert args.controllers.split(",") == list(CONTROLLERS)  # dob included, and any new law


def test_cli_run_with_sensor_noise_and_delay(fmu_dir: Path, tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    """--sensor-noise and --delay reach the controller's inputs (seeded: the same seed, the
    same run), the open loop has none, and export refuses them."""
    def run(out: Path, *extra: str) -> dict:
        assert cli(["run", "--controller", "dvf", "--fmus", str(fmu_dir), "--out", str(out),
                    "--stop-time", "0.05", "--quiet", *extra]) == 0
        return json.loads((out / "metrics.json").read_text())

    clean = run(tmp_path / "clean")
    noisy = run(tmp_path / "noisy", "--sensor-noise", "1e-2", "--delay", "2")
    again = run(tmp_path / "again", "--sensor-noise", "1e-2", "--delay", "2")
    assert noisy["runs"]["dvf"]["sensor_noise_V"] == 0.01
    assert noisy["runs"]["dvf"]["sensor_delay_steps"] == 2
    assert "sensor_noise_V" not in noisy["runs"]["open-loop"]
    assert noisy["metrics"]["dvf"]["rms_voltage_V"] != clean["metrics"]["dvf"]["rms_voltage_V"]
    assert noisy["metrics"]["dvf"] == again["metrics"]["dvf"]
    capsys.readouterr()
    assert cli(["export", "--controller", "dvf", "--fmus", str(fmu_dir), "--out",
                str(tmp_path / "export"), "--sensor-noise", "1e-3", "--quiet"]) == 2
    assert "cannot express the sensor path" in capsys.readouterr().err
    assert cli(["run", "--controller", "dvf", "--fmus", str(fmu_dir), "--out",
                str(tmp_path / "bad"), "--sensor-noise", "-1", "--quiet"]) == 2
    assert "sensor noise must be a finite RMS voltage >= 0 V" in capsys.readouterr().err


def test_smartplate_fmus_names_the_fmu_folder_of_every_command(tmp_path: Path) -> None:
    """SMARTPLATE_FMUS replaces the checkout's fmus/ as the default of --fmus (every command)
    and of cosim build's --out; --fmus still wins."""
    import os

    folder = tmp_path / "my fmus"
    script = ("from cosim.cli import parser\n"
              "p = parser()\n"
              "print(p.parse_args(['run', '--controller', 'dvf']).fmus)\n"
              "print(p.parse_args(['sweep']).fmus)\n"
              "print(p.parse_args(['validate']).fmus)\n"
              "print(p.parse_args(['build']).out)\n"
              "print(p.parse_args(['frf', '--fmus', 'elsewhere']).fmus)\n")
    env = {**os.environ, "SMARTPLATE_FMUS": str(folder)}
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                          env=env, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines() == [str(folder)] * 4 + ["elsewhere"]
