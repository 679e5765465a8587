"""build_fmus.py: structural options, idempotence, atomic failure, documentation."""

from __future__ import annotations

import dataclasses
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from cosim.build import BuildError, build_fmu, main, plate_recipe, stale_fmus
from cosim.locate import ensure_fmus
from cosim.system import ConfigurationError, structure_for
from fmu_runtime.packaging import BUILD_RECORD, build_tag, built_guid

ROOT = Path(__file__).resolve().parent.parent


def names(fmu: Path) -> set[str]:
    return {v.name for v in read_model_description(str(fmu)).modelVariables}


def test_structural_options(tmp_path: Path) -> None:
    fmu = build_fmu(plate_recipe(structure_for(4, 3)), tmp_path)
    assert validate_fmu(str(fmu)) == []
    variables = names(fmu)
    assert {"q[4]", "qd[4]", "zeta[4]", "v_act[3]", "v_sens[3]", "patch_x[3]"} <= variables
    assert "q[5]" not in variables and "v_act[4]" not in variables
    md = read_model_description(str(fmu))
    starts = {v.name: v.start for v in md.modelVariables}
    # Three patches spread evenly along the mid-line: a/6, a/2, 5a/6.
    assert [float(starts[f"patch_x[{k}]"]) for k in (1, 2, 3)] == pytest.approx(
        [0.4 / 6, 0.2, 0.4 * 5 / 6])
    # Mode numbers are published as constants.
    assert [int(starts[f"mode_m[{i}]"]) for i in range(1, 5)] == [1, 2, 1, 2]

    explicit = build_fmu(plate_recipe(structure_for([(1, 1), (3, 1), (1, 3)], 1)),
                         tmp_path / "explicit")
    starts = {v.name: v.start for v in read_model_description(str(explicit)).modelVariables}
    assert [(int(starts[f"mode_m[{i}]"]), int(starts[f"mode_n[{i}]"])) for i in (1, 2, 3)] \
        == [(1, 1), (3, 1), (1, 3)]


def test_rebuild_is_idempotent(tmp_path: Path) -> None:
    first = build_fmu(plate_recipe(structure_for()), tmp_path)
    guid = read_model_description(str(first)).guid
    second = build_fmu(plate_recipe(structure_for()), tmp_path)
    assert second == first
    assert read_model_description(str(second)).guid == guid
    assert validate_fmu(str(second)) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == ["Plate.fmu"]


def test_failed_build_leaves_nothing_half_written(tmp_path: Path) -> None:
    good = build_fmu(plate_recipe(structure_for()), tmp_path)
    before = good.read_bytes()
    with pytest.raises(ConfigurationError, match="patch"):
        structure_for(2, 40)  # 40 patches of 25 mm cannot fit
    broken = dataclasses.replace(plate_recipe(structure_for()),
                                 script_source="raise ImportError('a broken FMU script')\n")
    with pytest.raises(BuildError, match="Plate"):
        build_fmu(broken, tmp_path)
    assert good.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["Plate.fmu"]


