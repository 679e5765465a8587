"""FMUs outside this project: SSP and OSP system files, libcosim, a plain C co-simulation host."""

from __future__ import annotations

import importlib.util
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.ssp.simulation import simulate_ssp
from fmpy.ssp.ssd import read_ssd, read_ssv

import cosim.master
from cosim.cli import main as cli
from cosim.export import export_osp, export_ssp, export_ssp_and_osp
from cosim.fmi import FmuInstance
from cosim.master import ConfigurationError, CoSimulation

from helpers.c_hosts import closed_loop_arguments, compile_c_host

HERE = Path(__file__).parent
# Every value differs from its default, so a tool that ignores one gives another result; the
# options are set by name (FMI Enumerations, declared as Integers in the exported copies).
PARAMS = ["plate.pulse_F=20", "plate.pulse_T=0.02", "K_ds=200", "plate.nonlinear=true",
          "zeta[1]=0.01", "plate.inplane=movable", "ctrl.fat_mapping=restart"]
STEP, STOP = 1e-4, 0.05


def master(fmu_dir: Path, ordering: str, params: list[str] = PARAMS) -> np.ndarray:
    r = CoSimulation(fmu_dir / "Plate.fmu", fmu_dir / "ControllerVVEC.fmu", params,
                     leave_unconnected=["f_ext"]).run(STOP, STEP, ordering)
    return np.column_stack([r["plate.q[1]"], r["plate.qd[1]"], r["ctrl.v_act[1]"]])


def test_ssp_package_reads_back_in_fmpy(fmu_dir: Path, tmp_path: Path) -> None:
    ssp = export_ssp(tmp_path / "smartplate.ssp", fmu_dir / "Plate.fmu",
                     fmu_dir / "ControllerVVEC.fmu", PARAMS, STEP, STOP)
    assert set(zipfile.ZipFile(ssp).namelist()) == {
        "SystemStructure.ssd", "resources/parameters.ssv", "resources/Plate.fmu",
        "resources/ControllerVVEC.fmu"}
    ssd = read_ssd(str(ssp))
    assert [c.name for c in ssd.system.elements] == ["plate", "ctrl"]
    pairs = {(c.startElement, c.startConnector, c.endElement, c.endConnector)
             for c in ssd.system.connections}
    assert ("plate", "v_sens[1]", "ctrl", "v_sens[1]") in pairs
    assert ("ctrl", "v_act[2]", "plate", "v_act[2]") in pairs


def test_fmpy_ssp_applies_the_values_only_from_the_packaged_ssv(fmu_dir: Path,
                                                                 tmp_path: Path) -> None:
    """fmpy.ssp steps in Jacobi order and records each step's results under the time at its
    start; it ignores the SSD's parameter bindings (every parameter in PARAMS differs from its
    default, so a run without them differs), and applies the packaged SSV."""
    ssp = export_ssp(tmp_path / "smartplate.ssp", fmu_dir / "Plate.fmu",
                     fmu_dir / "ControllerVVEC.fmu", PARAMS, STEP, STOP)
    reference = CoSimulation(fmu_dir / "Plate.fmu", fmu_dir / "ControllerVVEC.fmu", PARAMS,
                             leave_unconnected=["f_ext"]).run(0.01, STEP, "jacobi")
    expected = reference["plate.v_sens[1]"][1:]
    values = read_ssv(str(ssp), resource="resources/parameters.ssv")
    applied = simulate_ssp(str(ssp), stop_time=0.01, step_size=STEP, parameter_set=values)
    got = applied["plate.v_sens[1]"][: len(expected)]
    assert len(got) == len(expected)
    assert np.abs(got - expected).max() <= 1e-12 * np.abs(expected).max()
    ignored = simulate_ssp(str(ssp), stop_time=0.01, step_size=STEP)
    assert not np.allclose(ignored["plate.v_sens[1]"][: len(expected)], expected, rtol=0.01)


