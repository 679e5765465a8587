"""One FMI 2.0 FMU's library, loaded once and driven through its raw C functions (fmpy's
bindings) with a silent logger: what instances cost can be counted with nothing growing on the
Python side."""

from __future__ import annotations

import pathlib
from ctypes import byref
from typing import Any

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
from fmpy.logging import addLoggerProxy


class RawFmi2:
    def __init__(self, fmu: str) -> None:
        md = read_model_description(fmu)
        unzipped = extract(fmu)
        self.guid = md.guid.encode()
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped,
                               modelIdentifier=md.coSimulation.modelIdentifier)
        self.callbacks = fmi2CallbackFunctions()
        self.callbacks.logger = fmi2CallbackLoggerTYPE(lambda *args: None)
        addLoggerProxy(byref(self.callbacks))
        self.location = pathlib.Path(unzipped, "resources").as_uri().encode()

    def instantiate(self) -> Any:
        """A Co-Simulation instance (its fmi2Component)."""
        component = self.slave.fmi2Instantiate(b"instance", 1, self.guid, self.location,
                                               byref(self.callbacks), 0, 0)
        assert component, "instantiation failed"
        return component


def resident_bytes() -> int:
    """This process's resident memory."""
    return int(pathlib.Path("/proc/self/statm").read_text().split()[1]) * 4096
