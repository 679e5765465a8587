"""Builds the optional native step kernel; all other metadata is in pyproject.toml.

The kernel is a plain C shared library loaded with ctypes (``fmu_runtime.kernel``). It is
optional: without a C compiler the install succeeds and the numpy reference runs instead.
"""

from setuptools import Extension, setup

setup(ext_modules=[Extension(
    "fmu_runtime._step_kernel",
    sources=["fmu_runtime/native/step_kernel.c"],
    depends=["fmu_runtime/native/step_kernel.h"],
    # No fused multiply-adds: the kernel rounds like the numpy reference on every CPU.
    extra_compile_args=["-O3", "-ffp-contract=off"],
    optional=True,
)])