def libcosim_run(execution: object, steps: int) -> np.ndarray:
    from libcosimpy.CosimObserver import CosimObserver

    observer = CosimObserver.create_last_value()
    execution.add_observer(observer)  # type: ignore[attr-defined]
    plate = execution.slave_index_from_instance_name("plate")  # type: ignore[attr-defined]
    ctrl = execution.slave_index_from_instance_name("ctrl")  # type: ignore[attr-defined]
    refs = {(i, v.name.decode()): v.reference for i in (plate, ctrl)
            for v in execution.slave_variables(i)}  # type: ignore[attr-defined]
    rows = []
    for _ in range(steps):
        assert execution.step(1)  # type: ignore[attr-defined]
        q = observer.last_real_values(plate, [refs[plate, "q[1]"], refs[plate, "qd[1]"]])
        v = observer.last_real_values(ctrl, [refs[ctrl, "v_act[1]"]])
        rows.append(q + v)
    return np.array(rows)


@pytest.mark.parametrize("kind", ["osp", "ssp"])
def test_libcosim_runs_the_exported_system_like_the_jacobi_master(fmu_dir: Path,
                                                                  tmp_path: Path,
                                                                  kind: str) -> None:
    """libcosim's fixed-step algorithm steps all simulators from the outputs of the previous
    step, i.e. this project's Jacobi ordering; it agrees with it to rounding."""
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    if kind == "osp":
        path = export_osp(tmp_path / "osp", fmu_dir / "Plate.fmu",
                          fmu_dir / "ControllerVVEC.fmu", PARAMS, STEP, STOP)
        assert (tmp_path / "osp" / "Plate.fmu").exists()
        execution = CosimExecution.from_osp_config_file(str(path.parent))
    else:
        path = export_ssp(tmp_path / "smartplate.ssp", fmu_dir / "Plate.fmu",
                          fmu_dir / "ControllerVVEC.fmu", PARAMS, STEP, STOP)
        execution = CosimExecution.from_ssp_file(str(path))
    got = libcosim_run(execution, int(round(STOP / STEP)))
    reference = master(fmu_dir, "jacobi")[1:]
    scale = np.abs(reference).max(axis=0)
    assert np.all(np.abs(got - reference) <= 1e-12 * scale)
    # ... and differs from the Gauss-Seidel ordering by the one-step delay.
    assert not np.allclose(got, master(fmu_dir, "gauss-seidel")[1:], rtol=1e-6)


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="counts threads in /proc")
def test_libcosim_steps_the_exported_ssp_in_as_many_worker_threads_as_it_says(
        fmu_dir: Path, tmp_path: Path) -> None:
    """The SSD's numWorkerThreads reaches libcosim: by default (0) it steps the FMUs in the
    calling thread and starts no thread; 1 starts one (libcosim's own default is one fewer
    than the cores, and it never starts more)."""
    pytest.importorskip("libcosimpy")
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    counts = {0: 0, 1: 1} if (os.cpu_count() or 1) >= 2 else {0: 0}
    for requested, started in counts.items():
        kwargs = {} if requested == 0 else {"worker_threads": requested}
        path = export_ssp(tmp_path / f"w{requested}.ssp", fmu_dir / "Plate.fmu",
                          fmu_dir / "ControllerVVEC.fmu", step=STEP, stop_time=STOP, **kwargs)
        with zipfile.ZipFile(path) as archive:
            assert f'numWorkerThreads="{requested}"' in archive.read(
                "SystemStructure.ssd").decode()
        before = len(os.listdir("/proc/self/task"))
        execution = CosimExecution.from_ssp_file(str(path))
        assert execution.step(3)
        assert len(os.listdir("/proc/self/task")) - before == started
        del execution


@pytest.mark.parametrize("bad", [-1, 1.5, True, "2"])
def test_export_refuses_a_bad_worker_thread_count(fmu_dir: Path, tmp_path: Path,
                                                  bad: object) -> None:
    with pytest.raises(ConfigurationError, match="worker_threads must be None or an integer"):
        export_ssp(tmp_path / "x.ssp", fmu_dir / "Plate.fmu", fmu_dir / "ControllerDVF.fmu",
                   worker_threads=bad)  # type: ignore[arg-type]
    assert not (tmp_path / "x.ssp").exists()


def test_export_refuses_unknown_parameters(fmu_dir: Path, tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError, match="unknown parameter 'bogus'"):
        export_ssp(tmp_path / "x.ssp", fmu_dir / "Plate.fmu", fmu_dir / "ControllerDVF.fmu",
                   ["bogus=1"])


