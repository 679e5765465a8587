"""The controller FMU script: FMI 2.0 glue shared by every registered control law.

The build writes, per law, a three-line FMU script that subclasses ``ControllerSlave`` with
``law_class`` set to the law (``cosim.build.controller_script``), so a law needs no script of
its own.

A controller FMU has inputs ``v_sens[k]`` and outputs ``v_act[k]`` (the voltages to hold over the
step just taken: with the master's Gauss-Seidel ordering, controller first, they are computed from
v_sens(t) and applied by the plate over [t, t + h]), plus its estimates ``q_hat[i]`` and
``qd_hat[i]`` (a voltage at +-v_max shows saturation). Parameters: the law's gains and the
nominal plate it was designed for, under the plate FMU's parameter names (so a master can set
both from one value).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np

from fmu_plate.params import PlateParams
from fmu_runtime.errors import ParameterError
from fmu_runtime.native_io import NativeIO
from fmu_runtime.parameters import declared, values_to_fields
from fmu_runtime.slave import GlueSlave
from fmu_runtime.variables import VarSpec, mode_constants

from .laws import ModalController
from .native_laws import KERNEL, NATIVE_STEP

STRUCTURE_FILE = "controller_structure.json"

# The nominal-plate parameters a controller needs (modal filter, actuator map, observer model),
# declared as the plate declares them (names, units, bounds), so a master can set both FMUs from
# one value; fixed in a controller (they are its design model).
NOMINAL_PLATE = ("a", "b", "h", "E", "rho", "nu", "patch_a", "patch_b", "patch_h", "E_p", "nu_p",
                 "rho_p", "d31", "eps33", "patch_x", "patch_y", "patch_model", "zeta")


def controller_variables(law: type[ModalController], modes: Sequence[tuple[int, int]],
                         n_patches: int, plate: PlateParams) -> list[VarSpec]:
    """The variables of the controller FMU for the law class ``law``: the signals, then the
    law's declared gains and the declared nominal-plate parameters.
    """
    n = len(modes)
    specs = [VarSpec(f"v_sens[{k + 1}]", "Real", "input", "continuous", 0.0,
                     f"sensor voltage of patch {k + 1}", "V") for k in range(n_patches)]
    specs += [VarSpec(f"v_act[{k + 1}]", "Real", "output", "continuous", 0.0,
                      f"actuator voltage of patch {k + 1}, held over the step", "V")
              for k in range(n_patches)]
    specs += [VarSpec(f"q_hat[{i + 1}]", "Real", "output", "continuous", 0.0,
                      f"estimated modal amplitude of mode {modes[i]}", "m") for i in range(n)]
    specs += [VarSpec(f"qd_hat[{i + 1}]", "Real", "output", "continuous", 0.0,
                      f"estimated modal velocity of mode {modes[i]}", "m/s") for i in range(n)]
    gains = law.gains_type()
    for p in declared(gains):
        specs += p.variables(getattr(gains, p.name), modes, n_patches)
    for p in declared(PlateParams):
        if p.name in NOMINAL_PLATE:
            specs += p.variables(getattr(plate, p.name), modes, n_patches, prefix="nominal ",
                                 suffix=" (design model)", tunable=False)
    return specs + mode_constants(modes)


def nominal_plate(values: dict[str, Any], modes: Sequence[tuple[int, int]],
                  n_patches: int) -> PlateParams:
    """The controller's nominal (linear) plate from its value table."""
    return PlateParams(modes=tuple(modes), nonlinear=False,
                       **values_to_fields(PlateParams, values, modes, n_patches, NOMINAL_PLATE))


def law_gains(law: type[ModalController], values: dict[str, Any]) -> Any:
    """The validated gains of ``law`` from a value table."""
    gains = law.gains_type(**values_to_fields(law.gains_type, values, (), 0))
    gains.validate()
    return gains


def controller_from_values(law: type[ModalController], values: dict[str, Any],
                           modes: Sequence[tuple[int, int]], n_patches: int) -> ModalController:
    """The pure controller an FMU with this value table runs."""
    return law(nominal_plate(values, modes, n_patches), law_gains(law, values))


