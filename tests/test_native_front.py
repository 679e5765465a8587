"""The FMUs' native per-step path: fmi2DoStep and the inputs' and outputs' get/set in C."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections import Counter
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cosim.fmi import FmuError, FmuInstance
from fmu_controller.native_laws import KERNEL as LAW_KERNEL
from fmu_plate.kernel_binding import KERNEL as PLATE_KERNEL
from fmu_runtime.slave import GlueSlave

from helpers.slaves import patch_slaves

pytestmark = pytest.mark.skipif(not (PLATE_KERNEL.available() and LAW_KERNEL.available()),
                                reason="native kernels not built")

HERE = Path(__file__).parent

# A closed loop by hand with changing step sizes (each change is discretized in Python), the
# numbers printed as JSON; run by the tests with and without the kernel.
CLOSED_LOOP = """
import json, sys
import numpy as np
from cosim.fmi import FmuError, FmuInstance

fmu_dir, laws, steps = sys.argv[1], sys.argv[2].split(","), int(sys.argv[3])
sizes = (1e-4, 1e-4, 1e-4, 5e-5, 2e-4)
results = {}
for law in laws:
  with FmuInstance(fmu_dir + "/Plate.fmu", "plate") as plate, \\
        FmuInstance(fmu_dir + "/" + law + ".fmu", "ctrl") as ctrl:
      plate.initialize(parameters={"pulse_F": 25.0, "pulse_T": 0.004})
      ctrl.initialize(parameters={"v_max": 150.0} if law != "ControllerPPF" else {})
      sens = [plate.vr(f"v_sens[{k}]") for k in (1, 2)]
      ctrl_in = [ctrl.vr(f"v_sens[{k}]") for k in (1, 2)]
      ctrl_out = [ctrl.vr(n) for n in ("v_act[1]", "v_act[2]", "q_hat[1]", "qd_hat[1]")]
      plate_in = [plate.vr(f"v_act[{k}]") for k in (1, 2)]
      q = [plate.vr(n) for n in ("q[1]", "q[2]", "qd[1]", "qd[2]", "w_probe")]
      rows, t = [], 0.0
      for k in range(steps):
          h = sizes[k % len(sizes)] if k > steps // 2 else 1e-4
          ctrl.set_reals(ctrl_in, plate.get_reals(sens))
          ctrl.do_step(t, h)
          out = ctrl.get_reals(ctrl_out)
          plate.set_reals(plate_in, out[:2])
          plate.do_step(t, h)
          rows.append(plate.get_reals(q) + out)
          t += h
  results[law] = rows
