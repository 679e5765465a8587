"""Shared fixtures: the paper's plate and a square plate for published comparisons."""

from __future__ import annotations

import fcntl
import os
import shutil
from pathlib import Path

import pytest
from threadpoolctl import threadpool_limits

from fmu_plate import PlateModel, PlateParams

from helpers.tables import RECORDED_TABLES

# The tests' matrices are tiny, so BLAS threads only contend for the cores; and a loaded FMU caps
# them at one for the whole process anyway, so cap them from the start: the same numerics
# whatever the order of the tests. Subprocesses (the FMUs' own checks) are not affected.
threadpool_limits(limits=1, user_api="blas")


@pytest.fixture(scope="session")
def paper_plate() -> PlateModel:
    return PlateModel(PlateParams())


@pytest.fixture(scope="session", autouse=True)
def compile_cache(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> Path:
    """The compile cache of this test run (fronts and standalone binaries), shared by its
    workers and subprocesses: a user's own cache is neither read nor written."""
    base = tmp_path_factory.getbasetemp()
    folder = (base if worker_id == "master" else base.parent) / "compile-cache"
    os.environ["SMARTPLATE_COMPILE_CACHE"] = str(folder)
    return folder


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> Path:
    """Every FMU of the project with the default structure, in a folder of this process's own:
    built once per test run (the xdist workers copy the first one's build: the same FMUs, and
    what a test adds to its folder stays its worker's)."""
    from cosim.build import build_all

    out = tmp_path_factory.mktemp("fmus")
    if worker_id == "master":  # (not under xdist: nothing to share)
        build_all(out, log=lambda _msg: None)
        return out
    shared = tmp_path_factory.getbasetemp().parent / "fmus-built-once"  # this run's workers'
    with open(f"{shared}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # (released when the file closes)
        done = shared / ".complete"
        if not done.exists():
            shutil.rmtree(shared, ignore_errors=True)  # (a build cut short by a crash)
            build_all(shared, log=lambda _msg: None)
            done.touch()
    shutil.copytree(shared, out, dirs_exist_ok=True, ignore=shutil.ignore_patterns(".complete"))
    return out


@pytest.fixture(scope="session")
def plate_fmu(fmu_dir: Path) -> Path:
    return fmu_dir / "Plate.fmu"


@pytest.fixture(scope="session")
def standalone_dir(fmu_dir: Path) -> Path:
    """The standalone FMUs of ``fmu_dir`` (``cosim build --standalone``), once per session."""
    from cosim.build import STANDALONE_FOLDER, build_standalone_all

    build_standalone_all(fmu_dir, log=lambda _msg: None)
    return fmu_dir / STANDALONE_FOLDER


@pytest.fixture(scope="session")
def standalone_plate(standalone_dir: Path) -> Path:
    return standalone_dir / "Plate.fmu"


@pytest.fixture(scope="session")
def c_host(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The plain C host of tests/c_host, compiled against the standard FMI 2.0 headers."""
    from helpers.c_hosts import compile_c_host

    return compile_c_host("fmi2_host", tmp_path_factory.mktemp("c_host"))


# Tiers, as markers derived from what a test uses (so they cannot drift): `pytest -m pure` runs
# the physics and control laws without FMI, `-m fmu` the built FMUs in-process and in hosts,
# `-m cli` the command line, `-m cluster` the dask studies, `-m docs` the documentation site.
# Each test is in exactly one tier.
TIERS = ("pure", "fmu", "cli", "cluster", "docs")
_FMU_FIXTURES = {"fmu_dir", "plate_fmu", "c_host", "standalone_dir", "standalone_plate"}
_CLI_MODULES = {"test_cli", "test_cli_robustness"}


def tier_of(item: pytest.Item) -> str:
    names = set(getattr(item, "fixturenames", ()))
    module = item.module.__name__.rsplit(".", 1)[-1] if item.module else ""
    if module == "test_docs":
        return "docs"
    if "cluster" in names or module == "test_study":
        return "cluster"
    if module in _CLI_MODULES or "_cli" in item.name or "cli_" in item.name:
        return "cli"
    if names & _FMU_FIXTURES:
        return "fmu"
    return "pure"


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        item.add_marker(tier_of(item))


# The suite runs on pytest-xdist workers (pyproject's addopts): a table recorded in a worker
# travels to the controller, which prints the summary.
def pytest_sessionfinish(session: pytest.Session) -> None:
    workeroutput = getattr(session.config, "workeroutput", None)
    if workeroutput is not None:
        workeroutput["recorded_tables"] = [[title, list(lines)] for title, lines in
                                           RECORDED_TABLES]


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node: object, error: object) -> None:
    for title, lines in getattr(node, "workeroutput", {}).get("recorded_tables", []):
        RECORDED_TABLES.append((title, lines))


def pytest_terminal_summary(terminalreporter: pytest.TerminalReporter) -> None:
    for title, lines in RECORDED_TABLES:
        terminalreporter.section(title)
        for line in lines:
            terminalreporter.write_line(line)