@pytest.mark.parametrize(("setting", "message"), [
    ("plate.E=-1", "parameter 'E' must be in [1e+06, 1e+13] Pa"),
    ("plate.max_phase_step=1e-300", "parameter 'max_phase_step' must be in [0.001, 1] rad"),
    ("plate.a=0.3", "patch_x[2]"),  # a rule between parameters: checked at initialization
])
def test_export_checks_values_in_the_fmus_before_writing(fmu_dir: Path, tmp_path: Path,
                                                        setting: str, message: str) -> None:
    for export, target in ((export_ssp, tmp_path / "x.ssp"), (export_osp, tmp_path / "osp")):
        with pytest.raises(ConfigurationError) as err:
            export(target, fmu_dir / "Plate.fmu", fmu_dir / "ControllerDVF.fmu", [setting])
        assert message in str(err.value) and "Plate.fmu" in str(err.value)
        assert not target.exists()
    with pytest.raises(ConfigurationError) as err:
        export_ssp_and_osp(tmp_path / "both.ssp", tmp_path / "both_osp", fmu_dir / "Plate.fmu",
                           fmu_dir / "ControllerDVF.fmu", [setting])
    assert message in str(err.value) and "Plate.fmu" in str(err.value)
    assert not (tmp_path / "both.ssp").exists() and not (tmp_path / "both_osp").exists()


def test_cli_export_instantiates_each_fmu_once(fmu_dir: Path, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """One check of the values in the real FMUs serves both files; what it refused before it
    still refuses, before either file exists."""
    instantiated: list[str] = []

    class CountingInstance(FmuInstance):
        def __init__(self, path: str | Path, name: str | None = None,
                     logging_on: bool = False) -> None:
            super().__init__(path, name, logging_on)
            instantiated.append(Path(path).name)

    monkeypatch.setattr(cosim.master, "FmuInstance", CountingInstance)
    args = ["export", "--controller", "ppf", "--fmus", str(fmu_dir), "--out", str(tmp_path),
            "--set", "g=0.4", "--quiet"]
    assert cli(args) == 0
    assert sorted(instantiated) == ["ControllerPPF.fmu", "Plate.fmu"]
    assert (tmp_path / "SmartPlate_ppf.ssp").exists()
    assert (tmp_path / "osp_ppf" / "OspSystemStructure.xml").exists()
    refused = tmp_path / "refused"
    instantiated.clear()
    assert cli([*args[:5], "--out", str(refused), "--set", "plate.E=-1", "--quiet"]) == 2
    assert sorted(instantiated) == ["ControllerPPF.fmu", "Plate.fmu"]  # once each, as a run
    assert not refused.exists()


def test_cli_export(fmu_dir: Path, tmp_path: Path,
                    capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["export", "--controller", "ppf", "--fmus", str(fmu_dir), "--out",
                str(tmp_path), "--set", "g=0.4", "--quiet"]) == 0
    assert (tmp_path / "SmartPlate_ppf.ssp").exists()
    printed = capsys.readouterr().out
    assert "Jacobi" in printed and "--ordering jacobi" in printed and "parameters.ssv" in printed
    osp = (tmp_path / "osp_ppf" / "OspSystemStructure.xml").read_text()
    assert 'variable="g"' in osp and "ControllerPPF.fmu" in osp
    with zipfile.ZipFile(tmp_path / "SmartPlate_ppf.ssp") as package:
        assert 'numWorkerThreads="0"' in package.read("SystemStructure.ssd").decode()


def test_cli_export_asks_libcosim_for_the_worker_threads_given(
        fmu_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert cli(["export", "--controller", "dvf", "--fmus", str(fmu_dir), "--out",
                str(tmp_path), "--worker-threads", "3", "--quiet"]) == 0
    with zipfile.ZipFile(tmp_path / "SmartPlate_dvf.ssp") as package:
        assert 'numWorkerThreads="3"' in package.read("SystemStructure.ssd").decode()
    with pytest.raises(SystemExit):
        cli(["export", "--fmus", str(fmu_dir), "--out", str(tmp_path / "x"),
             "--worker-threads", "-1"])
    assert "--worker-threads: must be an integer >= 0 (got '-1')" in capsys.readouterr().err


def test_the_fmus_python_leaves_out_what_crashes_a_c_hosts_teardown() -> None:
    """The FMUs' Python, every built-in law made and stepped at its defaults and with the
    spillover protections, never imports scipy's _uarray (scipy.fft, scipy.signal and
    scipy.optimize load it): at the embedded interpreter's finalization, when a C host unloads
    the FMU, its teardown crashed the plain C host below in about one run of four."""
    code = """
import sys
import numpy as np
from fmu_controller import make_controller
from fmu_controller.registry import CONTROLLERS
import fmu_controller.controller_fmu, fmu_plate.plate_fmu
settings = [{}, {"sensor_lowpass_hz": 300.0}, {"observer_modes": 6}]
for name in CONTROLLERS:
    for extra in settings:
        law = make_controller(name, **extra)
        for k in range(3):
            law.step(k * 1e-4, 1e-4, np.full(2, 0.01 * k))
print(sorted(m for m in sys.modules if m.startswith(("scipy.fft", "scipy.signal",
                                                     "scipy.optimize", "scipy._lib._uarray"))))
"""
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            check=True, timeout=300)
    assert result.stdout.strip() == "[]", result.stdout


def test_plain_c_master_runs_plate_and_controller(fmu_dir: Path, tmp_path: Path) -> None:
    """Both FMUs in one plain C process (no Python in the host, no PYTHON*/LD_* variables),
    Gauss-Seidel, against this project's master."""
    exe = compile_c_host("fmi2_closed_loop", tmp_path)
    arguments, refs = closed_loop_arguments(fmu_dir / "Plate.fmu", fmu_dir / "ControllerVVEC.fmu",
                                            tmp_path, STEP, int(round(STOP / STEP)),
                                            ["q[1]", "qd[1]"])
    settings = [f"p:{refs['plate']['pulse_F']}=20", f"p:{refs['plate']['pulse_T']}=0.02",
                f"c:{refs['ctrl']['K_ds']}=200", f"c:{refs['ctrl']['zeta[1]']}=0.01",
                f"p:{refs['plate']['zeta[1]']}=0.01"]
    args = [str(exe), *arguments, *settings]
    result = subprocess.run(args, env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path)},
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    table = np.loadtxt(result.stdout.splitlines())
    # The C host sets Reals only: the Real part of PARAMS.
    reference = master(fmu_dir, "gauss-seidel", PARAMS[:5])[1:, :2]
    scale = np.abs(reference).max(axis=0)
    assert np.all(np.abs(table[:, 1:] - reference) <= 1e-12 * scale)


