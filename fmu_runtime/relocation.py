"""Point an FMU at another Python: the runtime record a C host loads, checked before it is written.

A pythonfmu FMU runs Python code, so a non-Python host needs a Python runtime: the native front
loads the one recorded in ``resources/python_runtime.txt`` (libpython, interpreter, version),
or the interpreter named by the environment variable ``SMARTPLATE_PYTHON``. ``retarget``
rewrites that record for another interpreter (another virtual environment, another machine's
layout, another Python version), after checking that the interpreter runs, is a version
pythonfmu supports, has a shared libpython, and can instantiate the FMU's own slave (which
imports everything the FMU needs at run time: ``RUNTIME_PACKAGES``). The FMU is rewritten
atomically: a refused or failed retarget leaves it as it was. Python hosts (fmpy, libcosimpy)
ignore the record: they run the FMU in their own interpreter.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
import zipfile
from pathlib import Path
from xml.etree import ElementTree

RUNTIME_RECORD = "resources/python_runtime.txt"
# What the project's FMUs import at run time beside the standard library and their own code.
RUNTIME_PACKAGES = ("numpy", "scipy", "threadpoolctl")
OLDEST_PYTHON = (3, 10)  # pythonfmu's oldest supported Python; this project's code runs there

# Run by the target interpreter: where its shared libpython is, and which version it is.
_QUERY = """
import json, sys, sysconfig
from pathlib import Path
libdir = Path(sysconfig.get_config_var("LIBDIR") or "")
names = [sysconfig.get_config_var(k) or "" for k in ("INSTSONAME", "LDLIBRARY")]
lib = next((str(libdir / n) for n in names if ".so" in n and (libdir / n).exists()), "")
if sys.platform == "win32":
    lib = str(Path(sys.base_prefix) / "python{}{}.dll".format(*sys.version_info[:2]))
print(json.dumps({"libpython": lib, "executable": sys.executable,
                  "version": sys.version.split()[0]}))
"""


class RelocationError(RuntimeError):
    """The interpreter cannot run this FMU; nothing was changed."""


def runtime_of(python: str | Path) -> dict[str, str]:
    """The runtime record of an interpreter: its libpython, executable and version."""
    path = Path(python).expanduser()
    if not (path.is_file() and os.access(path, os.X_OK)):
        raise RelocationError(f"--python {python}: not an executable file")
    try:
        result = subprocess.run([str(path), "-c", _QUERY], capture_output=True, text=True,
                                timeout=120)
        record = json.loads(result.stdout)
        version = tuple(int(v) for v in record["version"].split(".")[:2])
        record = {key: str(record[key]) for key in ("libpython", "executable", "version")}
    except (OSError, subprocess.TimeoutExpired, ValueError, TypeError, KeyError,
            AttributeError):
        raise RelocationError(f"--python {python}: not a Python interpreter that runs "
                              "(it did not report its version)") from None
    if version < OLDEST_PYTHON:
        raise RelocationError(f"--python {python} is Python {record['version']}; the FMUs need "
                              f"Python {'.'.join(map(str, OLDEST_PYTHON))} or newer")
    if not record["libpython"]:
        raise RelocationError(f"--python {python} has no shared libpython (a statically linked "
                              "Python cannot be loaded by a C host); use a Python built with "
                              "--enable-shared, as the usual distribution builds are")
    # The record names the interpreter as given (a virtual environment's python), not the
    # base interpreter it may resolve to: the front derives the environment from it.
    record["executable"] = str(path.absolute())
    return record


# Run by the target interpreter: instantiate the FMU's slave as pythonfmu does, which imports
# the FMU's code and what it needs at run time (the project's slaves import threadpoolctl when
# they are instantiated, not when their module is imported).
_INSTANTIATE = """
import sys
sys.path.insert(0, {resources!r})
import {module} as script
from pythonfmu import Fmi2Slave
import {packages}
named = getattr(script, {identifier!r}, None)
slaves = [named] if isinstance(named, type) and issubclass(named, Fmi2Slave) else [
    c for c in vars(script).values() if isinstance(c, type) and issubclass(c, Fmi2Slave)
    and c is not Fmi2Slave and c.__module__ == script.__name__]
