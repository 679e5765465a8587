"""The slave base's shared glue: the build structure it reads and the input and output order it
derives from the declared variables, which the native per-step path serves.

The FMUs here are built for 2 modes and 3 patches, so that a mix-up of modes and patches (or of
the order of v_sens, q, qd, w_probe and of v_act, q_hat, qd_hat) changes the numbers.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cosim.build import build_all
from cosim.fmi import FmuInstance
from cosim.system import structure_for
from fmu_controller import make_controller, run_closed_loop
from fmu_plate import PlateModel
from fmu_plate.kernel_binding import KERNEL as PLATE_KERNEL
from fmu_runtime.slave import BuildStructure

from helpers.slaves import patch_slaves

MODES, PATCHES = 2, 3
STEP = 1e-4
RTOL = 1e-12


@pytest.fixture(scope="module")
def three_patch_fmus(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("three_patches")
    build_all(out, modes=MODES, n_patches=PATCHES, laws=["dob"], log=lambda _m: None)
    return out


def test_the_structure_is_decoded_and_checked() -> None:
    structure = structure_for(MODES, PATCHES)
    decoded = BuildStructure.from_json(json.loads(json.dumps(structure.as_json)))
    assert decoded == BuildStructure(structure.modes, structure.patch_x, structure.patch_y)
    assert decoded.n_patches == PATCHES
    broken = dict(structure.as_json, n_patches=2)
    with pytest.raises(ValueError, match="declares 2 patches but gives 3 x and 3 y centres"):
        BuildStructure.from_json(broken, "plate_structure.json")
    with pytest.raises(ValueError, match="plate_structure.json is not a structure"):
        BuildStructure.from_json({"modes": [[1, 1]]}, "plate_structure.json")
    with pytest.raises(ValueError, match="is not a structure"):
        BuildStructure.from_json(dict(structure.as_json, modes=[[1, 1, 1]]))


def test_inputs_and_outputs_follow_the_declared_variables(three_patch_fmus: Path,
                                                          tmp_path: Path) -> None:
    """The names the slaves read and publish, from their own resources."""
    found = {}
    for identifier in ("Plate", "ControllerDOB"):
        target = tmp_path / identifier
        with zipfile.ZipFile(three_patch_fmus / f"{identifier}.fmu") as archive:
            archive.extractall(target)
        resources = target / "resources"
        module = (resources / "slavemodule.txt").read_text().strip()
        script = (f"import sys, json; sys.path.insert(0, {str(resources)!r}); import {module} "
                  f"as m; s = m.{identifier}(instance_name='x', resources={str(resources)!r}); "
                  "print(json.dumps([s.modes, s.n_patches, s.input_names, s.output_names]))")
        result = subprocess.run([sys.executable, "-c", script], capture_output=True,
                                text=True, timeout=120)
        assert result.returncode == 0, result.stderr[-2000:]
        found[identifier] = json.loads(result.stdout.splitlines()[-1])
    patches = [f"[{k}]" for k in range(1, PATCHES + 1)]
    modes = [f"[{i}]" for i in range(1, MODES + 1)]
    assert found["Plate"] == [[[1, 1], [2, 1]], PATCHES, [f"v_act{k}" for k in patches]
                              + ["f_ext"], [f"v_sens{k}" for k in patches]
                              + [f"q{i}" for i in modes] + [f"qd{i}" for i in modes]
                              + ["w_probe"]]
    assert found["ControllerDOB"] == [[[1, 1], [2, 1]], PATCHES, [f"v_sens{k}" for k in patches],
                                      [f"v_act{k}" for k in patches]
                                      + [f"q_hat{i}" for i in modes]
                                      + [f"qd_hat{i}" for i in modes]]


@pytest.mark.skipif(not PLATE_KERNEL.available(), reason="native kernel not built")
def test_every_output_is_served_natively_under_its_own_name(
        three_patch_fmus: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Plate and DOB stepped through their fronts (native path) equal the numpy models, each
    output compared by name with the quantity it names."""
    python_steps: Counter[str] = Counter()

    def wrap(do_step: Callable[..., Any]) -> Callable[..., Any]:
        def counted(self: Any, t: float, h: float) -> bool:
            python_steps[type(self).__name__] += 1
            return do_step(self, t, h)
        return counted

    steps = 300
    start = {"q0[1]": 1e-4, "q0[2]": -5e-5, "qd0[2]": 0.02, "pulse_F": 4.0}
    with FmuInstance(three_patch_fmus / "Plate.fmu", "plate") as plate, \
            FmuInstance(three_patch_fmus / "ControllerDOB.fmu", "ctrl") as ctrl:
        patch_slaves(monkeypatch, "do_step", wrap)
        plate.initialize(parameters=start)
        ctrl.initialize(parameters={"dob_share": 0.6})
        plate_out = [n for n, v in plate.variables.items() if v.causality == "output"
                     and v.type == "Real"]
        ctrl_out = [n for n, v in ctrl.variables.items() if v.causality == "output"
                    and v.type == "Real"]
        sens = [plate.vr(f"v_sens[{k}]") for k in range(1, PATCHES + 1)]
        ctrl_in = [ctrl.vr(f"v_sens[{k}]") for k in range(1, PATCHES + 1)]
        ctrl_act = [ctrl.vr(f"v_act[{k}]") for k in range(1, PATCHES + 1)]
        plate_act = [plate.vr(f"v_act[{k}]") for k in range(1, PATCHES + 1)]
        rows: dict[str, list[float]] = {name: [] for name in [*plate_out, *ctrl_out]}
        for k in range(steps):
            ctrl.set_reals(ctrl_in, plate.get_reals(sens))
            ctrl.do_step(k * STEP, STEP)
            plate.set_reals(plate_act, ctrl.get_reals(ctrl_act))
            plate.do_step(k * STEP, STEP)
            for inst, names in ((plate, plate_out), (ctrl, ctrl_out)):
                for name, value in zip(names, inst.get_reals([inst.vr(n) for n in names]),
                                       strict=True):
                    rows[name].append(value)
    # The controller discretizes in its first step (Python); every other step is native.
    assert python_steps == Counter({"ControllerDOB": 1}), python_steps

    params = structure_for(MODES, PATCHES).params().with_(
        q0=(1e-4, -5e-5), qd0=(0.0, 0.02), pulse_F=4.0)
    law = make_controller("dob", structure_for(MODES, PATCHES).params(), dob_share=0.6)
    law.kernel = None  # the numpy reference
    pure_plate = PlateModel(params)
    loop = run_closed_loop(pure_plate, law, steps * STEP, STEP)
    expected = {"w_probe": loop.q[1:] @ pure_plate.probe_shape}
    for base, data in (("v_sens", loop.v_sens[1:]), ("q", loop.q[1:]), ("qd", loop.qd[1:]),
                       ("v_act", loop.command[:-1]), ("q_hat", loop.q_hat[:-1]),
                       ("qd_hat", loop.qd_hat[:-1])):
        expected |= {f"{base}[{j + 1}]": data[:, j] for j in range(data.shape[1])}
    assert set(expected) == set(rows)
    for name, want in expected.items():
        got = np.array(rows[name])
        # each to the largest value of its kind (the ring-down is not symmetric here)
        kind = name.split("[")[0]
        scale = max(np.abs(expected[n]).max() for n in expected if n.split("[")[0] == kind)
        assert scale > 0 and np.abs(got - want).max() <= RTOL * scale, name


