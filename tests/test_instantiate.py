"""fmi2Instantiate never crashes its host: bad resources, GUIDs, types and Python runtimes are
refused with a message (NULL instance); the valid resource location forms are accepted.

The fmpy cases run in a subprocess, so that a crash fails the test, not the suite.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path
from typing import Any

from fmpy import read_model_description

HERE = Path(__file__).parent


def instantiate_cases(fmu_dir: Path, unzipped: dict[str, Path], tmp: Path) -> list[dict]:
    """(name, model identifier, type, guid, resource location, expect instance, message)."""
    plate, ctrl = unzipped["Plate"], unzipped["ControllerVVEC"]
    guid = read_model_description(str(fmu_dir / "Plate.fmu")).guid
    empty = tmp / "empty"
    empty.mkdir()
    res = plate / "resources"
    return [
        {"case": "file:/// URI", "guid": guid, "location": res.as_uri(), "ok": True},
        {"case": "file://localhost/ URI", "guid": guid,
         "location": "file://localhost" + str(res), "ok": True},
        {"case": "plain path", "guid": guid, "location": str(res), "ok": True},
        {"case": "file:/path URI", "guid": guid, "location": "file:" + str(res), "ok": True},
        {"case": "nonexistent directory", "guid": guid,
         "location": (tmp / "missing").as_uri(), "ok": False, "message": "does not exist"},
        {"case": "empty directory", "guid": guid, "location": empty.as_uri(), "ok": False,
         "message": "holds no FMU resources"},
        {"case": "unzip root", "guid": guid, "location": plate.as_uri(), "ok": False,
         "message": "holds no FMU resources"},
        {"case": "http URI", "guid": guid, "location": "http://example.com/resources",
         "ok": False, "message": "not a file URI"},
        {"case": "another host", "guid": guid, "location": "file://server" + str(res),
         "ok": False, "message": "another host"},
        {"case": "relative path", "guid": guid, "location": "resources", "ok": False,
         "message": "absolute path"},
        {"case": "no location", "guid": guid, "location": None, "ok": False,
         "message": "missing"},
        {"case": "wrong GUID", "guid": "{00000000-0000-0000-0000-000000000000}",
         "location": res.as_uri(), "ok": False, "message": "does not match this FMU's GUID"},
        {"case": "empty GUID", "guid": "", "location": res.as_uri(), "ok": False,
         "message": "does not match this FMU's GUID"},
        {"case": "no GUID", "guid": None, "location": res.as_uri(), "ok": False,
         "message": "does not match this FMU's GUID"},
        {"case": "a controller's resources", "guid": guid,
         "location": (ctrl / "resources").as_uri(), "ok": False,
         "message": "belongs to FMU 'ControllerVVEC', not to this binary 'Plate'"},
        {"case": "Model Exchange", "guid": guid, "location": res.as_uri(), "ok": False,
         "type": 0, "message": "Co-Simulation only"},
        {"case": "no instance name", "guid": guid, "location": res.as_uri(), "ok": False,
         "name": "", "message": "instanceName"},
    ]


def run_cases(unzipped_plate: str, cases: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Call the Plate binary's fmi2Instantiate for each case (run in a subprocess)."""
    from ctypes import byref

    from fmpy import read_model_description
    from fmpy.fmi2 import FMU2Slave, fmi2CallbackFunctions, fmi2CallbackLoggerTYPE
    from fmpy.logging import addLoggerProxy

    md = read_model_description(str(Path(unzipped_plate) / "modelDescription.xml"))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped_plate, modelIdentifier="Plate")
    messages: list[str] = []

    def log(env: Any, name: bytes, status: int, category: bytes, message: bytes) -> None:
        messages.append(message.decode(errors="replace"))

    callbacks = fmi2CallbackFunctions()
    callbacks.logger = fmi2CallbackLoggerTYPE(log)
    addLoggerProxy(byref(callbacks))
    results = []
    for case in cases:
        messages.clear()
        location = case["location"]
        guid = case["guid"]
        component = slave.fmi2Instantiate(
            case.get("name", "plate").encode(), case.get("type", 1),
            None if guid is None else guid.encode(),
            None if location is None else location.encode(), byref(callbacks), 0, 0)
        if component:
            slave.fmi2FreeInstance(component)
        results.append({"case": case["case"], "instance": bool(component),
                        "messages": list(messages)})
    return results


