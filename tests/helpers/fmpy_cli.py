"""fmpy's command line as the guide uses it, in a subprocess."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

FMPY = [sys.executable, "-c", "from fmpy.cli import main; main()"]


def assert_simulate_gives_the_pure_plate(plate_fmu: Path, folder: Path) -> None:
    """``fmpy simulate <plate> --stop-time 0.05 --output-interval 1e-3 --start-values pulse_F
    20`` (the guide's recipe): its last q[1] is the pure model's, stepped alike, to 1e-12."""
    from fmpy.util import read_csv

    from fmu_plate import PlateModel, PlateParams

    out = folder / "plate.csv"
    sim = subprocess.run([*FMPY, "simulate", str(plate_fmu), "--stop-time", "0.05",
                          "--output-interval", "1e-3", "--start-values", "pulse_F", "20",
                          "--output-file", str(out)], capture_output=True, text=True,
                         timeout=120)
    assert sim.returncode == 0, sim.stderr
    result = read_csv(out)
    model = PlateModel(PlateParams(pulse_F=20.0))
    x = model.initial_state()
    for k in range(50):
        x = model.step(x, k * 1e-3, 1e-3, np.zeros(2))
    # (FMI 2.0: the scalar q[1]; FMI 3.0: the array q, which fmpy reads as one column)
    last = result["q[1]"][-1] if "q[1]" in result.dtype.names else result["q"][-1][0]
    assert last == pytest.approx(x[0], rel=1e-12)
