"""The standalone Plate FMU's win64 DLL, run: a plain C host cross-compiled with MinGW-w64
loads it under Debian's wine (64-bit) and runs the paper's plate; the result is the Linux
binary's to 1e-12.

Skipped without MinGW-w64 or wine (``.ci/run`` installs both where they are absent).
"""

from __future__ import annotations

import os
import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.fmi import model_description
from fmu_runtime.packaging import fmi_headers, win64_compiler

HERE = Path(__file__).resolve().parent


def wine_launcher() -> str | None:
    """Debian's 64-bit wine loader (package wine64), or None."""
    for candidate in (shutil.which("wine64"), "/usr/lib/wine/wine64", shutil.which("wine")):
        if candidate and os.access(candidate, os.X_OK):
            return candidate
    return None


pytestmark = pytest.mark.skipif(
    win64_compiler() is None or wine_launcher() is None,
    reason="needs MinGW-w64 (gcc-mingw-w64-x86-64) and wine (wine64), which .ci/run installs")


@pytest.fixture(scope="module")
def windows_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    compiler = win64_compiler()
    assert compiler is not None
    exe = tmp_path_factory.mktemp("win_host") / "fmi2_host.exe"
    subprocess.run([compiler, "-O2", "-D__USE_MINGW_ANSI_STDIO=1", f"-I{fmi_headers()}",
                    str(HERE / "c_host" / "fmi2_host.c"), "-o", str(exe)], check=True)
    return exe


def host_table(command: list[str], env: dict[str, str] | None = None) -> np.ndarray:
    result = subprocess.run(command, capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 0, result.stderr[-2000:]
    return np.loadtxt(result.stdout.splitlines())


@pytest.mark.parametrize("parameters", [
    {},  # the paper's plate: 10 N for 1 s at the centre
    {"pulse_F": 400.0, "load_x": 0.13, "load_y": 0.11, "h": 2e-3, "zeta[2]": 0.02},
], ids=["paper", "off-centre"])  # (the host sets Reals only)
def test_the_win64_dll_runs_under_wine_as_the_linux_one(standalone_dir: Path, c_host: Path,
                                                        windows_host: Path, tmp_path: Path,
                                                        parameters: dict) -> None:
    fmu = standalone_dir / "Plate.fmu"
    unzipped = tmp_path / "Plate"
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(unzipped)
    assert (unzipped / "binaries/win64/Plate.dll").exists()
    md = model_description(fmu)
    refs = {v.name: v.valueReference for v in md.modelVariables}
    outputs = ",".join(str(refs[n]) for n in ("v_sens[1]", "v_sens[2]", "q[1]", "q[2]",
                                              "w_probe"))
    settings = [f"{refs[name]}={value!r}" for name, value in parameters.items()]
    arguments = [str(unzipped), "Plate", md.guid, "1e-4", "1500", outputs, *settings]
    linux = host_table([str(c_host), *arguments])
    wine = wine_launcher()
    assert wine is not None
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "WINEDEBUG": "-all",
           "WINEPREFIX": str(tmp_path / "wineprefix")}
    windows = host_table([wine, str(windows_host), *arguments], env)
    assert windows.shape == linux.shape
    amplitude = np.abs(linux[:, 3:5]).max()  # the modal amplitudes share one scale
    scale = np.abs(linux).max(axis=0)
    scale[3:5] = amplitude
    assert np.abs(linux[:, 3]).max() > 1e-6  # the plate moved
    assert (np.abs(windows - linux) / scale).max() <= 1e-12
