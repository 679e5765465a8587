"""Relocating an FMU to another Python: checked first, then the runtime record rewritten."""

from __future__ import annotations

import shutil
import site
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from fmu_runtime.relocation import RelocationError, read_record, retarget

OUTPUTS = ["q[1]", "v_sens[1]"]


def make_venv(folder: Path, with_packages: bool, marker: Path | None = None,
              only: tuple[str, ...] = ()) -> Path:
    """A second virtual environment: this one's packages through a .pth file (or none, or
    ``only`` the distributions named), and a sitecustomize that writes ``marker`` when the
    interpreter starts (proof of which Python ran the FMU)."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(folder)], check=True,
                   timeout=120)
    python = folder / "bin" / "python"
    target = Path(subprocess.run([str(python), "-c", "import sysconfig; "
                                  "print(sysconfig.get_paths()['purelib'])"],
                                 capture_output=True, text=True, check=True).stdout.strip())
    here = [p for p in site.getsitepackages() if Path(p).exists()]
    if with_packages:
        (target / "borrowed.pth").write_text("\n".join(here) + "\n")
    for name in only:  # the package, its bundled libraries and its metadata
        for entry in (e for place in here for e in Path(place).glob(f"{name}[-.]*")):
            (target / entry.name).symlink_to(entry)
        for entry in (Path(place) / name for place in here):
            if entry.exists():
                (target / name).symlink_to(entry)
    if marker is not None:
        (target / "sitecustomize.py").write_text(
            f"import sys\nopen({str(marker)!r}, 'w').write(sys.prefix)\n")
    return python


def run_in_c_host(c_host: Path, fmu: Path, tmp_path: Path) -> subprocess.CompletedProcess:
    unzipped = tmp_path / "unzipped"
    shutil.rmtree(unzipped, ignore_errors=True)
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(unzipped)
    md = read_model_description(str(fmu))
    refs = {v.name: v.valueReference for v in md.modelVariables}
    args = [str(c_host), str(unzipped), "Plate", md.guid, "1e-3", "20",
            ",".join(str(refs[n]) for n in OUTPUTS), f"{refs['pulse_F']}=25.0"]
    return subprocess.run(args, env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
                          capture_output=True, text=True, timeout=300)


def test_a_relocated_fmu_runs_on_the_other_python_in_a_plain_c_host(
        plate_fmu: Path, c_host: Path, tmp_path: Path) -> None:
    fmu = tmp_path / "Plate.fmu"
    shutil.copy2(plate_fmu, fmu)
    marker = tmp_path / "ran_here.txt"
    python = make_venv(tmp_path / "other_env", with_packages=True, marker=marker)
    record = retarget(fmu, python)
    assert read_record(fmu) == record and record["executable"] == str(python.absolute())
    assert record["version"] == sys.version.split()[0]
    result = run_in_c_host(c_host, fmu, tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    table = np.loadtxt(result.stdout.splitlines())
    assert table.shape == (20, 1 + len(OUTPUTS)) and np.abs(table[-1, 1]) > 0
    assert marker.read_text() == str(tmp_path / "other_env")  # that environment ran it
    # Everything but the record is unchanged.
    with zipfile.ZipFile(plate_fmu) as a, zipfile.ZipFile(fmu) as b:
        assert a.namelist() == b.namelist()
        assert all(a.read(n) == b.read(n) for n in a.namelist()
                   if n != "resources/python_runtime.txt")


def test_a_python_that_cannot_run_the_fmu_is_refused_and_nothing_changes(
        plate_fmu: Path, tmp_path: Path) -> None:
    fmu = tmp_path / "Plate.fmu"
    shutil.copy2(plate_fmu, fmu)
    before = fmu.read_bytes()
    bare = make_venv(tmp_path / "bare_env", with_packages=False)
    with pytest.raises(RelocationError, match="cannot run the Python code of Plate.fmu: "
                                              ".*No module named 'numpy'"):
        retarget(fmu, bare)
    with pytest.raises(RelocationError, match="not an executable file"):
        retarget(fmu, tmp_path / "no_such_python")
    with pytest.raises(RelocationError, match="not a Python interpreter"):
        retarget(fmu, Path("/bin/true"))
    assert fmu.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["Plate.fmu", "bare_env"]


def test_an_fmu_that_could_not_run_on_the_python_is_refused_before_anything_changes(
        plate_fmu: Path, tmp_path: Path) -> None:
    """numpy and scipy are not enough: the FMU also imports threadpoolctl at instantiation, and
    the check instantiates the FMU's slave as a host would."""
    fmu = tmp_path / "Plate.fmu"
    shutil.copy2(plate_fmu, fmu)
    before = fmu.read_bytes()
    python = make_venv(tmp_path / "no_threadpoolctl", with_packages=False,
                       only=("numpy", "scipy"))
    assert subprocess.run([str(python), "-c", "import numpy, scipy.linalg"]).returncode == 0
    with pytest.raises(RelocationError, match="No module named 'threadpoolctl'"):
        retarget(fmu, python)
    assert fmu.read_bytes() == before


def test_files_that_are_not_this_projects_fmus_are_refused_by_name(
        plate_fmu: Path, tmp_path: Path) -> None:
    from pythonfmu.builder import FmuBuilder

    not_zip = tmp_path / "Broken.fmu"
    not_zip.write_text("not an archive")
    with pytest.raises(RelocationError, match="Broken.fmu is not an FMU"):
        retarget(not_zip, sys.executable)
    script = tmp_path / "plain_slave.py"
    script.write_text(
        "from pythonfmu import Fmi2Slave, Fmi2Causality, Real\n\n"
        "class plain_slave(Fmi2Slave):\n"
        "    def __init__(self, **kwargs):\n"
        "        super().__init__(**kwargs)\n"
        "        self.y = 0.0\n"
        "        self.register_variable(Real('y', causality=Fmi2Causality.output))\n\n"
        "    def do_step(self, t, h):\n"
        "        return True\n")
    plain = Path(FmuBuilder.build_FMU(script, dest=tmp_path))
    before = plain.read_bytes()
    with pytest.raises(RelocationError, match="has no resources/python_runtime.txt"):
        retarget(plain, sys.executable)
    assert plain.read_bytes() == before


def test_cli_retarget(plate_fmu: Path, tmp_path: Path,
                      capsys: pytest.CaptureFixture[str]) -> None:
    from cosim.cli import main as cli

    fmu = tmp_path / "Plate.fmu"
    shutil.copy2(plate_fmu, fmu)
    assert cli(["retarget", str(fmu), "--python", "/bin/true"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and "not a Python interpreter" in err
    assert len(err.strip().splitlines()) == 1
    assert cli(["retarget", str(fmu), "--python", sys.executable]) == 0
    assert f"Python {sys.version.split()[0]} at {sys.executable}" in capsys.readouterr().out


def test_build_for_another_python(tmp_path: Path) -> None:
    from cosim.build import BuildError, build_all

    python = make_venv(tmp_path / "target_env", with_packages=True)
    built = build_all(tmp_path / "fmus", laws=[], python=python, log=lambda _m: None)
    assert [p.name for p in built] == ["Plate.fmu"]
    assert read_record(built[0])["executable"] == str(python.absolute())
    bare = make_venv(tmp_path / "bare_env", with_packages=False)
    with pytest.raises(BuildError, match="No module named 'numpy'"):
        build_all(tmp_path / "other", laws=[], python=bare, log=lambda _m: None)
    assert not list((tmp_path / "other").glob("*.fmu"))