ECOS_RUNNER = """
import sys
import numpy as np
from ecospy import EcosSimulation, EcosSimulationStructure

plate, ctrl, step, steps, out = sys.argv[1:6]
params = {"plate::pulse_F": 20.0, "plate::pulse_T": 0.02, "ctrl::K_ds": 200.0,
          "plate::zeta[1]": 0.01, "ctrl::zeta[1]": 0.01, "plate::inplane": 0,
          "ctrl::fat_mapping": 1}
with EcosSimulationStructure() as structure:
    structure.add_model("plate", plate)
    structure.add_model("ctrl", ctrl)
    for k in (1, 2):
        structure.make_real_connection(f"plate::v_sens[{k}]", f"ctrl::v_sens[{k}]")
        structure.make_real_connection(f"ctrl::v_act[{k}]", f"plate::v_act[{k}]")
    structure.add_parameter_set("initial", params)  # ecos applies one set per run
    with EcosSimulation(structure=structure, step_size=float(step)) as sim:
        sim.init(parameter_set="initial")
        rows = []
        for _ in range(int(steps)):
            sim.step()
            rows.append([sim.get_real(f"{name}") for name in
                         ("plate::q[1]", "plate::qd[1]", "ctrl::v_act[1]")])
        sim.terminate()
np.savetxt(out, np.array(rows), fmt="%.17g")
"""


