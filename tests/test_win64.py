"""The win64 front: cross-compiled with MinGW-w64, checked as a file (it cannot run here).

The DLL's headers, export and import tables are read with a small PE parser written from the
PE/COFF specification, independent of the toolchain that produced the file.
"""

from __future__ import annotations

import shlex
import struct
import subprocess
import zipfile
from pathlib import Path

import pytest

from fmu_runtime import packaging
from fmu_runtime.packaging import fmi_headers, win64_compiler

needs_mingw = pytest.mark.skipif(
    win64_compiler() is None,
    reason="no MinGW-w64 cross-compiler (set MINGW_CC or install x86_64-w64-mingw32-gcc, "
           "Debian package gcc-mingw-w64-x86-64): the FMUs carry pythonfmu's win64 DLL")

# Every function of the FMI 2.0 Co-Simulation API (fmi2Functions.h, common and CS parts).
FMI2_COSIMULATION = {
    "fmi2GetTypesPlatform", "fmi2GetVersion", "fmi2SetDebugLogging", "fmi2Instantiate",
    "fmi2FreeInstance", "fmi2SetupExperiment", "fmi2EnterInitializationMode",
    "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2Reset", "fmi2GetReal",
    "fmi2GetInteger", "fmi2GetBoolean", "fmi2GetString", "fmi2SetReal", "fmi2SetInteger",
    "fmi2SetBoolean", "fmi2SetString", "fmi2GetFMUstate", "fmi2SetFMUstate",
    "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate",
    "fmi2DeSerializeFMUstate", "fmi2GetDirectionalDerivative", "fmi2SetRealInputDerivatives",
    "fmi2GetRealOutputDerivatives", "fmi2DoStep", "fmi2CancelStep", "fmi2GetStatus",
    "fmi2GetRealStatus", "fmi2GetIntegerStatus", "fmi2GetBooleanStatus", "fmi2GetStringStatus",
}
# What Python takes from the FMU's own binary (fmu_runtime.kernel, fmu_runtime.native_io).
# The native path and the kernels of the models an FMU ships (a controller: its design plate's too).
KERNEL_EXPORTS = {"smartplate_native_attach", "sk_plate_step", "sk_plate_native_step"}
LAW_EXPORTS = {"sk_controller_step", "sk_controller_native_step"}
# DLLs present on every Windows installation: the front must not need Python at load time.
SYSTEM_DLLS = {"kernel32.dll", "msvcrt.dll"}

IMAGE_FILE_MACHINE_AMD64 = 0x8664
IMAGE_FILE_DLL = 0x2000
PE32_PLUS = 0x20B


