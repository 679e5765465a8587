"""A controller FMU that does nothing: ControllerVVEC's variables, an empty step."""

from fmu_controller.controller_fmu import ControllerSlave
from fmu_controller.laws import VvecController
from fmu_runtime.slave import guard_module_dict

guard_module_dict(globals())


class NullController(ControllerSlave):
    """Same variables and glue as ControllerVVEC; building and stepping do no control."""

    law_class = VvecController

    def build(self) -> None:
        pass

    def step(self, t: float, h: float) -> str | None:
        return None