def test_ecos_runs_the_exported_fmus_like_the_jacobi_master(fmu_dir: Path,
                                                             tmp_path: Path) -> None:
    """ecos (ecospy) needs libtbb on the library path before it is imported (the tbb wheel
    puts it in the environment's lib/), so it runs in a process of its own. It ignores FMI 2.0
    Enumerations: it gets the export's copies, whose options are Integers."""
    if importlib.util.find_spec("ecospy") is None:  # importing it here would need libtbb
        pytest.skip("ecospy is not installed")
    osp = export_osp(tmp_path / "osp", fmu_dir / "Plate.fmu", fmu_dir / "ControllerVVEC.fmu",
                     PARAMS, STEP, STOP).parent
    out = tmp_path / "ecos.txt"
    env = {**os.environ, "LD_LIBRARY_PATH": str(Path(sys.prefix) / "lib")}
    result = subprocess.run([sys.executable, "-c", ECOS_RUNNER, str(osp / "Plate.fmu"),
                             str(osp / "ControllerVVEC.fmu"), repr(STEP),
                             str(int(round(STOP / STEP))), str(out)],
                            env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert "No variable named" not in result.stdout + result.stderr  # every value applied
    got = np.loadtxt(out)
    reference = master(fmu_dir, "jacobi")[1:]
    scale = np.abs(reference).max(axis=0)
    assert np.all(np.abs(got - reference) <= 1e-12 * scale)


def test_export_refuses_what_a_run_refuses(fmu_dir: Path, tmp_path: Path) -> None:
    """Times a run would refuse, a plate and controller that do not fit, and two FMUs with one
    file name are refused before either file is written."""
    from cosim.build import build_fmu, plate_recipe
    from cosim.system import structure_for

    plate, dvf = fmu_dir / "Plate.fmu", fmu_dir / "ControllerDVF.fmu"
    three_patches = build_fmu(plate_recipe(structure_for(2, 3)), tmp_path / "three")
    named_plate = tmp_path / "named" / "Plate.fmu"
    named_plate.parent.mkdir()
    shutil.copy2(dvf, named_plate)
    cases = [((plate, dvf), {"stop_time": 0.0}, "stop"),
             ((plate, dvf), {"stop_time": -1.0}, "stop"),
             ((plate, dvf), {"step": 0.0}, "step"),
             ((plate, dvf), {"step": 0.5, "stop_time": 0.1}, "step"),
             ((plate, dvf), {"step": 3e-4, "stop_time": 0.001}, "multiple"),
             ((three_patches, dvf), {}, "v_sens"),
             ((plate, named_plate), {}, "has the plate's file name Plate.fmu")]
    for (plate_fmu, ctrl_fmu), times, message in cases:
        ssp, osp = tmp_path / "x.ssp", tmp_path / "osp"
        with pytest.raises(ConfigurationError) as err:
            export_ssp_and_osp(ssp, osp, plate_fmu, ctrl_fmu, **times)
        assert message in str(err.value), (times, str(err.value))
        assert not ssp.exists() and not osp.exists()


@pytest.mark.slow  # builds an FMU with pythonfmu's own tool chain
def test_export_of_a_plain_pythonfmu_controller_says_c_hosts_need_libpython(
        fmu_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from pythonfmu.builder import FmuBuilder

    script = tmp_path / "plain_gain.py"
    script.write_text(
        "from pythonfmu import Fmi2Causality, Fmi2Slave, Real\n\n"
        "class PlainGain(Fmi2Slave):\n"
        "    def __init__(self, **kwargs):\n"
        "        super().__init__(**kwargs)\n"
        "        self.v_sens = [0.0, 0.0]\n"
        "        self.v_act = [0.0, 0.0]\n"
        "        for k in range(2):\n"
        "            self.register_variable(Real(f'v_sens[{k + 1}]', causality="
        "Fmi2Causality.input, getter=lambda k=k: self.v_sens[k], "
        "setter=lambda v, k=k: self.v_sens.__setitem__(k, v)))\n"
        "            self.register_variable(Real(f'v_act[{k + 1}]', causality="
        "Fmi2Causality.output, getter=lambda k=k: self.v_act[k]))\n\n"
        "    def do_step(self, t, h):\n"
        "        self.v_act = [-0.0 * v for v in self.v_sens]\n"
        "        return True\n")
    plain = Path(FmuBuilder.build_FMU(script, dest=tmp_path))
    assert cli(["export", "--controller", str(plain), "--fmus", str(fmu_dir), "--out",
                str(tmp_path / "out"), "--scenario", "impulse", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "PlainGain.fmu is a plain pythonfmu FMU: C hosts" in err and "LD_PRELOAD" in err
    assert cli(["export", "--controller", "dvf", "--fmus", str(fmu_dir), "--out",
                str(tmp_path / "own"), "--scenario", "impulse", "--quiet"]) == 0
    assert "pythonfmu" not in capsys.readouterr().err  # the project's own FMUs load anywhere
