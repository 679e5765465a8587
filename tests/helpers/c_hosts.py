"""The plain C hosts of tests/c_host, compiled for Linux or, with MinGW-w64, for Windows."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

from fmu_runtime.packaging import fmi_headers, win64_compiler

SOURCES = Path(__file__).resolve().parent.parent / "c_host"


def compile_c_host(name: str, folder: Path, windows: bool = False) -> Path:
    """tests/c_host/<name>.c built into ``folder`` (skips the test without a C compiler)."""
    compiler = win64_compiler() if windows else (shutil.which("cc") or shutil.which("gcc"))
    if compiler is None:
        pytest.skip("no C compiler" + (" for Windows (MinGW-w64)" if windows else ""))
    exe = folder / (f"{name}.exe" if windows else name)
    flags = ["-D__USE_MINGW_ANSI_STDIO=1"] if windows else []
    libs = [] if windows else ["-ldl"]
    subprocess.run([compiler, "-O2", *flags, f"-I{fmi_headers()}", str(SOURCES / f"{name}.c"),
                    "-o", str(exe), *libs], check=True)
    return exe
