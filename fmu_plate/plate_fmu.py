"""The Plate FMU script (model identifier ``Plate``): FMI 2.0 Co-Simulation glue of the plate.

Only declares variables, validates parameters and calls ``fmu_plate.PlateModel``; the FMI
plumbing is ``fmu_runtime.slave``, the parameters (names, units, bounds, tunable or not) are
``PlateParams``' declarations. The number of modes and patches is structural: ``build_fmus.py``
stores it in ``plate_structure.json`` in the FMU's resources, and the variable list follows it.
"""

from __future__ import annotations

import weakref
from collections.abc import Sequence
from typing import Any

import numpy as np

from fmu_plate.kernel_binding import KERNEL, NATIVE_STEP, StepperStruct
from fmu_plate.model import BLOW_UP_W_OVER_H, PlateModel, PlateStepError
from fmu_plate.params import PlateParams
from fmu_runtime.kernel import Bound
from fmu_runtime.native_io import NativeIO
from fmu_runtime.parameters import declared, values_to_fields
from fmu_runtime.slave import GlueSlave, guard_module_dict
from fmu_runtime.variables import VarSpec, indexed, mode_constants

guard_module_dict(globals())

STRUCTURE_FILE = "plate_structure.json"

def plate_variables(modes: Sequence[tuple[int, int]], n_patches: int,
                    defaults: PlateParams) -> list[VarSpec]:
    """The Plate FMU's variables for the mode set and P patches, starts from ``defaults``: the
    inputs and outputs, then every declared parameter of ``PlateParams``.
    """
    specs: list[VarSpec] = []
    for k, name in enumerate(indexed("v_act", n_patches)):
        specs.append(VarSpec(name, "Real", "input", "continuous", 0.0,
                             f"voltage on actuator {k + 1}", "V"))
    specs.append(VarSpec("f_ext", "Real", "input", "continuous", 0.0,
                         "external point force at (load_x, load_y), positive along +w", "N"))
    for k, name in enumerate(indexed("v_sens", n_patches)):
        specs.append(VarSpec(name, "Real", "output", "continuous", 0.0,
                             f"open-circuit voltage of sensor {k + 1}", "V"))
    for i, (m, n) in enumerate(modes):
        specs.append(VarSpec(f"q[{i + 1}]", "Real", "output", "continuous", 0.0,
                             f"modal amplitude of mode ({m},{n})", "m"))
    for i, (m, n) in enumerate(modes):
        specs.append(VarSpec(f"qd[{i + 1}]", "Real", "output", "continuous", 0.0,
                             f"modal velocity of mode ({m},{n})", "m/s"))
    specs.append(VarSpec("w_probe", "Real", "output", "continuous", 0.0,
                         "deflection at (probe_x, probe_y)", "m"))
    for p in declared(PlateParams):
        specs += p.variables(getattr(defaults, p.name), modes, n_patches)
    return specs + mode_constants(modes)


def params_from_values(values: dict[str, Any], modes: Sequence[tuple[int, int]],
                       n_patches: int) -> PlateParams:
    """PlateParams from the FMU's value table (raises ParameterError naming a bad parameter)."""
    return PlateParams(modes=tuple(modes),
                       **values_to_fields(PlateParams, values, modes, n_patches))


class Plate(GlueSlave):
    """Von Karman smart plate with collocated piezo sensor/actuator pairs."""

    structure_file = STRUCTURE_FILE

    description = ("Nonlinear (von Karman) simply supported smart plate with collocated piezo "
                   "patch pairs, Galerkin modal model (Al-Shuka et al., FME Transactions 2022)")

    def declare(self) -> list[VarSpec]:
        structure = self.structure
        defaults = PlateParams(modes=structure.modes, patch_x=structure.patch_x,
                               patch_y=structure.patch_y)
        self.model: PlateModel | None = None
        self.x = np.zeros(2 * len(self.modes))
        return plate_variables(self.modes, self.n_patches, defaults)

    def validate_values(self, name: str, values: dict[str, Any]) -> None:
        params_from_values(values, self.modes, self.n_patches)

    def build(self) -> None:
        params = params_from_values(self.values, self.modes, self.n_patches)
        self.model = PlateModel(params)
        self.x = self.model.initial_state()
        n = len(self.modes)
        limit = BLOW_UP_W_OVER_H * params.h
        self._blow_up_weights = np.concatenate([np.full(n, 1.0 / limit**2), np.full(n, 1e-300)])
        self._publish()

    def retune(self, name: str) -> None:
        assert self.model is not None
        self.model.retune(params_from_values(self.values, self.modes, self.n_patches))
        self._publish()  # w_probe follows a moved probe at once

    def step(self, t: float, h: float) -> str | None:
        model = self.model
        assert model is not None
        v_act = np.array(self.array("v_act", self.n_patches))
        try:
            with np.errstate(all="ignore"):  # the model reports a blow-up, not numpy warnings
                x = model.step(self.x, t, h, v_act, self.values["f_ext"])
        except PlateStepError as exc:  # its message starts with the time
            return f"{exc}; the step was discarded and the state kept at t = {t:g} s"
        except FloatingPointError as exc:
            return f"{exc} at t = {t:g} s; the step was discarded"
        self.x = x
        self._publish()
        return None

    def _publish(self) -> None:
        model = self.model
        assert model is not None
        # The rows of outputs_matrix are [v_sens..., q..., qd..., w_probe], the declared order.
        self.publish((model.outputs_matrix @ self.x).tolist())

    def native_io(self) -> NativeIO | None:
        """fmi2DoStep in the front: the kernel steps self.x in place, as ``step`` would."""
        model = self.model
        if model is None or not model.native:
            return None
        trial = np.zeros(2 * model.n_modes)
        me = weakref.proxy(self)  # the plan must not keep the slave alive
        stepper = Bound(StepperStruct())  # (kept alive by the plan's on_push)
        stepper.struct.plate = model.native_address
        stepper.struct.n_outputs = len(self.output_names)
        stepper.struct.blow_up_thicknesses = BLOW_UP_W_OVER_H

        def point_at_arrays(plan: Any, bound: Any) -> None:
            # (re)point at what the Python side may have replaced: state, retuned outputs
            assert me.model is not None
            stepper.set_array("x", me.x)
            stepper.set_array("trial", trial)
            stepper.set_array("outputs_matrix", me.model.outputs_matrix)
            stepper.set_array("blow_up_weights", me._blow_up_weights)

        # inputs [v_act..., f_ext] and outputs as declared: the kernel's io layout
        return self.native_plan(KERNEL.address(NATIVE_STEP), stepper.address,
                                on_push=point_at_arrays)

    def model_state(self) -> dict[str, Any]:
        return {"x": [float(v) for v in self.x]}

    def load_model_state(self, state: dict[str, Any]) -> None:
        x = np.array(state["x"], dtype=float)  # a new array: the front is re-pointed
        if x.shape != self.x.shape or not np.all(np.isfinite(x)):
            raise ValueError(f"the saved modal state must be {self.x.size} finite numbers")
        self.x = x
        self._publish()

