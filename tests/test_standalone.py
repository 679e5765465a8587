"""The standalone Plate FMU (the plate's C core behind the C FMI 2.0 face, no Python at run
time) against the Python Plate FMU it is the twin of: equal results to 1e-12 for the paper's
parameters and randomised ones, with tunable changes, discards and FMU states; the same
refusals in the same words; no run-time dependency but the C library and libm; a closed loop
through the project's master."""

from __future__ import annotations

import shutil
import subprocess
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.build import stale_standalone
from cosim.fmi import FmuError, FmuInstance, model_description

from helpers.standalone import assert_equal, assert_runs_equal, outputs_of, random_parameters

# One xdist worker runs the standalone tests (--dist loadgroup): it builds the FMUs once.
pytestmark = pytest.mark.xdist_group("standalone")


def lockstep(python_fmu: Path, standalone: Path, parameters: dict, steps: int, h: float,
             seed: int, tune: dict | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Both FMUs driven by the same random actuator voltages and point force, step by step
    (``tune`` set after half the steps); their outputs after every step."""
    runs = []
    for path in (python_fmu, standalone):
        with FmuInstance(path) as fmu:
            fmu.initialize(parameters=parameters)
            inputs = [fmu.vr(n) for n in ("v_act[1]", "v_act[2]", "f_ext")]
            drive = np.random.default_rng(seed)
            rows = [outputs_of(fmu)]
            for k in range(steps):
                if tune and k == steps // 2:
                    fmu.set_values(tune)
                fmu.set_reals(inputs, [*(drive.normal(0.0, 50.0, 2)), drive.normal(0.0, 2.0)])
                fmu.do_step(k * h, h)
                rows.append(outputs_of(fmu))
            runs.append(np.array(rows))
    return runs[0], runs[1]


def test_the_paper_plate_equals_the_python_fmu(plate_fmu: Path, standalone_plate: Path) -> None:
    python, standalone = lockstep(plate_fmu, standalone_plate, {"pulse_F": 400.0}, 300, 1e-4,
                                  seed=1)
    assert np.abs(python[:, -1]).max() > 0.5 * 3e-3  # the paper's regime: W/h beyond 0.5
    assert_equal(python, standalone)


@pytest.mark.parametrize("seed", range(6))
def test_randomised_plates_equal_the_python_fmu(plate_fmu: Path, standalone_plate: Path,
                                                seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    parameters = random_parameters(rng)
    tune = {"zeta[2]": rng.uniform(0.001, 0.05), "pulse_F": rng.uniform(-300.0, 300.0),
            "probe_x": rng.uniform(0.1, 0.9) * parameters["a"],
            "load_y": rng.uniform(0.2, 0.8) * parameters["b"]}
    python, standalone = lockstep(plate_fmu, standalone_plate, parameters, 160, 2e-4,
                                  seed=seed, tune=tune)
    assert_equal(python, standalone)


def test_states_saved_serialized_and_restored_equal_the_python_fmu(
        plate_fmu: Path, standalone_plate: Path) -> None:
    """Save at 10 steps, step on, restore the serialized copy in a fresh instance, step on:
    the restored runs equal the uninterrupted one, in both FMUs, and both FMUs agree."""
    h, runs = 1e-4, []
    for path in (plate_fmu, standalone_plate):
        with FmuInstance(path) as fmu, FmuInstance(path) as other:
            fmu.initialize(parameters={"pulse_F": 300.0, "patch_model": 1})
            for k in range(10):
                fmu.do_step(k * h, h)
            data = fmu.serialize_state(fmu.get_state())
            ahead = []
            for k in range(10, 20):
                fmu.do_step(k * h, h)
                ahead.append(outputs_of(fmu))
            other.set_state(other.deserialize_state(data))
            again = []
            for k in range(10, 20):
                other.do_step(k * h, h)
                again.append(outputs_of(other))
            assert np.array_equal(np.array(ahead), np.array(again))
            runs.append(np.array(ahead))
    assert_equal(runs[0], runs[1])


def refusal(path: Path, action: str) -> str:
    """What the FMU logs when ``action`` is done to it (an FmuError expected)."""
    with FmuInstance(path) as fmu:
        try:
            if action == "a":
                fmu.set(a=-1.0)
            elif action == "nu":
                fmu.set(nu=0.5)
            elif action == "inplane":
                fmu.set(inplane=3)
            elif action == "thick":
                fmu.enter_initialization()
                fmu.set(h=0.05)
                fmu.exit_initialization()
            elif action == "fixed":
                fmu.initialize()
                fmu.set(E=1e11)
            elif action == "output":
                fmu.set_values({"q[1]": 1.0})
            elif action == "load":
                fmu.initialize()
                fmu.set(load_x=5.0)
            elif action == "step":
                fmu.initialize()
                fmu.do_step(0.5, 1e-3)
        except FmuError as exc:
            assert exc.status == 3
            return "; ".join(m.message for m in exc.messages)
    raise AssertionError(f"{action} was accepted")


@pytest.mark.parametrize("action", ["a", "nu", "inplane", "thick", "fixed", "output", "load",
                                    "step"])
def test_refusals_are_the_python_fmus_in_its_words(plate_fmu: Path, standalone_plate: Path,
                                                   action: str) -> None:
    expected = refusal(plate_fmu, action)
    assert refusal(standalone_plate, action) == expected
    if action in ("a", "nu", "inplane"):
        assert f"parameter '{action}' must be" in expected


def test_a_refused_tunable_change_keeps_the_run(standalone_plate: Path) -> None:
    with FmuInstance(standalone_plate) as fmu:
        fmu.initialize()
        fmu.do_step(0.0, 1e-3)
        before = outputs_of(fmu)
        with pytest.raises(FmuError):  # inside its own range, outside the plate
            fmu.set_values({"probe_x": 2.0, "zeta[1]": 0.02})
        assert fmu.get("probe_x", "zeta[1]") == [0.2, 0.005]
        assert np.array_equal(outputs_of(fmu), before)
        fmu.do_step(1e-3, 1e-3)


def test_a_blow_up_is_discarded_with_the_state_kept(plate_fmu: Path,
                                                   standalone_plate: Path) -> None:
    for path in (plate_fmu, standalone_plate):
        with FmuInstance(path) as fmu:
            fmu.initialize(parameters={"pulse_F": 1e9})
            before = outputs_of(fmu)
            with pytest.raises(FmuError) as caught:
                fmu.do_step(0.0, 1e-2)
            assert caught.value.discard
            assert "discarded" in str(caught.value)
            assert np.array_equal(outputs_of(fmu), before)


def test_serialized_states_of_another_kind_are_refused(standalone_plate: Path,
                                                       plate_fmu: Path) -> None:
    with FmuInstance(standalone_plate) as fmu, FmuInstance(plate_fmu) as python:
        fmu.initialize()
        python.initialize()
        data = bytearray(fmu.serialize_state(fmu.get_state()))
        altered = bytearray(data)
        altered[-3] ^= 0x10
        foreign = python.serialize_state(python.get_state())
        for bad, words in ((bytes(altered), "altered"), (bytes(data[:-8]), "truncated"),
                           (foreign, "another format")):
            with pytest.raises(FmuError, match=words):
                fmu.deserialize_state(bad)


def test_no_dependency_beyond_the_c_library(standalone_plate: Path, tmp_path: Path) -> None:
    with zipfile.ZipFile(standalone_plate) as archive:
        archive.extractall(tmp_path)
        names = archive.namelist()
    assert not [n for n in names if n.startswith("resources/")]
    needed = subprocess.run(["readelf", "-d", str(tmp_path / "binaries/linux64/Plate.so")],
                            capture_output=True, text=True, check=True).stdout
    libraries = {line.split("[")[1].rstrip("]") for line in needed.splitlines()
                 if "(NEEDED)" in line}
    assert libraries == {"libc.so.6", "libm.so.6"}
    exported = subprocess.run(["nm", "-D", "--defined-only",
                               str(tmp_path / "binaries/linux64/Plate.so")],
                              capture_output=True, text=True, check=True).stdout.split()
    assert all(name.startswith("fmi2") for name in exported[2::3])
    objdump = shutil.which("x86_64-w64-mingw32-objdump")
    if "binaries/win64/Plate.dll" in names and objdump:
        dump = subprocess.run([objdump, "-p", str(tmp_path / "binaries/win64/Plate.dll")],
                              capture_output=True, text=True, check=True).stdout
        dlls = {line.split(":")[1].strip() for line in dump.splitlines() if "DLL Name" in line}
        assert dlls == {"KERNEL32.dll", "msvcrt.dll"}


def test_a_plain_c_host_with_nothing_in_its_environment(plate_fmu: Path,
                                                        standalone_plate: Path, c_host: Path,
                                                        tmp_path: Path) -> None:
    """``env -i``: no PATH, no HOME, no Python anywhere the FMU could find."""
    unzipped = tmp_path / "Plate"
    with zipfile.ZipFile(standalone_plate) as archive:
        archive.extractall(unzipped)
    md = model_description(standalone_plate)
    refs = {v.name: v.valueReference for v in md.modelVariables}
    out = ",".join(str(refs[n]) for n in ("v_sens[1]", "q[1]", "q[2]", "w_probe"))
    h, steps = 1e-4, 200
    result = subprocess.run(["env", "-i", str(c_host), str(unzipped), "Plate", md.guid,
                             repr(h), str(steps), out, f"{refs['pulse_F']}=400.0"],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    table = np.loadtxt(result.stdout.splitlines())
    with FmuInstance(plate_fmu) as fmu:
        fmu.initialize(parameters={"pulse_F": 400.0})
        expected = []
        for k in range(steps):
            fmu.do_step(k * h, h)
            expected.append(fmu.get("v_sens[1]", "q[1]", "q[2]", "w_probe"))
    assert_equal(np.array(expected), table[:, 1:])


def test_the_build_validates_and_records_what_is_standalone(standalone_dir: Path) -> None:
    from fmpy.validation import validate_fmu

    assert validate_fmu(str(standalone_dir / "Plate.fmu")) == []
    md = model_description(standalone_dir / "Plate.fmu")
    assert "standalone" in md.generationTool
    record = (standalone_dir / "standalone.txt").read_text()
    assert record.startswith(f"standalone/Plate.fmu\tstandalone FMI 2.0\t{md.guid.strip('{}')}")
    assert "\nfmi3/Plate.fmu\tstandalone FMI 3.0\t" in record
    assert not stale_standalone(standalone_dir)


def test_a_standalone_folder_of_another_build_is_stale(standalone_dir: Path,
                                                       tmp_path: Path) -> None:
    shutil.copytree(standalone_dir.parent, tmp_path / "fmus",
                    ignore=shutil.ignore_patterns("truth-plates"))
    copy = tmp_path / "fmus" / "standalone"
    assert not stale_standalone(copy)
    (tmp_path / "fmus" / "fmi3" / "Plate.fmu").unlink()
    assert stale_standalone(copy)
    shutil.copy2(standalone_dir.parent / "fmi3" / "Plate.fmu", tmp_path / "fmus" / "fmi3")
    record = copy / "standalone.txt"
    record.write_text(record.read_text().replace("standalone FMI 2.0\t", "standalone FMI 2.0\t0"))
    assert stale_standalone(copy)


def test_a_closed_loop_through_the_master_equals_the_python_fmus(
        fmu_dir: Path, standalone_dir: Path) -> None:
    """The paper's plate under PPF, a law still in Python: the standalone plate takes the
    Python plate's place in a loop."""
    from cosim.master import CoSimulation

    runs = []
    for folder in (fmu_dir, standalone_dir):
        results = CoSimulation(folder / "Plate.fmu", fmu_dir / "ControllerPPF.fmu",
                               leave_unconnected=["f_ext"]).run(0.05, 1e-4)
        runs.append(dict(results.columns))
    assert_runs_equal(runs[0], runs[1])


def test_a_truth_plate_of_the_standalone_folder_is_the_python_ones_twin(
        fmu_dir: Path, standalone_dir: Path) -> None:
    """`--plate-modes 6` with `--fmus fmus/standalone`: the standalone twin of the Python
    folder's 6-mode plate, built once; under the standalone DVF the 2-mode design meets the
    truer plate as the Python pair does, to 1e-12."""
    from cosim.locate import truth_plate
    from cosim.master import CoSimulation

    plate = truth_plate(standalone_dir, 6, quiet=True)
    assert plate == standalone_dir / "truth-plates" / "6-modes-2-patches" / "Plate.fmu"
    assert "standalone" in model_description(plate).generationTool
    built = plate.stat().st_mtime_ns
    assert truth_plate(standalone_dir, 6, quiet=True).stat().st_mtime_ns == built  # reused
    runs = []
    for folder in (fmu_dir, standalone_dir):
        results = CoSimulation(truth_plate(folder, 6, quiet=True),
                               folder / "ControllerDVF.fmu", ["ctrl.G_v=1"],
                               leave_unconnected=["f_ext"]).run(0.03, 1e-4)
        assert results.metadata["modes"] != results.metadata["controller_modes"]
        runs.append(dict(results.columns))
    assert_runs_equal(runs[0], runs[1])


def test_a_run_from_the_standalone_folder_builds_it_first(fmu_dir: Path,
                                                          tmp_path: Path) -> None:
    """The README's `cosim run --fmus fmus/standalone --controller vvec` on a folder of Python
    FMUs without a standalone/ yet: the run builds it, and a second run reuses it."""
    from cosim.cli import main as cli

    folder = tmp_path / "fmus"
    folder.mkdir()
    for fmu in fmu_dir.glob("*.fmu"):
        shutil.copy2(fmu, folder / fmu.name)
    arguments = ["run", "--fmus", str(folder / "standalone"), "--controller", "vvec",
                 "--stop-time", "0.02", "--quiet"]
    assert cli([*arguments, "--out", str(tmp_path / "first")]) == 0
    plate = folder / "standalone" / "Plate.fmu"
    assert "standalone" in model_description(plate).generationTool
    built = plate.stat().st_mtime_ns
    assert cli([*arguments, "--out", str(tmp_path / "second")]) == 0
    assert plate.stat().st_mtime_ns == built
    assert (tmp_path / "second" / "metrics.json").exists()


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_the_same_python_fmu_gives_the_same_standalone_archive(plate_fmu: Path,
                                                               tmp_path: Path,
                                                               fmi_version: int) -> None:
    from cosim.build import plate_standalone_recipe
    from fmu_runtime.standalone import build_standalone

    recipe = plate_standalone_recipe(plate_fmu)
    first = build_standalone(recipe, tmp_path / "first", fmi_version)
    second = build_standalone(recipe, tmp_path / "second", fmi_version)
    assert first.read_bytes() == second.read_bytes()
