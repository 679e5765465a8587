"""The study's table on disk (``OUT/runs.csv``): its columns and statuses, rows appended and
flushed one by one (``RowWriter``), put in the plan's order once a sweep ends
(``put_in_plan_order``), one sweep at a time (``sweep_lock``), read back (``load_runs``), and
which rows are no result (``no_result``).
"""

from __future__ import annotations

import contextlib
import csv
import math
import os
import re
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..system import (
    ConfigurationError,
)

METRICS = ("attenuation_db", "settling_s", "peak_v", "rms_v")
"""The metrics of a study row: attenuation of the RMS modal amplitude against the open loop
(dB), settling time to 5 % of the open loop's peak (s, scenarios with a free decay), peak and
RMS actuator voltage (V)."""
REFERENCE_COLUMNS = ("rms_q_m", "window_peak_q_m")
STATUS_OK, STATUS_FAILED = "ok", "failed"
STATUS_DIVERGED = "diverged"  # left the physically meaningful range (results.divergence)


TIMED_OUT = "timed out: "  # how the master's wall-time limit starts its error
HUNG = "hung: "  # how the watchdog's row starts its error
NOT_RUN = "not run: "  # a closed loop whose open-loop reference the watchdog stopped


def no_result(row: dict[str, Any]) -> bool:
    """A failed row that is no result of its run: stopped by --run-timeout or the watchdog, or
    not run because its open loop was; a resumed study runs it again.
    """
    error = str(row.get("error", ""))
    return row.get("status") == STATUS_FAILED and (
        error.startswith((HUNG, NOT_RUN)) or f"CoSimulationError: {TIMED_OUT}" in error)


def one_line(text: str) -> str:
    return re.sub(r"\s*\n\s*", " | ", text.strip())


# ---- the table on disk ----
def columns_for(varied: Sequence[str], truth_axis: bool = False,
                condition_axis: bool = False) -> list[str]:
    """The columns of runs.csv for these varied parameters; ``truth_axis``: the study runs
    against several truth plates (``plate_modes``, the modes of each run's plate);
    ``condition_axis``: once per row of a robustness battery (``condition``, its name).
    """
    return ["key", "controller", "scenario", *(["condition"] if condition_axis else []),
            *(["plate_modes"] if truth_axis else []), "sample",
            *varied, "status", "error", *METRICS, *REFERENCE_COLUMNS, "wall_s"]


def read_rows(path: Path) -> tuple[list[str], list[dict[str, str]]]:
    """Header and complete rows of a runs.csv (a line cut by a crash is skipped)."""
    if not path.exists():
        return [], []
    try:
        with path.open(newline="") as fh:
            reader = csv.reader(fh)
            header = next(reader, [])
            if header and not {"key", "status", "sample"} <= set(header):
                raise ConfigurationError(f"{path} is not a study's runs table (its header has "
                                         "no key, status and sample columns); use another "
                                         "--out")
            rows = [dict(zip(header, r, strict=True)) for r in reader
                    if len(r) == len(header) and r[header.index("status")] in (
                        STATUS_OK, STATUS_FAILED, STATUS_DIVERGED)
                    and r[header.index("sample")].isdigit()]
    except (UnicodeDecodeError, csv.Error) as exc:
        raise ConfigurationError(f"{path} is not a readable runs table ({exc}); use another "
                                 "--out") from None
    return header, rows


class RowWriter:
    """Appends rows to runs.csv, one flushed line each, so a crash loses no finished run."""

    def __init__(self, path: Path, columns: list[str]) -> None:
        self.path, self.columns = path, columns
        path.parent.mkdir(parents=True, exist_ok=True)
        if path.exists() and path.stat().st_size:
            data = path.read_bytes()
            if not data.endswith(b"\n"):  # a line cut by a crash: drop it before appending
                with path.open("r+b") as fh:
                    fh.truncate(data.rfind(b"\n") + 1)
        new = not path.exists() or path.stat().st_size == 0
        self._fh = path.open("a", newline="")
        self._writer = csv.DictWriter(self._fh, columns, extrasaction="ignore")
        if new:
            self._writer.writeheader()
            self._flush()

    def write(self, row: dict[str, Any]) -> None:
        self._writer.writerow({k: _cell(row.get(k, "")) for k in self.columns})
        self._flush()

    def _flush(self) -> None:
        self._fh.flush()
        os.fsync(self._fh.fileno())

    def close(self) -> None:
        self._fh.close()


