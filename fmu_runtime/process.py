"""What an FMU does once to the process it is loaded into, before its model is built."""

from __future__ import annotations

import sys
from pathlib import Path

from . import kernel

_prepared: list[bool] = []


def front_binary(resources: str | None, model_identifier: str) -> Path:
    """The FMU's native binary (front and kernels) for this platform."""
    base = Path(resources).parent if resources is not None else Path()
    if sys.platform == "win32":
        return base / "binaries" / "win64" / f"{model_identifier}.dll"
    return base / "binaries" / "linux64" / f"{model_identifier}.so"


def prepare_fmu_process(resources: str | None, model_identifier: str) -> None:
    """numpy's BLAS single-threaded; the step kernel from the FMU's own binary.

    Multi-threaded masters (libcosim) step several FMUs in parallel threads; a multi-threaded
    BLAS inside each would oversubscribe the cores (and the per-step products are tiny).
    """
    if resources is not None:
        kernel.prefer_library(front_binary(resources, model_identifier))
    if not _prepared:
        from threadpoolctl import threadpool_limits

        threadpool_limits(limits=1, user_api="blas")
        _prepared.append(True)
