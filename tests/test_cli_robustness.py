"""The CLI never loses work: --out checked before the run, atomic result files, SIGTERM like
SIGINT (partial results, an 'interrupted' message, temporary folders removed), and every user
error one line on stderr with exit status 2 (usage, configuration) or 1 (a failed run)."""

from __future__ import annotations

import errno
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from cosim.results import Results, write_csv

ROOT = Path(__file__).resolve().parent.parent


def cosim(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "cosim", *args], capture_output=True,
                          text=True, timeout=300, cwd=ROOT, env=env)


def one_line_error(result: subprocess.CompletedProcess[str], status: int, text: str) -> None:
    assert result.returncode == status, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr, result.stderr
    assert text in lines[0], lines[0]


def me_only_copy(fmu: Path, target: Path) -> Path:
    """A copy of an FMU whose model description offers Model Exchange only."""
    with zipfile.ZipFile(fmu) as src, zipfile.ZipFile(target, "w") as dst:
        for name in src.namelist():
            data = src.read(name)
            if name == "modelDescription.xml":
                text = data.decode()
                ident = re.search(r'<CoSimulation[^>]*modelIdentifier="([^"]+)"', text)
                assert ident is not None
                text = re.sub(r"<CoSimulation[^>]*/>",
                              f'<ModelExchange modelIdentifier="{ident.group(1)}"/>', text)
                data = text.encode()
            dst.writestr(name, data)
    return target


@pytest.mark.slow  # seven fresh cosim processes
def test_user_errors_are_one_line_with_status_2(fmu_dir: Path, tmp_path: Path) -> None:
    run = ["run", "--fmus", str(fmu_dir), "--quiet", "--stop-time", "0.01"]
    one_line_error(cosim(*run, "--controller", "dvf", "--stop-time", "nan",
                         "--out", str(tmp_path / "a")), 2, "not a finite number")
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    one_line_error(cosim(*run, "--controller", "dvf", "--out", str(blocker / "out")), 2,
                   "cannot write results there")
    one_line_error(cosim(*run, "--controller", "dvf", "--out", "/dev/full"), 2,
                   "cannot write results there")
    not_zip = tmp_path / "garbage.fmu"
    not_zip.write_bytes(b"this is not a zip archive")
    one_line_error(cosim(*run, "--controller", str(not_zip), "--out", str(tmp_path / "b")), 2,
                   "is not a readable FMU")
    corrupt = tmp_path / "corrupt.fmu"
    corrupt.write_bytes((fmu_dir / "ControllerDVF.fmu").read_bytes()[:5000])
    one_line_error(cosim(*run, "--controller", str(corrupt), "--out", str(tmp_path / "c")), 2,
                   "is not a readable FMU")
    me_only = me_only_copy(fmu_dir / "ControllerDVF.fmu", tmp_path / "me.fmu")
    one_line_error(cosim(*run, "--controller", str(me_only), "--out", str(tmp_path / "d")), 2,
                   "has no Co-Simulation interface")
    assert not (tmp_path / "a").exists() and not (tmp_path / "b" / "dvf.csv").exists()


