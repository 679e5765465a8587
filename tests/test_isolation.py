"""Per-build isolation: every FMU runs the Python code it ships, under names unique to its
build, beside other builds and the installed sources in one process.

Two Plate builds that differ in physics (one doubles the point force) are loaded together
in both orders, after the installed fmu_plate was imported, each giving what it gives alone;
the master run on the modified build gives the modified result.
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.build import ROOT, plate_recipe
from cosim.master import CoSimulation
from cosim.system import structure_for
from fmu_runtime.packaging import build_fmu

STEPS, H = 20, 1e-3


@pytest.fixture(scope="module")
def doubled_pulse_plate(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A Plate build from a copy of fmu_plate whose point force (the built-in pulse, f_ext)
    acts twice as strongly: its modal load vector, which the numpy step and the native kernel
    both take from the Python model, is doubled."""
    tmp = tmp_path_factory.mktemp("doubled")
    source = tmp / "src" / "fmu_plate"
    shutil.copytree(ROOT / "fmu_plate", source, ignore=shutil.ignore_patterns("__pycache__"))
    model = source / "model.py"
    original = ("self.load_shape = self._to_modes(shapes_at(self.modes, p.a, p.b, p.load_x, "
                "p.load_y))")
    assert original in model.read_text()
    model.write_text(model.read_text().replace(original, original.replace(
        "= self._to_modes(", "= 2.0 * self._to_modes(")))
    recipe = plate_recipe(structure_for())
    recipe = dataclasses.replace(recipe, packages=[ROOT / "fmu_runtime", source])
    return build_fmu(recipe, tmp / "fmus")


def q1_runs(fmus: list[Path]) -> list[list[float]]:
    """q[1] over STEPS steps of each FMU, loaded one after the other in a new process."""
    result = subprocess.run([sys.executable, __file__, *map(str, fmus)], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.splitlines()[-1])


def test_two_builds_with_different_physics_coexist_in_both_orders(
        plate_fmu: Path, doubled_pulse_plate: Path) -> None:
    (alone,) = q1_runs([plate_fmu])
    (doubled_alone,) = q1_runs([doubled_pulse_plate])
    # The doubled pulse gives twice the response while the amplitude is small (the von Karman
    # stiffening then lowers it by a few per cent).
    assert doubled_alone[0] / alone[0] == pytest.approx(2.0, rel=1e-5)
    doubled = 2 * np.array(alone)
    assert np.allclose(doubled_alone, doubled, rtol=0, atol=0.05 * np.abs(doubled).max())
    assert q1_runs([plate_fmu, doubled_pulse_plate]) == [alone, doubled_alone]
    assert q1_runs([doubled_pulse_plate, plate_fmu]) == [doubled_alone, alone]


def test_the_master_runs_the_physics_the_fmu_ships(plate_fmu: Path,
                                                   doubled_pulse_plate: Path) -> None:
    (doubled_alone,) = q1_runs([doubled_pulse_plate])
    results = {}
    for fmu in (plate_fmu, doubled_pulse_plate):  # the installed fmu_plate is imported here
        sim = CoSimulation(fmu, None, [], leave_unconnected=["v_act", "f_ext"])
        results[fmu] = sim.run(STEPS * H, H, progress=False)["plate.q[1]"]
    assert np.array_equal(results[doubled_pulse_plate][1:], doubled_alone)  # [0]: t = 0
    assert not np.allclose(results[plate_fmu], results[doubled_pulse_plate])


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    import fmu_plate  # noqa: F401  (the installed sources come first, as in the master)
    from cosim.fmi import FmuInstance

    runs = []
    for path in sys.argv[1:]:
        inst = FmuInstance(path)
        inst.initialize()
        q1 = []
        for k in range(STEPS):
            inst.do_step(k * H, H)
            q1.append(inst.get("q[1]")[0])
        runs.append(q1)  # the instance stays alive while the next build is loaded
    print(json.dumps(runs))
