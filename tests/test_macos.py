"""The standalone FMUs' macOS binaries (``cosim build --standalone --macos``): cross-compiled by
zig's C compiler from the registries and never run (no macOS here), so checked as files: each
is a Mach-O dynamic library of its architecture that loads nothing but libSystem (the C library
and libm) and exports exactly the FMI functions its Linux twin exports."""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import pytest
from macholib.mach_o import CPU_TYPE_NAMES, LC_LOAD_DYLIB, MH_DYLIB
from macholib.MachO import MachO
from macholib.SymbolTable import SymbolTable

from cosim.build import build_from_args, controller_standalone_recipe, plate_standalone_recipe
from fmu_controller import CONTROLLERS
from fmu_runtime.standalone import build_standalone

# One xdist worker runs the standalone tests (--dist loadgroup): the Linux and Windows objects
# its other builds compiled are reused.
pytestmark = pytest.mark.xdist_group("standalone")

MACOS_BINARIES = {2: {"darwin64": "x86_64"}, 3: {"x86_64-darwin": "x86_64",
                                                 "aarch64-darwin": "ARM64"}}
# What the macOS linker defines in every dynamic library (its Mach-O header, the DSO handle).
LINKER_SYMBOLS = {"_mh_dylib_header", "__dso_handle"}


def exported_by_linux_twin(path: Path) -> set[str]:
    listing = subprocess.run(["nm", "-D", "--defined-only", str(path)], capture_output=True,
                             text=True, check=True).stdout.split()
    return set(listing[2::3])


def mach_o(path: Path) -> tuple[str, list[str], set[str]]:
    """(architecture, the libraries it loads, the symbols it exports without the leading _)."""
    binary = MachO(str(path))
    assert len(binary.headers) == 1  # one architecture per file, as FMI names the folders
    header = binary.headers[0]
    assert header.header.filetype == MH_DYLIB
    loads = [data.rstrip(b"\0").decode() for command, _, data in header.commands
             if command.cmd == LC_LOAD_DYLIB]
    exported = {name.decode().removeprefix("_") for _, name in SymbolTable(binary).extdefsyms}
    return CPU_TYPE_NAMES[header.header.cputype], loads, exported - LINKER_SYMBOLS


# The plate behind the FMI 2.0 face, a law (the controller core, its dense algebra and the
# plate's setup) behind the FMI 3.0 face: every macOS folder once (each binary takes seconds).
@pytest.mark.parametrize(("model", "version"), [("Plate", 2), ("ControllerDVF", 3)])
def test_the_macos_binaries_load_only_libsystem_and_export_the_fmi_functions(
        fmu_dir: Path, tmp_path: Path, model: str, version: int) -> None:
    recipe = (plate_standalone_recipe(fmu_dir / "Plate.fmu") if model == "Plate" else
              controller_standalone_recipe(CONTROLLERS["dvf"], fmu_dir))
    fmu = build_standalone(recipe, tmp_path, version, macos=True)
    unzipped = tmp_path / model
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(unzipped)
        build_note = archive.read("sources/BUILD.txt").decode()
        page = archive.read("documentation/index.html").decode()
    linux = unzipped / "binaries" / ("linux64" if version == 2 else "x86_64-linux")
    expected = exported_by_linux_twin(linux / f"{model}.so")
    assert {f"fmi{version}DoStep", f"fmi{version}FreeInstance"} <= expected
    for folder, architecture in MACOS_BINARIES[version].items():
        assert mach_o(unzipped / "binaries" / folder / f"{model}.dylib") == \
            (architecture, ["/usr/lib/libSystem.B.dylib"], expected), folder
        assert f"binaries/{folder}/{model}.dylib" in build_note  # how to compile it again
        assert folder in page and "have never run" in page


def test_macos_without_standalone_is_refused_before_building(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture
                                                             ) -> None:
    import argparse

    from cosim.build import add_build_arguments

    parser = argparse.ArgumentParser()
    add_build_arguments(parser)
    assert build_from_args(parser.parse_args(["--macos", "--out", str(tmp_path)])) == 1
    assert "give --standalone too" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # nothing was built
