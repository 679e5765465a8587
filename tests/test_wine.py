"""The standalone FMUs' Windows DLLs, run: a plain C host cross-compiled with MinGW-w64 loads
the FMI 2.0 FMU's binaries/win64 DLL (and the FMI 3.0 FMU's binaries/x86_64-windows DLL) under
Debian's wine (64-bit) and runs the paper's plate, alone and under standalone laws; the result
is the Linux binary's, in the same host compiled for Linux, to 1e-12.

Skipped without MinGW-w64 or wine (``.ci/run`` installs both where they are absent).
"""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from fmu_runtime.packaging import win64_compiler

from helpers.c_hosts import (
    closed_loop_arguments,
    compile_c_host,
    host_arguments,
    wine_launcher,
)

pytestmark = [
    pytest.mark.skipif(
        win64_compiler() is None or wine_launcher() is None,
        reason="needs MinGW-w64 (gcc-mingw-w64-x86-64) and wine (wine64), which .ci/run installs"),
    # one xdist worker runs the standalone tests (--dist loadgroup): it builds the FMUs once
    pytest.mark.xdist_group("standalone"),
]


@pytest.fixture(scope="module")
def wine_prefix(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One wine prefix for the module (creating one takes seconds)."""
    return tmp_path_factory.mktemp("wine") / "prefix"


def host_table(command: list[str], env: dict[str, str] | None = None) -> np.ndarray:
    result = subprocess.run(command, capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 0, result.stderr[-2000:]
    return np.loadtxt(result.stdout.splitlines())


@pytest.mark.parametrize(("version", "parameters"), [
    # (FMI 2.0's plate DLL runs in the loop below, the paper's scenario)
    (3, {"pulse_F": 400.0, "load_x": 0.13, "load_y": 0.11, "h": 2e-3, "zeta[2]": 0.02}),
], ids=["fmi3-off-centre"])  # (the hosts set Reals only)
def test_the_windows_dll_runs_under_wine_as_the_linux_one(standalone_dir: Path,
                                                          tmp_path: Path, wine_prefix: Path,
                                                          parameters: dict,
                                                          version: int) -> None:
    fmu = standalone_dir / "Plate.fmu" if version == 2 else \
        standalone_dir.parent / "fmi3" / "Plate.fmu"
    unzipped = tmp_path / "Plate"
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(unzipped)
    windows_dir = "win64" if version == 2 else "x86_64-windows"
    assert (unzipped / f"binaries/{windows_dir}/Plate.dll").exists()
    md = read_model_description(str(fmu))
    # (the FMI 3.0 plate's per-patch and per-mode variables are arrays: read and set whole)
    outputs, settings, columns = host_arguments(
        md, ["v_sens[1]", "v_sens[2]", "q[1]", "q[2]", "w_probe"], parameters)
    assert columns == list(range(5))
    arguments = [str(unzipped), "Plate", md.guid, "1e-4", "1500", outputs, *settings]
    linux = host_table([str(compile_c_host(f"fmi{version}_host", tmp_path)), *arguments])
    wine = wine_launcher()
    assert wine is not None
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "WINEDEBUG": "-all",
           "WINEPREFIX": str(wine_prefix)}
    windows_host = compile_c_host(f"fmi{version}_host", tmp_path, windows=True)
    windows = host_table([wine, str(windows_host), *arguments], env)
    assert windows.shape == linux.shape
    amplitude = np.abs(linux[:, 3:5]).max()  # the modal amplitudes share one scale
    scale = np.abs(linux).max(axis=0)
    scale[3:5] = amplitude
    assert np.abs(linux[:, 3]).max() > 1e-6  # the plate moved
    assert (np.abs(windows - linux) / scale).max() <= 1e-12


@pytest.fixture(scope="module")
def loop_hosts(tmp_path_factory: pytest.TempPathFactory) -> dict[bool, Path]:
    """The plain C master, compiled for Linux (False) and for Windows (True)."""
    folder = tmp_path_factory.mktemp("loop_hosts")
    return {windows: compile_c_host("fmi2_closed_loop", folder, windows)
            for windows in (False, True)}


# FAT-VVEC: the paper's scenario; LQG: the Riccati doubling and the dense solves at its
# defaults (the master sets no parameters; resonant and FxLMS are DVF then)
@pytest.mark.parametrize("law", ["ControllerVVEC", "ControllerLQG"])
def test_the_standalone_loop_runs_under_wine_as_on_linux(standalone_dir: Path, tmp_path: Path,
                                                         wine_prefix: Path,
                                                         loop_hosts: dict[bool, Path],
                                                         law: str) -> None:
    """The paper's plate under a standalone law, both FMUs standalone, in the plain C master
    (tests/c_host/fmi2_closed_loop.c) cross-compiled for Windows: the Linux result to
    1e-12."""
    arguments, _ = closed_loop_arguments(standalone_dir / "Plate.fmu",
                                         standalone_dir / f"{law}.fmu", tmp_path, 1e-4, 1500,
                                         ["q[1]", "qd[1]", "v_sens[1]"])
    linux = host_table([str(loop_hosts[False]), *arguments])
    env = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "WINEDEBUG": "-all",
           "WINEPREFIX": str(wine_prefix)}
    wine = wine_launcher()
    assert wine is not None
    windows = host_table([wine, str(loop_hosts[True]), *arguments], env)
    assert windows.shape == linux.shape
    assert np.abs(linux[:, 1]).max() > 1e-6
    scale = np.abs(linux).max(axis=0)
    assert (np.abs(windows - linux) / scale).max() <= 1e-12
