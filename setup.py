"""Builds the optional native step kernel; all other metadata is in pyproject.toml.

The kernel is a plain C shared library loaded with ctypes (``fmu_runtime.kernel``). It is
optional: without a C compiler the install succeeds and the numpy reference runs instead.
"""

import hashlib
from pathlib import Path

from setuptools import Extension, setup

HEADER = "fmu_runtime/native/step_kernel.h"
# The loader compares it with the header it ships, so a stale build is refused (step_kernel.h).
HEADER_DIGEST = hashlib.sha256((Path(__file__).parent / HEADER).read_bytes()).hexdigest()[:16]

setup(ext_modules=[Extension(
    "fmu_runtime._step_kernel",
    sources=["fmu_runtime/native/step_kernel.c"],
    depends=[HEADER],
    define_macros=[("SK_HEADER_DIGEST", f'"{HEADER_DIGEST}"')],
    # No fused multiply-adds: the kernel rounds like the numpy reference on every CPU.
    extra_compile_args=["-O3", "-ffp-contract=off"],
    optional=True,
)])
