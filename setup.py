"""Builds the optional native step kernels; all other metadata is in pyproject.toml.

Each model's kernel is a plain C shared library beside its Python, loaded with ctypes
(``fmu_plate.kernel_binding``, ``fmu_controller.native_laws``). They are optional: without a
C compiler the install succeeds and the numpy reference runs instead.
"""

import hashlib
from pathlib import Path

from setuptools import Extension, setup

HERE = Path(__file__).parent


def kernel(package: str, name: str, digest_macro: str, parts: tuple[str, ...] = ()) -> Extension:
    """``<package>/native/<name>.c`` (and its ``parts``) as ``<package>._<name>``, with its
    header's digest: the loader compares it with the header it ships, so a stale build is
    refused.
    """
    header = f"{package}/native/{name}.h"
    digest = hashlib.sha256((HERE / header).read_bytes()).hexdigest()[:16]
    return Extension(
        f"{package}._{name}",
        sources=[f"{package}/native/{source}.c" for source in (name, *parts)],
        depends=[header],
        define_macros=[(digest_macro, f'"{digest}"')],
        # No fused multiply-adds: the kernel rounds like the numpy reference on every CPU.
        extra_compile_args=["-O3", "-ffp-contract=off"],
        optional=True,
    )


setup(ext_modules=[kernel("fmu_plate", "plate_kernel", "SK_PLATE_HEADER_DIGEST"),
                   kernel("fmu_controller", "law_kernel", "SK_LAW_HEADER_DIGEST",
                          # each law family's part (law_kernel.h)
                          ("kernel_fat", "kernel_velocity", "kernel_ppf", "kernel_linear",
                           "kernel_fxlms"))])