def _cell(value: Any) -> Any:
    if isinstance(value, float | np.floating):
        return repr(float(value))  # full precision, inf and nan included
    if isinstance(value, str):
        return one_line(value)  # one line per row: a cut line is then a whole row
    return value


def put_in_plan_order(path: Path, order: dict[str, int]) -> bool:
    """Rewrite runs.csv with the plan's rows in the plan's order (``order``: key -> position),
    then the rows of other plans (history), as they were; the rows of one key keep their
    order, so the last still wins. Rows arrive in the order runs finish, which varies from one
    sweep to the next; sorted, the same study gives the same file. Written to a temporary file
    and renamed over runs.csv: a crash leaves one or the other whole, and a failure to write
    (a full disk) leaves runs.csv as it was, unsorted (False). Call it under ``sweep_lock``.
    """
    with path.open(newline="") as fh:
        header, *body = list(csv.reader(fh))
    key = header.index("key")
    later = len(order)

    def rank(i: int) -> tuple[int, int]:
        row = body[i]
        return (order.get(row[key], later) if len(row) == len(header) else later), i

    handle, staged = tempfile.mkstemp(prefix=f"{path.name}.", suffix=".sorting", dir=path.parent)
    try:
        with os.fdopen(handle, "w", newline="") as fh:
            writer = csv.writer(fh)
            writer.writerow(header)
            writer.writerows(body[i] for i in sorted(range(len(body)), key=rank))
            fh.flush()
            os.fsync(fh.fileno())
        shutil.copymode(path, staged)
        os.replace(staged, path)
    except OSError:
        Path(staged).unlink(missing_ok=True)
        return False
    return True


@contextlib.contextmanager
def sweep_lock(out: Path) -> Iterator[None]:
    """Held while a sweep reads and writes ``OUT/runs.csv`` (the lock file ``runs.csv.lock``):
    a second sweep into the same folder is refused at once, instead of appending to a file the
    first one's final rewrite replaces. Without fcntl (Windows) there is no lock.
    """
    out.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # pragma: no cover (not on Linux)
        yield
        return
    with open(out / "runs.csv.lock", "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise ConfigurationError(f"another sweep is writing to {out} (it holds "
                                     "runs.csv.lock); wait for it to end, or use another "
                                     "--out") from None
        yield


def load_runs(out: Path | str) -> pd.DataFrame:
    """``OUT/runs.csv`` as a DataFrame, one row per run (the last row of a key wins)."""
    path = Path(out) / "runs.csv"
    if not path.exists():
        raise FileNotFoundError(f"no study results at {path}")
    header, rows = read_rows(path)
    frame = pd.DataFrame(rows, columns=header)
    for name in header:
        if name not in ("key", "controller", "scenario", "condition", "status", "error"):
            frame[name] = pd.to_numeric(frame[name], errors="coerce")
    frame["sample"] = frame["sample"].astype(int)
    frame["error"] = frame["error"].fillna("")
    return frame.drop_duplicates("key", keep="last").reset_index(drop=True)


def typed_row(row: dict[str, str]) -> dict[str, Any]:
    """A row read back from runs.csv with its reference numbers as floats."""
    typed: dict[str, Any] = dict(row)
    for name in REFERENCE_COLUMNS:
        try:
            typed[name] = float(row.get(name, "nan") or "nan")
        except ValueError:
            typed[name] = math.nan
    return typed