def test_run_labels_are_unique_by_one_rule_checked_before_anything_runs(
        fmu_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """A label names a result file and LABEL.NAME settings: reserved labels, two controllers
    with one label, repeated or empty names and unknown controllers are refused before the
    open loop runs."""
    from cosim.cli import main as cli

    dvf = fmu_dir / "ControllerDVF.fmu"
    copies = {}
    for where in ("open-loop.fmu", "Plate.fmu", "a/dvf.fmu", "a/Twin.fmu", "b/twin.fmu"):
        copies[where] = tmp_path / where
        copies[where].parent.mkdir(exist_ok=True)
        shutil.copy2(dvf, copies[where])
    out = tmp_path / "out"
    cases = [([str(copies["open-loop.fmu"])], "label 'open-loop' is reserved"),
             ([str(copies["Plate.fmu"])], "label 'Plate' is reserved"),
             (["dvf", str(copies["a/dvf.fmu"])], "would both be labelled 'dvf'"),
             ([str(copies["a/Twin.fmu"]), str(copies["b/twin.fmu"])],
              "would both be labelled 'twin'"),
             (["dvf", "dvf"], "dvf is given twice"),
             (["dvf", ""], "without empty entries"),
             (["dvf", "dfv"], "--controller 'dfv': not one of")]
    for names, message in cases:
        code = cli(["compare", "--controllers", ",".join(names), "--fmus", str(fmu_dir),
                    "--out", str(out), "--stop-time", "0.01", "--quiet"])
        err = capsys.readouterr().err
        assert code == 2 and message in err and len(err.strip().splitlines()) == 1, (names, err)
        assert not out.exists(), names  # nothing ran, not even the open loop


def long_run_in_progress(fmu_dir: Path,
                         tmp_path: Path) -> tuple[subprocess.Popen[str], Path, Path]:
    """`cosim run --controller dvf` of 30 s in a subprocess, a second into its controlled run
    (open loop done), with its own TMPDIR; returns the process, --out and that TMPDIR."""
    out, tmp = tmp_path / "out", tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp)}
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "run", "--controller", "dvf",
                             "--fmus", str(fmu_dir), "--out", str(out), "--stop-time", "30"],
                            cwd=ROOT, env=env, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    line = proc.stderr.readline()
    # The controlled run starts after its pre-run warnings (computed from the linear loop).
    while line and "warning: dvf:" not in line:
        line = proc.stderr.readline()
    time.sleep(1.0)  # well into the run (30 s simulated take at least 2.7 s of stepping)
    return proc, out, tmp


@pytest.mark.slow  # a real run, stopped by a signal
def test_sigterm_saves_partial_results_and_says_it_was_interrupted(fmu_dir: Path,
                                                                  tmp_path: Path) -> None:
    proc, out, tmp = long_run_in_progress(fmu_dir, tmp_path)
    proc.send_signal(signal.SIGTERM)
    rest = proc.stderr.read()
    assert proc.wait(timeout=120) == 130, rest
    assert "interrupted by SIGTERM at t = " in rest and "failed_run.csv" in rest
    assert "failed" not in rest.replace("failed_run.csv", ""), "no FMU is blamed"
    data = np.loadtxt(out / "failed_run.csv", delimiter=",", skiprows=1)
    assert 1 < len(data) < 300_001 and data[-1, 0] < 30.0
    assert list(tmp.iterdir()) == [], "temporary folders are removed"
    assert "the finished runs (open-loop) are in" in rest
    assert np.loadtxt(out / "open-loop.csv", delimiter=",", skiprows=1).shape[0] == 300_001


@pytest.mark.slow  # a real run, stopped by two signals in a row
def test_a_second_signal_does_not_cut_the_cleanup_short(fmu_dir: Path, tmp_path: Path) -> None:
    proc, out, tmp = long_run_in_progress(fmu_dir, tmp_path)
    proc.send_signal(signal.SIGTERM)
    time.sleep(0.01)
    proc.send_signal(signal.SIGTERM)  # as an impatient user or a batch system does
    rest = proc.stderr.read()
    assert proc.wait(timeout=120) == 130, rest
    assert "interrupted by SIGTERM" in rest and "Traceback" not in rest
    assert (out / "open-loop.csv").exists() and (out / "failed_run.csv").exists()
    assert list(tmp.iterdir()) == [], "temporary folders are removed"


def test_ctrl_c_that_python_could_only_report_while_importing_still_interrupts() -> None:
    """A SIGINT inside a callback of the import machinery reaches Python's unraisable hook
    ("Exception ignored in ...", a traceback) and the import goes on: the command ends
    interrupted, in one line, instead of printing that and running."""
    code = ("import sys, types\n"
            "import cosim.console as console\n"
            "def command_line():\n"
            "    sys.unraisablehook(types.SimpleNamespace(exc_type=KeyboardInterrupt,\n"
            "        exc_value=KeyboardInterrupt(), exc_traceback=None,\n"
            "        err_msg='Exception ignored in', object=None))\n"
            "    return lambda: print('ran')\n"
            "console._command_line = command_line\n"
            "sys.exit(console.main())\n")
    result = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True,
                            text=True, timeout=60)
    assert (result.returncode, result.stderr, result.stdout) == (130, "interrupted\n", "")


