"""A plate FMU that does nothing: the Plate's variables, an empty step (FMI-overhead floor)."""

from fmu_plate.plate_fmu import Plate
from fmu_runtime.slave import guard_module_dict

guard_module_dict(globals())


class NullPlate(Plate):
    """Same variables and glue as Plate; building and stepping do no physics."""

    def build(self) -> None:
        pass

    def step(self, t: float, h: float) -> str | None:
        return None