def unzip(fmu: Path, target: Path) -> Path:
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(target)
    return target


def test_instantiate_refuses_what_is_not_this_fmu_and_never_crashes(fmu_dir: Path,
                                                                   tmp_path: Path) -> None:
    unzipped = {name: unzip(fmu_dir / f"{name}.fmu", tmp_path / name)
                for name in ("Plate", "ControllerVVEC")}
    cases = instantiate_cases(fmu_dir, unzipped, tmp_path)
    result = subprocess.run([sys.executable, __file__, str(unzipped["Plate"]),
                             json.dumps(cases)], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    outcomes = {r["case"]: r for r in json.loads(result.stdout.splitlines()[-1])}
    for case in cases:
        got = outcomes[case["case"]]
        assert got["instance"] == case["ok"], (case["case"], got["messages"])
        if not case["ok"]:
            assert any(case["message"] in m for m in got["messages"]), (case, got)


def run_c_host(c_host: Path, unzipped: Path, tmp_path: Path,
               env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    md = read_model_description(str(unzipped / "modelDescription.xml"))
    q1 = next(v.valueReference for v in md.modelVariables if v.name == "q[1]")
    return subprocess.run([str(c_host), str(unzipped), "Plate", md.guid, "1e-3", "3", str(q1)],
                          env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), **(env or {})},
                          capture_output=True, text=True, timeout=120)


def test_a_missing_recorded_python_is_refused_never_replaced(plate_fmu: Path, c_host: Path,
                                                             tmp_path: Path) -> None:
    unzipped = unzip(plate_fmu, tmp_path / "Plate")
    record = unzipped / "resources" / "python_runtime.txt"
    missing = tmp_path / "moved-away" / "bin" / "python3"
    record.write_text("".join(
        f"executable\t{missing}\n" if line.startswith("executable\t") else line + "\n"
        for line in record.read_text().splitlines()))
    refused = run_c_host(c_host, unzipped, tmp_path)
    assert refused.returncode != 0 and refused.stdout == ""
    assert str(missing) in refused.stderr and "SMARTPLATE_PYTHON" in refused.stderr
    # Pointed at an interpreter explicitly, the FMU runs on it.
    chosen = run_c_host(c_host, unzipped, tmp_path, {"SMARTPLATE_PYTHON": sys.executable})
    assert chosen.returncode == 0, chosen.stderr
    assert len(chosen.stdout.splitlines()) == 3
    wrong = run_c_host(c_host, unzipped, tmp_path, {"SMARTPLATE_PYTHON": str(missing)})
    assert wrong.returncode != 0 and "is not an executable" in wrong.stderr
    no_numpy = run_c_host(c_host, unzipped, tmp_path, {"SMARTPLATE_PYTHON": "/bin/true"})
    assert no_numpy.returncode != 0
    assert "cannot import numpy, scipy and threadpoolctl" in no_numpy.stderr
    other_version = tmp_path / "python3.2"  # answers the front's query as another Python would
    other_version.write_text("#!/bin/sh\nprintf '/nowhere/libpython3.2.so\\t3.2\\n'\n")
    other_version.chmod(0o755)
    older = run_c_host(c_host, unzipped, tmp_path, {"SMARTPLATE_PYTHON": str(other_version)})
    assert older.returncode != 0
    assert "is Python 3.2, but this FMU was built with Python 3." in older.stderr, older.stderr


if __name__ == "__main__":
    sys.path.insert(0, str(HERE.parent))
    print(json.dumps(run_cases(sys.argv[1], json.loads(sys.argv[2]))))