def test_ctrl_c_while_the_command_starts_is_one_line_without_a_traceback() -> None:
    proc = subprocess.Popen([sys.executable, "-m", "cosim", "validate", "--fmus", "/nowhere"],
                            cwd=ROOT, stderr=subprocess.PIPE, text=True)
    time.sleep(0.15)  # inside the imports of numpy, scipy, fmpy
    proc.send_signal(signal.SIGINT)
    err = proc.communicate(timeout=60)[1]
    assert "Traceback" not in err, err
    if "no FMUs in /nowhere" in err:  # the signal came after the command had finished: its
        # own status, or Python, already exiting, ended by the signal (the default handler)
        assert proc.returncode in (2, 130, -signal.SIGINT), err
    else:
        assert proc.returncode == 130 and err == "interrupted\n", err


def run_interrupted_in(function: str, fmu_dir: Path, out: Path,
                       monkeypatch: pytest.MonkeyPatch,
                       capsys: pytest.CaptureFixture[str]) -> tuple[int, str]:
    """``cosim run`` (dvf) with a Ctrl-C raised where the command calls ``function``: its exit
    status and what it wrote on stderr."""
    import cosim.cli
    import cosim.cli.run_commands

    def interrupted(*_args: object, **_kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(cosim.cli.run_commands, function, interrupted)
    code = cosim.cli.main(["run", "--controller", "dvf", "--fmus", str(fmu_dir), "--out",
                           str(out), "--stop-time", "0.05", "--quiet"])
    return code, capsys.readouterr().err


def test_a_signal_before_a_run_started_keeps_the_finished_runs(
        fmu_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    """Interrupted in the pre-run advice of the second run (or while its FMUs load), the
    command saves the open loop that had finished and says so."""
    out = tmp_path / "out"
    code, err = run_interrupted_in("run_warnings", fmu_dir, out, monkeypatch, capsys)
    assert code == 130
    assert "before every run had finished; the finished runs (open-loop) are in" in err
    assert (out / "open-loop.csv").exists() and not (out / "dvf.csv").exists()


def test_a_signal_while_the_metrics_are_computed_keeps_every_run(
        fmu_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    code, err = run_interrupted_in("run_metrics", fmu_dir, out, monkeypatch, capsys)
    assert code == 130 and "Traceback" not in err
    assert "while computing or writing the metrics and figures; the finished runs " \
           "(open-loop, dvf) are in" in err, err
    assert (out / "open-loop.csv").exists() and (out / "dvf.csv").exists()


def test_result_files_are_written_atomically(tmp_path: Path,
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "run.csv"
    results = Results(time=np.array([0.0, 1.0]), columns={"plate.q[1]": np.array([1.0, 2.0])},
                      units={"plate.q[1]": "m"})
    write_csv(results, path)
    complete = path.read_text()

    def disk_full(stream: object, *args: object, **kwargs: object) -> None:
        stream.write("time,plate.q[1] [m]\n0,")  # type: ignore[attr-defined]
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savetxt", disk_full)
    with pytest.raises(OSError):
        write_csv(results, path)
    assert path.read_text() == complete, "the complete older file is kept"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv"], "no partial file left"


def test_concurrent_writers_of_one_result_file_never_share_a_partial_file(
        tmp_path: Path) -> None:
    """Two runs into one --out write the same file names: each writes its own partial file,
    and the file is whole, the last complete one."""
    from cosim.results import atomic_path

    path = tmp_path / "metrics.json"
    with atomic_path(path) as first, atomic_path(path) as second:
        assert first != second
        first.write_text("first")
        second.write_text("second")
    assert path.read_text() == "first"  # renamed last (the outer context exits last)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["metrics.json"]


def test_a_lost_connection_is_not_reported_as_a_failed_write(
        fmu_dir: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    import cosim.cli.study_commands
    from cosim.cli import main as cli

    def lost(*_args: object, **_kwargs: object) -> None:
        raise OSError("Timed out trying to connect to tcp://127.0.0.1:8786 after 30 s")

    monkeypatch.setattr(cosim.cli.study_commands, "run_sweep", lost)
    assert cli(["sweep", "--controllers", "dvf", "--fmus", str(fmu_dir), "--out",
                str(tmp_path), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert "Timed out trying to connect" in err and "not written" not in err
    assert len(err.strip().splitlines()) == 1