print(json.dumps(results))
"""


LAWS = ["ControllerVVEC", "ControllerFBL", "ControllerBSC", "ControllerDVF", "ControllerPPF",
        "ControllerDOB", "ControllerCPPF", "ControllerResonant", "ControllerLQG"]  # (FxLMS: numpy)


def closed_loops(fmu_dir: Path, steps: int, **env: str) -> dict[str, np.ndarray]:
    result = subprocess.run([sys.executable, "-c", CLOSED_LOOP, str(fmu_dir), ",".join(LAWS),
                             str(steps)],
                            capture_output=True, text=True, timeout=300,
                            env={**os.environ, **env})
    assert result.returncode == 0, result.stderr[-3000:]
    return {law: np.array(rows) for law, rows in json.loads(result.stdout).items()}


@pytest.mark.slow
def test_native_fmus_match_the_numpy_fmus(fmu_dir: Path) -> None:
    """Every law, the plate, step-size changes: the kernels inside the FMUs against the FMUs
    running the numpy reference."""
    native_runs = closed_loops(fmu_dir, 200)
    reference_runs = closed_loops(fmu_dir, 200, SMARTPLATE_KERNEL="numpy")
    for law in LAWS:
        check_close(law, native_runs[law], reference_runs[law])


def check_close(law: str, native: np.ndarray, reference: np.ndarray) -> None:
    # columns: q[1], q[2], qd[1], qd[2], w_probe, v_act[1], v_act[2], q_hat[1], qd_hat[1];
    # each compared to the largest value of its kind (mode 2 is hardly excited)
    for columns in ([0, 1], [2, 3], [4], [5, 6], [7], [8]):
        scale = np.abs(reference[:, columns]).max()
        assert scale > 0
        assert np.all(np.abs(native[:, columns] - reference[:, columns]) <= 1e-12 * scale), \
            (law, columns)


def test_steps_inputs_and_outputs_do_not_enter_python(fmu_dir: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    calls: Counter[str] = Counter()

    def counting(name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
        def wrap(method: Callable[..., Any]) -> Callable[..., Any]:
            def counted(self: GlueSlave, *args: Any) -> Any:
                calls[f"{type(self).__name__}.{name}"] += 1
                return method(self, *args)
            return counted
        return wrap

    with FmuInstance(fmu_dir / "Plate.fmu", "plate") as plate, \
            FmuInstance(fmu_dir / "ControllerVVEC.fmu", "ctrl") as ctrl:
        for name in ("do_step", "get_real", "set_real"):
            patch_slaves(monkeypatch, name, counting(name))
        plate.initialize()
        ctrl.initialize()
        sens = [plate.vr(f"v_sens[{k}]") for k in (1, 2)]
        ctrl_in = [ctrl.vr(f"v_sens[{k}]") for k in (1, 2)]
        ctrl_out = [ctrl.vr(f"v_act[{k}]") for k in (1, 2)]
        plate_in = [plate.vr(f"v_act[{k}]") for k in (1, 2)]
        calls.clear()
        for k in range(50):
            ctrl.set_reals(ctrl_in, plate.get_reals(sens))
            ctrl.do_step(k * 1e-4, 1e-4)
            plate.set_reals(plate_in, ctrl.get_reals(ctrl_out))
            plate.do_step(k * 1e-4, 1e-4)
        # Only the controller's first step (it discretizes for the step size) runs in Python.
        assert calls == Counter({"ControllerVVEC.do_step": 1}), calls
        # A parameter still goes through Python, which sees the current outputs.
        w_probe = plate.get("w_probe")[0]
        assert calls["Plate.get_real"] == 0
        plate.set(probe_x=0.1)
        assert plate.get("w_probe")[0] != w_probe


def test_step_sizes_that_differ_by_rounding_stay_native(fmu_dir: Path,
                                                        monkeypatch: pytest.MonkeyPatch) -> None:
    """A master counting time in integer nanoseconds (libcosim) passes step sizes that differ
    in the last bits; only a real change of the step size goes back to Python."""
    steps: Counter[float] = Counter()

    def wrap(do_step: Callable[..., Any]) -> Callable[..., Any]:
        def counted(self: GlueSlave, t: float, h: float) -> bool:
            steps[h] += 1
            return do_step(self, t, h)
        return counted

    with FmuInstance(fmu_dir / "ControllerVVEC.fmu", "ctrl") as ctrl:
        patch_slaves(monkeypatch, "do_step", wrap)
        ctrl.initialize()
        t = 0.0
        for k in range(30):
            h = (k * 100_000 + 100_000) * 1e-9 - k * 100_000 * 1e-9  # 1e-4 s give or take
            h = h if k < 20 else 2e-4
            ctrl.do_step(t, h)
            t += h
    assert sum(steps.values()) == 2 and 2e-4 in steps, steps


def test_a_native_step_that_diverges_is_discarded(fmu_dir: Path,
                                                  monkeypatch: pytest.MonkeyPatch) -> None:
    steps: Counter[str] = Counter()

    def wrap(do_step: Callable[..., Any]) -> Callable[..., Any]:
        def counted(self: GlueSlave, t: float, h: float) -> bool:
            steps[type(self).__name__] += 1
            return do_step(self, t, h)
        return counted

    with FmuInstance(fmu_dir / "ControllerVVEC.fmu", "ctrl") as ctrl:
        patch_slaves(monkeypatch, "do_step", wrap)
        ctrl.initialize()
        ctrl.set(**{"v_sens[1]": 0.1, "v_sens[2]": -0.1})
        ctrl.do_step(0.0, 1e-4)  # in Python: discretizes
        saved = ctrl.get_state()
        ctrl.set(**{"v_sens[1]": 1e308, "v_sens[2]": -1e308})  # finite, but overflows the law
        with pytest.raises(FmuError) as failure:
            ctrl.do_step(1e-4, 1e-4)
        assert failure.value.discard and "non-finite voltages" in str(failure.value)
        assert steps == Counter({"ControllerVVEC": 1})  # the discarded step was native
        with pytest.raises(FmuError, match="not allowed"):
            ctrl.do_step(1e-4, 1e-4)  # step failed: only a restore (or reset) goes on
        ctrl.set_state(saved)
        ctrl.set(**{"v_sens[1]": 0.1, "v_sens[2]": -0.1})
        ctrl.do_step(1e-4, 1e-4)
        assert all(np.isfinite(ctrl.get("v_act[1]", "v_act[2]")))
