"""A plate FMU and a controller FMU coupled by hand (no master)."""

from __future__ import annotations

import numpy as np

from cosim.fmi import FmuInstance

STEP = 1e-4


def fmu_closed_loop(plate: FmuInstance, ctrl: FmuInstance, steps: int,
                    t0: float = 0.0) -> np.ndarray:
    """Gauss-Seidel by hand: controller reads v_sens(t), plate steps with its v_act."""
    sens = [plate.vr(f"v_sens[{k}]") for k in (1, 2)]
    ctrl_in = [ctrl.vr(f"v_sens[{k}]") for k in (1, 2)]
    ctrl_out = [ctrl.vr(f"v_act[{k}]") for k in (1, 2)]
    plate_in = [plate.vr(f"v_act[{k}]") for k in (1, 2)]
    q = [plate.vr(n) for n in ("q[1]", "q[2]", "qd[1]", "qd[2]")]
    out = []
    for k in range(steps):
        t = t0 + k * STEP
        ctrl.set_reals(ctrl_in, plate.get_reals(sens))
        ctrl.do_step(t, STEP)
        v = ctrl.get_reals(ctrl_out)
        plate.set_reals(plate_in, v)
        plate.do_step(t, STEP)
        out.append(plate.get_reals(q) + v)
    return np.array(out)