@pytest.mark.parametrize("damage, message", [
    ("count", f"plate_structure.json declares {PATCHES + 1} patches but gives {PATCHES} x and "
              f"{PATCHES} y centres"),
    ("truncated", "plate_structure.json cannot be read ("),
    ("missing", "plate_structure.json cannot be read ([Errno 2]"),
])
def test_a_broken_structure_file_is_refused_at_instantiation(
        three_patch_fmus: Path, tmp_path: Path, damage: str, message: str) -> None:
    """fmi2Instantiate returns NULL with a message naming the file (in a subprocess, so that a
    crash would fail this test, not the suite)."""
    target = tmp_path / "Plate"
    with zipfile.ZipFile(three_patch_fmus / "Plate.fmu") as archive:
        archive.extractall(target)
    structure_file = target / "resources" / "plate_structure.json"
    text = structure_file.read_text()
    if damage == "count":
        structure = json.loads(text)
        structure["n_patches"] = PATCHES + 1
        structure_file.write_text(json.dumps(structure))
    elif damage == "truncated":
        structure_file.write_text(text[:len(text) // 2])
    else:
        structure_file.unlink()
    script = f"""
from fmpy import read_model_description
from fmpy.fmi2 import FMU2Slave
md = read_model_description({str(target / "modelDescription.xml")!r})
slave = FMU2Slave(guid=md.guid, unzipDirectory={str(target)!r}, modelIdentifier="Plate")
try:
    slave.instantiate(loggingOn=True)
except Exception as exc:
    print("refused:", exc)
else:
    print("instantiated")
"""
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.strip().splitlines()[-1].startswith("refused:"), result.stdout
    assert message in result.stdout + result.stderr, result.stdout + result.stderr