class ControllerSlave(GlueSlave):
    """Base of the controller FMUs; a subclass sets ``law_class``."""

    law_class: ClassVar[type[ModalController]]
    # A sampled-data law holds its voltages over the step: beyond a second (hundreds of periods
    # of the modes it controls) its discretized estimator and filters mean nothing.
    max_step_size = 1.0
    structure_file = STRUCTURE_FILE

    def declare(self) -> list[VarSpec]:
        self.description = (f"Smart-plate vibration controller: {self.law_class.title}; modal "
                            "estimator from the collocated sensors (Al-Shuka et al., FME "
                            "Transactions 2022)")
        structure = self.structure
        plate = PlateParams(modes=structure.modes, patch_x=structure.patch_x,
                            patch_y=structure.patch_y)
        self.controller: ModalController | None = None
        self.gain_fields = {p.name for p in declared(self.law_class.gains_type)}
        return controller_variables(self.law_class, self.modes, self.n_patches, plate)

    def validate_values(self, name: str, values: dict[str, Any]) -> None:
        if name in self.gain_fields:
            law_gains(self.law_class, values)
        else:
            nominal_plate(values, self.modes, self.n_patches)

    def build(self) -> None:
        self.controller = controller_from_values(self.law_class, self.values, self.modes,
                                                 self.n_patches)
        self._publish()

    def step(self, t: float, h: float) -> str | None:
        controller = self.controller
        assert controller is not None
        v_sens = np.array(self.array("v_sens", self.n_patches))
        try:
            v_act = controller.step(t, h, v_sens)
        except ParameterError as exc:
            # A design the step size decides (a low-pass above its Nyquist frequency, Riccati
            # equations without a stabilising solution) failed before the step changed any
            # state: the host may retry with another step size, as with the standalone FMUs.
            return str(exc)
        last = controller.last
        if not all(math.isfinite(float(x @ x)) for x in (v_act, last.q_hat, last.qd_hat)):
            return (f"the control law produced non-finite voltages or estimates at t = {t:g} s "
                    f"with a step of {h:g} s (adaptive weights diverged?); the step was "
                    "discarded")
        self._publish()
        return None

    def _publish(self) -> None:
        controller = self.controller
        assert controller is not None
        last = controller.last
        # [v_act..., q_hat..., qd_hat...], the declared order
        if not last.v.size:  # before the first step
            self.publish([0.0] * len(self.output_names))
        else:
            self.publish(np.concatenate([last.v, last.q_hat, last.qd_hat]).tolist())

    def native_io(self) -> NativeIO | None:
        """fmi2DoStep in the front for a law with a kernel (``native_laws``)."""
        law = self.controller.kernel if self.controller is not None else None
        if law is None:
            return None

        def sync_state(plan: Any, bound: Any) -> None:
            # the first step and every change of step size run in Python (discretization)
            plan.prepared_step = law.prepared_step()

        # inputs [v_sens...] and outputs as declared: the kernel's io layout
        return self.native_plan(KERNEL.address(NATIVE_STEP), law.bound.address,
                                on_pull=law.pull, on_push=sync_state, prepared_step=-1.0)

    def model_state(self) -> dict[str, Any]:
        assert self.controller is not None
        last = self.controller.last
        return {"controller": self.controller.state(),
                "last": {"q_hat": last.q_hat.tolist(), "qd_hat": last.qd_hat.tolist(),
                         "u": last.u.tolist(), "v": last.v.tolist(),
                         "saturated": last.saturated}}

    def load_model_state(self, state: dict[str, Any]) -> None:
        assert self.controller is not None
        n, p = len(self.modes), self.n_patches
        last = state["last"]
        # Before the first step every record is empty; after it, one entry per mode or patch.
        vectors = {name: _record(last, name, size)
                   for name, size in (("q_hat", n), ("qd_hat", n), ("u", n), ("v", p))}
        if "last_v" in state["controller"]:
            _record(state["controller"], "last_v", p)
        if not isinstance(last.get("saturated"), bool):
            raise ValueError("its 'saturated' flag is not a Boolean")
        self.controller.load_state(state["controller"])
        for name, values in vectors.items():
            setattr(self.controller.last, name, values)
        self.controller.last.saturated = last["saturated"]
        self._publish()


def _record(table: dict[str, Any], name: str, size: int) -> np.ndarray:
    """``table[name]`` of a saved state as a vector of ``size`` numbers (or none yet)."""
    values = np.array(table.get(name), dtype=float)
    if values.ndim != 1 or values.size not in (0, size):
        raise ValueError(f"its '{name}' has {values.size} entries, not {size}")
    return values