def test_fmus_built_from_other_sources_are_found_stale(fmu_dir: Path, tmp_path: Path) -> None:
    """A run's FMU folder is rebuilt when one of its FMUs was built from other sources (an
    edited law would otherwise run as it was): the FMUs these sources build are current, and
    one with another content GUID in its build record is stale; a current folder is left as it
    is."""
    folder = tmp_path / "fmus"
    shutil.copytree(fmu_dir, folder, ignore=shutil.ignore_patterns("truth-plates"))
    assert stale_fmus(folder) == []
    before = {p.name: p.stat().st_mtime_ns for p in folder.glob("*.fmu")}
    ensure_fmus(folder, quiet=True)
    assert {p.name: p.stat().st_mtime_ns for p in folder.glob("*.fmu")} == before
    dvf = folder / "ControllerDVF.fmu"
    edited = tmp_path / "edited.fmu"
    with zipfile.ZipFile(dvf) as source, zipfile.ZipFile(edited, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == f"resources/{BUILD_RECORD}":
                data = data.replace(built_guid(dvf).encode(), b"0" * 32)
            target.writestr(item, data)
    edited.replace(dvf)
    assert stale_fmus(folder) == [dvf]


def test_fmu_carries_only_what_it_needs(plate_fmu: Path) -> None:
    with zipfile.ZipFile(plate_fmu) as archive:
        files = set(archive.namelist())
    # The packages live under a top-level package named after the build's content.
    tag = build_tag(plate_recipe(structure_for()))
    assert {"binaries/linux64/Plate.so", "binaries/linux64/Plate.pythonfmu.so",
            f"resources/plate_fmu_{tag}.py", f"resources/vendored_{tag}/fmu_plate/model.py",
            "resources/pythonfmu/fmi2slave.py", "resources/python_runtime.txt",
            "resources/fmu_build.txt", "documentation/index.html"} <= files
    assert not any("__pycache__" in f or f.endswith("__main__.py") for f in files)
    assert f"resources/vendored_{tag}/fmu_plate/plate_fmu.py" not in files
    assert not any(f.startswith("resources/fmu_plate/") for f in files)
    with zipfile.ZipFile(plate_fmu) as archive:
        doc = archive.read("documentation/index.html").decode()
    assert "Python 3." in doc and "numpy" in doc and "v_sens[1]" in doc
    assert "threadpoolctl" in doc  # every package the FMU imports at run time


def test_command_line_fails_loudly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--out", str(tmp_path), "--patches", "0"]) == 1
    assert "build failed" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_the_command_line_builds_every_fmu_and_warns_of_an_unobservable_layout(
        tmp_path: Path) -> None:
    """build_fmus.py prints what it built; with 3 modes the third, (1, 2), has its nodal line
    through the default patches on y = b/2, which the build says before anyone runs it."""
    from fmu_controller.registry import model_identifiers

    result = subprocess.run([sys.executable, str(ROOT / "build_fmus.py"), "--out",
                             str(tmp_path), "--modes", "3", "--patches", "3"],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    output = result.stdout + result.stderr
    assert f"built {tmp_path / 'Plate.fmu'}" in output and "3 modes" in output
    assert any("cannot observe the modes" in line and "(1, 2)" in line
               for line in output.splitlines())
    assert sorted(p.name for p in tmp_path.iterdir() if p.suffix == ".fmu") == sorted(
        ["Plate.fmu", *(f"{identifier}.fmu" for identifier in model_identifiers().values())])
    assert not [p for p in tmp_path.iterdir() if p.is_dir()], "no staging left behind"


def test_every_fmu_is_self_contained(fmu_dir: Path, tmp_path: Path) -> None:
    """Each FMU runs from its own resources plus third-party packages only: Python started
    without site processing (so this project's own installation is invisible) imports the
    FMU's module, initializes it and steps it."""
    import site

    site_packages = [p for p in site.getsitepackages() if Path(p).exists()]
    for fmu in sorted(fmu_dir.glob("*.fmu")):
        target = tmp_path / fmu.stem
        with zipfile.ZipFile(fmu) as archive:
            archive.extractall(target)
        resources = target / "resources"
        module = (resources / "slavemodule.txt").read_text().strip()
        script = f"""
import sys
sys.path[:0] = [{str(resources)!r}] + {site_packages!r}
import {module} as m
from pythonfmu import Fmi2Slave
cls = max((c for c in vars(m).values() if isinstance(c, type) and issubclass(c, Fmi2Slave)),
          key=lambda c: len(c.__mro__))
inst = cls(instance_name="x", resources={str(resources)!r})
inst.setup_experiment(0.0, None, None)
inst.enter_initialization_mode()
inst.exit_initialization_mode()
assert inst.do_step(0.0, 1e-4), [str(m.msg) for m in inst.log_queue]
bad = [name for name, mod in sys.modules.items() if name.split(".")[0] in
       ("fmu_runtime", "fmu_plate", "fmu_controller", "cosim") and not
       str(getattr(mod, "__file__", "")).startswith({str(resources)!r})]
assert not bad, bad
print("ok")
"""
        result = subprocess.run([sys.executable, "-S", "-c", script], capture_output=True,
                                text=True, timeout=120)
        assert result.returncode == 0 and result.stdout.strip() == "ok", \
            (fmu.name, result.stderr[-2000:])


def test_the_fmu_carries_the_sources_of_its_native_binary(plate_fmu: Path, tmp_path: Path) -> None:
    """sources/ and its build note: the note's command compiles them into an FMI binary."""
    import ctypes
    import shlex
    import shutil

    from fmu_runtime.packaging import fmi_headers

    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        pytest.skip("no C compiler")
    with zipfile.ZipFile(plate_fmu) as archive:
        sources = [n for n in archive.namelist() if n.startswith("sources/")]
        archive.extractall(tmp_path, members=sources)
    note = (tmp_path / "sources" / "BUILD.txt").read_text()
    command = next(line for line in note.replace("\\\n", "").splitlines()
                   if line.strip().startswith("cc "))
    args = shlex.split(command.replace("<FMI 2.0 headers>", str(fmi_headers())))
    result = subprocess.run([compiler, *args[1:]], cwd=tmp_path / "sources",
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr
    binary = ctypes.CDLL(str(tmp_path / "sources" / "Plate.so"))
    assert binary.fmi2Instantiate and binary.fmi2DoStep


def test_the_same_sources_give_the_same_archive(tmp_path: Path,
                                                monkeypatch: pytest.MonkeyPatch) -> None:
    """With SOURCE_DATE_EPOCH (the reproducible-builds convention) two builds of the same
    sources are the same bytes: every entry has one time stamp and mode, and the model
    description is dated by the variable."""
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1766620800")
    first = build_fmu(plate_recipe(structure_for()), tmp_path / "first")
    second = build_fmu(plate_recipe(structure_for()), tmp_path / "second")
    assert first.read_bytes() == second.read_bytes()
    with zipfile.ZipFile(first) as archive:
        assert {info.date_time for info in archive.infolist()} == {(1980, 1, 1, 0, 0, 0)}
        assert b'generationDateAndTime="2025-12-25T00:00:00Z"' in archive.read(
            "modelDescription.xml")
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "Christmas")
    with pytest.raises(BuildError, match="SOURCE_DATE_EPOCH must be whole seconds"):
        build_fmu(plate_recipe(structure_for()), tmp_path / "third")


def test_the_compile_cache_reuses_what_was_compiled_and_never_stands_in_the_way(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A front compiled by one process is reused by the next with the same command, compiler
    and inputs (another key compiles); a cache that is off, or cannot be written, only
    compiles every time; a failed compile leaves nothing behind."""
    from fmu_runtime.packaging import cached_compile

    calls = []

    def compile_(data: bytes) -> bytes:
        calls.append(data)
        return data

    monkeypatch.setenv("SMARTPLATE_COMPILE_CACHE", str(tmp_path / "cache"))
    assert cached_compile("front", ("cc", "sources A"), lambda: compile_(b"A")) == b"A"
    assert cached_compile("front", ("cc", "sources A"), lambda: compile_(b"stale")) == b"A"
    assert cached_compile("front", ("cc", "sources B"), lambda: compile_(b"B")) == b"B"
    assert calls == [b"A", b"B"]

    def failing() -> bytes:
        raise BuildError("compiling the native front failed")

    with pytest.raises(BuildError):
        cached_compile("front", ("cc", "sources C"), failing)
    assert cached_compile("front", ("cc", "sources C"), lambda: compile_(b"C")) == b"C"
    assert len(list((tmp_path / "cache").iterdir())) == 3  # (no partial file left)

    (tmp_path / "not a folder").write_text("")
    for setting in ("off", str(tmp_path / "not a folder")):
        monkeypatch.setenv("SMARTPLATE_COMPILE_CACHE", setting)
        calls.clear()
        for _ in range(2):
            assert cached_compile("front", ("cc", "sources A"), lambda: compile_(b"A")) == b"A"
        assert calls == [b"A", b"A"], setting