if len(slaves) != 1:
    sys.exit("the FMU script holds %d slave classes, not one" % len(slaves))
slaves[0](instance_name="retarget-check", resources={resources!r})
"""


def check_fmu_file(fmu: str | Path) -> list[str]:
    """The FMU's archive members; RelocationError unless it is one of this project's FMUs."""
    try:
        with zipfile.ZipFile(fmu) as archive:
            names = archive.namelist()
    except (OSError, zipfile.BadZipFile) as exc:
        raise RelocationError(f"{fmu} is not an FMU (not a readable zip archive: {exc})") from None
    if "resources/slavemodule.txt" not in names:
        raise RelocationError(f"{fmu} is not a pythonfmu FMU (no resources/slavemodule.txt)")
    if RUNTIME_RECORD not in names:
        raise RelocationError(f"{fmu} has no {RUNTIME_RECORD}: its binary is pythonfmu's own, "
                              "which reads no runtime record, so there is nothing to retarget "
                              "(in a C host it needs LD_PRELOAD of libpython)")
    return names


def model_identifier(unzipped: Path) -> str:
    """The Co-Simulation model identifier in an unzipped FMU's model description."""
    try:
        root = ElementTree.parse(unzipped / "modelDescription.xml").getroot()
        return root.find("CoSimulation").attrib["modelIdentifier"]  # type: ignore[union-attr]
    except (OSError, ElementTree.ParseError, AttributeError, KeyError):
        raise RelocationError("the FMU has no readable modelDescription.xml with a "
                              "Co-Simulation model identifier") from None


def check_imports(fmu: str | Path, python: str | Path) -> None:
    """Raise RelocationError unless ``python`` instantiates the FMU's slave."""
    check_fmu_file(fmu)
    with tempfile.TemporaryDirectory(prefix="retarget_") as tmp:
        with zipfile.ZipFile(fmu) as archive:
            archive.extractall(tmp)
        resources = Path(tmp) / "resources"
        module = (resources / "slavemodule.txt").read_text().strip()
        code = _INSTANTIATE.format(resources=str(resources), module=module,
                                   identifier=model_identifier(Path(tmp)),
                                   packages=", ".join(RUNTIME_PACKAGES))
        try:
            result = subprocess.run([str(python), "-c", code], capture_output=True, text=True,
                                    timeout=300, cwd=tmp)
        except subprocess.TimeoutExpired:
            raise RelocationError(f"{python} did not instantiate {Path(fmu).name} within "
                                  "300 s") from None
    if result.returncode != 0:
        last = (result.stderr.strip().splitlines() or ["(no message)"])[-1]
        raise RelocationError(f"{python} cannot run the Python code of {Path(fmu).name}: "
                              f"{last}")


def read_record(fmu: str | Path) -> dict[str, str]:
    """The runtime record an FMU carries."""
    with zipfile.ZipFile(fmu) as archive:
        text = archive.read(RUNTIME_RECORD).decode()
    return dict(line.split("\t", 1) for line in text.splitlines() if "\t" in line)


def record_text(runtime: dict[str, str]) -> str:
    """The text of ``resources/python_runtime.txt`` for a runtime record."""
    return "".join(f"{key}\t{runtime[key]}\n" for key in ("libpython", "executable", "version"))


def retarget(fmu: str | Path, python: str | Path) -> dict[str, str]:
    """Record ``python`` as the FMU's runtime (checked first); returns the new record."""
    fmu = Path(fmu)
    check_fmu_file(fmu)
    runtime = runtime_of(python)
    check_imports(fmu, runtime["executable"])
    tmp = fmu.with_name(f".{fmu.name}.retarget.tmp")
    try:
        with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as dst:
            for info in src.infolist():
                if info.filename == RUNTIME_RECORD:
                    dst.writestr(info, record_text(runtime))
                else:
                    dst.writestr(info, src.read(info.filename))
        os.replace(tmp, fmu)
    finally:
        tmp.unlink(missing_ok=True)
    return runtime
