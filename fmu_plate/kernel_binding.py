"""The plate's native kernel (``native/plate_kernel.h``) as the Python side binds it.

Its structures and constants are read from the header (``fmu_runtime.kernel``), the one place
they are declared; ``fmu_plate.model.PlateModel`` fills ``sk_plate`` and the Plate FMU's native
path ``sk_plate_stepper``.
"""

from __future__ import annotations

import ctypes
from pathlib import Path

from fmu_runtime.kernel import ModelKernel, header_constants

HEADER = Path(__file__).resolve().parent / "native" / "plate_kernel.h"
KERNEL = ModelKernel(
    "plate_kernel", HEADER, "sk_plate", ("sk_plate", "sk_plate_stepper"),
    {"sk_plate_step": ([ctypes.c_void_p, ctypes.c_void_p, ctypes.c_double, ctypes.c_double,
                        ctypes.c_void_p, ctypes.c_double], ctypes.c_int)})
"""The plate's kernel; ``KERNEL.library()`` is None where the numpy reference runs."""
SOURCES = (HEADER.with_suffix(".c"), HEADER)
"""What the kernel is compiled from (into an FMU's binary, cosim.build)."""
PlateStruct = KERNEL.structs["sk_plate"]
StepperStruct = KERNEL.structs["sk_plate_stepper"]
NATIVE_STEP = "sk_plate_native_step"
"""The plate's step on an FMU's value buffer (ns_model_step, fmu_runtime's native_step.h)."""

_CONSTANTS = header_constants(HEADER)
STATUS_OK = _CONSTANTS["SK_OK"]
STATUS_TOO_MANY_SUBSTEPS = _CONSTANTS["SK_TOO_MANY_SUBSTEPS"]
PAIR_SLOTS = _CONSTANTS["SK_PAIR_SLOTS"]
"""Stress terms per pair of modes, at most (plate_kernel.h)."""
