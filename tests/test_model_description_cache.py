"""One cached reader of model descriptions: each version of an FMU file is read once."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest

import cosim.fmi
from cosim import frf
from cosim.fmi import FmuFileError, model_description
from cosim.study import SweepSpec, plan


@pytest.fixture
def reads(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """The files fmpy parses a model description of, through the cached reader."""
    parsed: list[str] = []
    real = cosim.fmi.read_model_description

    def counting(filename: str, *args: object, **kwargs: object) -> object:
        parsed.append(Path(filename).name)
        return real(filename, *args, **kwargs)

    monkeypatch.setattr(cosim.fmi, "read_model_description", counting)
    return parsed


def test_a_file_is_read_once_per_version(fmu_dir: Path, tmp_path: Path,
                                         reads: list[str]) -> None:
    copy = tmp_path / "copy.fmu"
    shutil.copyfile(fmu_dir / "Plate.fmu", copy)
    first = model_description(copy)
    assert model_description(copy) is first and reads == ["copy.fmu"]
    assert first.coSimulation.modelIdentifier == "Plate"
    # Another FMU written over the same path is read again.
    shutil.copyfile(fmu_dir / "ControllerDVF.fmu", copy)
    stat = copy.stat()
    os.utime(copy, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
    assert model_description(copy).coSimulation.modelIdentifier == "ControllerDVF"
    assert reads == ["copy.fmu", "copy.fmu"]


def test_a_missing_or_unreadable_file_is_an_fmu_file_error(tmp_path: Path) -> None:
    with pytest.raises(FmuFileError, match="no FMU at"):
        model_description(tmp_path / "absent.fmu")
    junk = tmp_path / "junk.fmu"
    junk.write_bytes(b"not a zip archive")
    with pytest.raises(FmuFileError, match="is not a readable FMU"):
        model_description(junk)


def test_pure_models_read_each_fmu_once(fmu_dir: Path, tmp_path: Path,
                                        reads: list[str]) -> None:
    plate, ctrl = tmp_path / "Plate.fmu", tmp_path / "ControllerDVF.fmu"
    for path in (plate, ctrl):
        shutil.copyfile(fmu_dir / path.name, path)
    params, controller = frf.pure_models(plate, ctrl, ["G_v=123"])
    assert sorted(reads) == ["ControllerDVF.fmu", "Plate.fmu"]
    assert controller is not None and controller.gains.G_v == 123.0
    assert params.pulse_F == 0.0  # quiet_plate
    frf.pure_models(plate, ctrl, [])
    assert len(reads) == 2


def test_a_study_plan_reads_each_fmu_once(fmu_dir: Path, tmp_path: Path,
                                          reads: list[str]) -> None:
    """The planner reads the plate and the controller (its law included) once each; the
    workers get the FMUs' bytes."""
    folder = tmp_path / "fmus"
    shutil.copytree(fmu_dir, folder)  # every FMU present: the plan builds none
    runs, blobs = plan(SweepSpec(controllers=["dvf"], scenarios=["impulse"],
                                 vary=["plate.E=10%"], samples=2, fmu_dir=folder))
    assert sorted(reads) == ["ControllerDVF.fmu", "Plate.fmu"]
    assert len(runs) == 4 and len(blobs) == 2