class PortableExecutable:
    """The parts of a PE/COFF image this test checks."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        if data[:2] != b"MZ":
            raise ValueError("no MZ header")
        pe = struct.unpack_from("<I", data, 0x3C)[0]
        if data[pe:pe + 4] != b"PE\0\0":
            raise ValueError("no PE signature")
        (self.machine, sections, _, _, _, optional_size,
         self.characteristics) = struct.unpack_from("<HHIIIHH", data, pe + 4)
        optional = pe + 24
        self.magic = struct.unpack_from("<H", data, optional)[0]
        directories = optional + 112  # PE32+: data directories after 112 bytes
        self.export_rva = struct.unpack_from("<I", data, directories)[0]
        self.import_rva = struct.unpack_from("<I", data, directories + 8)[0]
        table = optional + optional_size
        self.sections = [struct.unpack_from("<IIII", data, table + 40 * k + 8)
                         for k in range(sections)]  # virtual size, address, raw size, offset

    def offset(self, rva: int) -> int:
        for virtual_size, address, raw_size, raw in self.sections:
            if address <= rva < address + max(virtual_size, raw_size):
                return raw + rva - address
        raise ValueError(f"RVA {rva:#x} is in no section")

    def string(self, rva: int) -> str:
        start = self.offset(rva)
        return self.data[start:self.data.index(b"\0", start)].decode("ascii")

    def exports(self) -> set[str]:
        directory = self.offset(self.export_rva)
        count, names = struct.unpack_from("<I4xI", self.data, directory + 24)
        return {self.string(struct.unpack_from("<I", self.data, self.offset(names) + 4 * k)[0])
                for k in range(count)}

    def imports(self) -> set[str]:
        found = set()
        descriptor = self.offset(self.import_rva)
        while True:
            fields = struct.unpack_from("<IIIII", self.data, descriptor)
            if not any(fields):
                return found
            found.add(self.string(fields[3]))
            descriptor += 20


def win64_files(fmu: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(fmu) as archive:
        return {name: archive.read(name) for name in archive.namelist()
                if name.startswith("binaries/win64/")}


def identifier(fmu: Path) -> str:
    return fmu.stem


@needs_mingw
def test_every_fmu_carries_a_win64_front_that_exports_fmi2(fmu_dir: Path) -> None:
    fmus = sorted(fmu_dir.glob("*.fmu"))
    assert len(fmus) >= 2
    for fmu in fmus:
        ident = identifier(fmu)
        files = win64_files(fmu)
        assert sorted(files) == [f"binaries/win64/{ident}.dll",
                                 f"binaries/win64/{ident}.pythonfmu.dll"], fmu.name
        front = PortableExecutable(files[f"binaries/win64/{ident}.dll"])
        assert front.machine == IMAGE_FILE_MACHINE_AMD64
        assert front.magic == PE32_PLUS
        assert front.characteristics & IMAGE_FILE_DLL
        exports = front.exports()
        assert FMI2_COSIMULATION <= exports, FMI2_COSIMULATION - exports
        assert KERNEL_EXPORTS <= exports
        assert (LAW_EXPORTS <= exports) == (ident != "Plate"), ident
        imports = {name.lower() for name in front.imports()}
        assert imports <= SYSTEM_DLLS, imports - SYSTEM_DLLS
        assert "kernel32.dll" in imports
        # pythonfmu's own DLL, moved aside: the one that links Python, loaded by the front.
        inner = PortableExecutable(files[f"binaries/win64/{ident}.pythonfmu.dll"])
        assert "fmi2DoStep" in inner.exports()
        assert any(name.lower().startswith("python") for name in inner.imports())
        with zipfile.ZipFile(fmu) as archive:
            docs = archive.read("documentation/index.html").decode()
        assert f"binaries/win64/{ident}.dll</code> is the same" in docs
        assert "never run, on\nWindows" in docs


@needs_mingw
def test_pythonfmus_win64_dll_is_kept_byte_for_byte(plate_fmu: Path) -> None:
    import pythonfmu

    shipped = Path(pythonfmu.__file__).parent / "resources" / "binaries" / "win64"
    original = next(shipped.glob("*.dll")).read_bytes()
    assert win64_files(plate_fmu)["binaries/win64/Plate.pythonfmu.dll"] == original


@needs_mingw
def test_the_build_note_compiles_the_fmus_win64_front_from_its_sources(
        plate_fmu: Path, tmp_path: Path) -> None:
    """The note's MinGW command on the FMU's own sources/ gives exactly the FMU's DLL."""
    with zipfile.ZipFile(plate_fmu) as archive:
        archive.extractall(tmp_path, members=[n for n in archive.namelist()
                                              if n.startswith("sources/")])
    note = (tmp_path / "sources" / "BUILD.txt").read_text()
    command = next(line for line in note.replace("\\\n", "").splitlines()
                   if line.strip().startswith(packaging.WIN64_COMPILER))
    args = shlex.split(command.replace("<FMI 2.0 headers>", str(fmi_headers())))
    compiler = win64_compiler()
    assert compiler is not None
    result = subprocess.run([compiler, *args[1:]], cwd=tmp_path / "sources",
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    rebuilt = (tmp_path / "sources" / packaging.WIN64_FRONT).read_bytes()
    assert rebuilt == win64_files(plate_fmu)["binaries/win64/Plate.dll"]
    assert FMI2_COSIMULATION <= PortableExecutable(rebuilt).exports()


def test_without_a_cross_compiler_the_fmu_keeps_pythonfmus_dll_and_says_so(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from fmpy.validation import validate_fmu

    from cosim.build import build_fmu, plate_recipe
    from cosim.system import structure_for

    monkeypatch.delenv("MINGW_CC", raising=False)
    monkeypatch.setattr(packaging, "WIN64_COMPILER", "x86_64-no-such-mingw32-gcc")
    assert win64_compiler() is None
    fmu = build_fmu(plate_recipe(structure_for()), tmp_path)
    assert validate_fmu(str(fmu)) == []
    files = win64_files(fmu)
    assert sorted(files) == ["binaries/win64/Plate.dll"]
    pythonfmus = PortableExecutable(files["binaries/win64/Plate.dll"])
    assert any(name.lower().startswith("python") for name in pythonfmus.imports())
    with zipfile.ZipFile(fmu) as archive:
        docs = archive.read("documentation/index.html").decode()
    assert "The Windows binary is pythonfmu's own, without the native front" in docs
