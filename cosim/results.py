"""Results of a run, result files, metrics tables and engineering plots.

``Results`` is what the master and the reference return: every output at the communication
points, with units and provenance.
"""

from __future__ import annotations

import json
import math
import os
import platform
import sys
import tempfile
from collections.abc import Collection, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from .actuation import AMPLIFIER
from .metrics import attenuation_db, rms, settling_time, window_mask
from .plotting import pyplot
from .scenarios import Scenario
from .system import CTRL, PLATE

# Where a run leaves the range in which its numbers mean anything: von Karman theory holds for
# deflections of a few plate thicknesses, and no amplifier or patch comes near 100 kV/mm, a
# hundred times the coercive field of soft PZT. The idealised actuators of high gains ask for
# more at the start of a large-amplitude run and then decay (reported, with the kV note), so
# the field counts only for voltages that grew ``DIVERGED_GROWTH`` times over the run. A run
# beyond either is reported as diverged, never as an attenuation.
DIVERGED_W_OVER_H = 10.0
DIVERGED_FIELD = 1e8  # V/m
DIVERGED_GROWTH = 10.0
# A loop that amplifies the vibration this much (dB against the open loop) while it asks for
# more than DIVERGED_FIELD has run away: a static instability whose growth the cubic stiffening
# holds below ten thicknesses, at once, so the field never grew over the run (``runaway``).
RUNAWAY_DB = 20.0


@dataclass
class Results:
    """Every output of every FMU at the communication points, plus provenance."""

    time: np.ndarray
    columns: dict[str, np.ndarray]  # "plate.q[1]" -> values
    units: dict[str, str]
    metadata: dict[str, Any] = field(default_factory=dict)
    completed: bool = True
    error: str | None = None

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def matrix(self, prefix: str, base: str) -> np.ndarray:
        """Columns prefix.base[1], prefix.base[2], ... as a (T, n) array."""
        cols = []
        k = 1
        while f"{prefix}.{base}[{k}]" in self.columns:
            cols.append(self.columns[f"{prefix}.{base}[{k}]"])
            k += 1
        return np.column_stack(cols) if cols else np.zeros((len(self.time), 0))


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """A temporary name beside ``path``, renamed to it only when writing succeeded: a failed or
    interrupted write (a full disk, a signal) never leaves a partial file under the real name,
    and an older complete file stays until the new one is complete. The name is unique, so
    concurrent writers of one file never write into each other's partial file (the last
    complete one wins).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".partial")
    os.close(handle)
    tmp = Path(name)
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def write_csv(results: Results, path: Path) -> Path:
    """CSV: one column per variable, header 'name [unit]', full double precision.

    fmpy.util.read_csv and pandas.read_csv read it as is.
    """
    names = ["time", *results.columns]
    header = ",".join(f"{n} [{results.units.get(n, '')}]" if results.units.get(n) else n
                      for n in names)
    table = np.column_stack([results.time, *results.columns.values()])
    with atomic_path(path) as tmp, open(tmp, "w") as stream:
        np.savetxt(stream, table, delimiter=",", header=header, comments="", fmt="%.17g")
        stream.flush()
        os.fsync(stream.fileno())  # the data is on disk before the rename makes it visible
    return path


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in ("numpy", "scipy", "fmpy", "pythonfmu", "smartplate-cosim"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            pass
    return out


def command_line() -> str:
    return " ".join([Path(sys.argv[0]).name, *sys.argv[1:]])


def divergence(results: Results) -> dict[str, Any] | None:
    """Where the run left the physically meaningful range (``DIVERGED_W_OVER_H`` plate
    thicknesses of modal amplitude, or a grown voltage beyond ``DIVERGED_FIELD`` in the
    patches), or None: the time, the
    growing mode (the one largest against the plate's thickness then) and the peaks. Needs the
    plate's ``h`` and ``patch_h`` in the metadata (the master records them when the plate FMU
    has them).
    """
    h, patch_h = results.metadata.get("plate_h"), results.metadata.get("patch_h")
    q, v = results.matrix(PLATE, "q"), results.matrix(CTRL, "v_act")
    beyond = np.zeros(len(results.time), dtype=bool)
    if h and q.size:
        beyond |= (np.abs(q) > DIVERGED_W_OVER_H * h).any(axis=1)
    if patch_h and v.size:
        envelope = np.abs(v).max(axis=1)
        tenth = max(1, len(envelope) // 10)
        late = envelope[-tenth:].max()
        # Grown since the first demand (above a microvolt), not since t = 0: a load may start
        # late in a run.
        demanding = np.flatnonzero(envelope > 1e-6)
        first = int(demanding[0]) if demanding.size else 0
        early = envelope[first:first + tenth].max()
        if late > DIVERGED_FIELD * patch_h and late > DIVERGED_GROWTH * early:
            beyond |= envelope > DIVERGED_FIELD * patch_h
    if not beyond.any():
        return None
    return _diverged_at(results, int(np.argmax(beyond)), q, v, h)


def runaway(results: Results, attenuation: float) -> dict[str, Any] | None:
    """Where a loop that amplifies the vibration by more than ``RUNAWAY_DB`` first asked for
    more than ``DIVERGED_FIELD``, or None: an unstable loop held by the cubic stiffening, which
    ``divergence`` does not see (the amplitude stays under ten thicknesses, and the voltage was
    there at once). A steady demand beyond the field with the vibration attenuated is not one.
    """
    patch_h = results.metadata.get("patch_h")
    v = results.matrix(CTRL, "v_act")
    if not patch_h or not v.size or not attenuation > RUNAWAY_DB:
        return None
    beyond = np.abs(v).max(axis=1) > DIVERGED_FIELD * patch_h
    if not beyond.any():
        return None
    return _diverged_at(results, int(np.argmax(beyond)), results.matrix(PLATE, "q"), v,
                        results.metadata.get("plate_h"))


def _diverged_at(results: Results, k: int, q: np.ndarray, v: np.ndarray,
                 h: float | None) -> dict[str, Any]:
    """The divergence record of a run that left the range at row k."""
    modes = results.metadata.get("modes") or []
    mode = int(np.argmax(np.abs(q[k]))) if q.size else None
    return {"time_s": float(results.time[k]),
            "mode": (list(modes[mode]) if mode is not None and mode < len(modes) else mode),
            "peak_w_over_h": float(np.abs(q[: k + 1]).max() / h) if h and q.size else None,
            "peak_voltage_V": float(np.abs(v[: k + 1]).max()) if v.size else 0.0}


def divergence_text(label: str, diverged: dict[str, Any]) -> str:
    """One line: which run diverged, when, in which mode, how far."""
    mode = diverged["mode"]
    parts = [f"{label} diverged at t = {diverged['time_s']:.4g} s"]
    if mode is not None:
        parts.append(f"growing mode {tuple(mode) if isinstance(mode, list) else mode}")
    if diverged["peak_w_over_h"] is not None:
        parts.append(f"modal amplitude {diverged['peak_w_over_h']:.3g} plate thicknesses")
    parts.append(f"actuators {diverged['peak_voltage_V']:.3g} V")
    return ", ".join(parts)


def run_metrics(results: Results, open_loop: Results | None, scenario: Scenario) -> dict:
    """Vibration metrics in the scenario's window; attenuation against the open loop. A run
    that diverged (``divergence``) gets ``diverged`` and no attenuation or settling time. The
    voltages are what the patches got: behind an amplifier its output (the controller's peak
    command is then ``peak_command_V``), else the commands.
    """
    diverged = divergence(results)
    if diverged is not None:
        q, v = results.matrix(PLATE, "q"), results.matrix(CTRL, "v_act")
        return {"diverged": diverged, "window_start_s": None, "rms_q_m": math.nan,
                "peak_q_m": float(np.abs(q).max()) if q.size else 0.0,
                "peak_voltage_V": float(np.abs(v).max()) if v.size else 0.0,
                "rms_voltage_V": math.nan, "attenuation_dB": None}
    t = results.time
    # A run shorter than the scenario's window is measured over its whole length.
    start = scenario.window_start if t[-1] > scenario.window_start else 0.0
    mask = window_mask(t, start)
    q = results.matrix(PLATE, "q")
    v = results.matrix(CTRL, "v_act")
    out: dict[str, Any] = {"window_start_s": start, "rms_q_m": rms(q[mask]),
                           "peak_q_m": float(np.abs(q).max()) if q.size else 0.0,
                           "peak_voltage_V": float(np.abs(v).max()) if v.size else 0.0,
                           "rms_voltage_V": rms(v[mask]) if v.size else 0.0}
    patches = results.matrix(AMPLIFIER, "v_act")
    if patches.size:  # behind a drive the effort is what reached the patches
        out["peak_command_V"] = out["peak_voltage_V"]
        out["peak_voltage_V"] = float(np.abs(patches).max())
        out["rms_voltage_V"] = rms(patches[mask])
    if open_loop is not None:
        q0 = open_loop.matrix(PLATE, "q")
        mask0 = window_mask(open_loop.time, start)
        out["attenuation_dB"] = attenuation_db(out["rms_q_m"], rms(q0[mask0]))
        ran_away = runaway(results, out["attenuation_dB"])
        if ran_away is not None:
            return {**out, "diverged": ran_away, "window_start_s": None, "rms_q_m": math.nan,
                    "rms_voltage_V": math.nan, "attenuation_dB": None}
        if scenario.settles:
            threshold = 0.05 * float(np.abs(q0[mask0]).max())
            out["settling_time_s"] = settling_time(t, q, threshold, start)
            out["open_loop_settling_time_s"] = settling_time(open_loop.time, q0, threshold,
                                                             start)
    return out


def metrics_table(rows: dict[str, dict], limited: Collection[str] | None = None) -> str:
    """A fixed-width table of run metrics, one row per run; ``limited``: the runs whose
    controller has a ``v_max`` parameter (None: all), the only ones the kV note advises.
    """
    lines = [f"{'run':<10}{'RMS q [m]':>12}{'atten. [dB]':>13}{'settling [s]':>14}"
             f"{'peak V':>11}{'RMS V':>10}"]
    for name, m in rows.items():
        if m.get("diverged"):
            lines.append(f"{name:<10}{'DIVERGED':>12}  {divergence_text(name, m['diverged'])}")
            continue
        settle = m.get("settling_time_s")
        lines.append(f"{name:<10}{m['rms_q_m']:>12.3e}{m.get('attenuation_dB', math.nan):>13.1f}"
                     f"{(settle if settle is not None else math.nan):>14.3f}"
                     f"{m['peak_voltage_V']:>11.0f}{m['rms_voltage_V']:>10.0f}")
    peak_name, peak = max(((n, m["peak_voltage_V"]) for n, m in rows.items()
                           if not m.get("diverged")), key=lambda item: item[1], default=("", 0.0))
    if peak > 1000:
        advice = (" (set v_max to model a real amplifier)"
                  if limited is None or peak_name in limited else "")
        lines.append(f"note: {peak_name} needs {peak / 1000:.1f} kV peak on the actuators with "
                     f"these gains and realistic PZT constants; nothing is rescaled{advice}.")
    return "\n".join(lines)


def write_run(out_dir: Path, runs: dict[str, Results], metrics: dict[str, dict],
              scenario: Scenario, extra: dict | None = None, write_csvs: bool = True) -> None:
    """CSV per run (unless written already, as each run finished), metrics.json with
    provenance, and the figures.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    for name, results in runs.items() if write_csvs else ():
        write_csv(results, out_dir / f"{name}.csv")
    record = {"command": command_line(), "scenario": scenario.name,  # extra may override
              "scenario_description": scenario.description, "versions": versions(),
              "runs": {name: {**r.metadata, "completed": r.completed, "error": r.error}
                       for name, r in runs.items()},
              "metrics": metrics, **(extra or {})}
    if scenario.period_error or scenario.frequency_drift:  # the load the controllers did not know
        record["load_mismatch"] = {"period_error": scenario.period_error,
                                   "frequency_drift": scenario.frequency_drift}
    with atomic_path(out_dir / "metrics.json") as tmp:
        tmp.write_text(json.dumps(record, indent=2, default=_jsonable))
    plot_runs(out_dir, runs, scenario)


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    if isinstance(value, np.generic):
        return value.item()
    return str(value)


def plot_runs(out_dir: Path, runs: dict[str, Results], scenario: Scenario) -> list[Path]:
    """The paper's Figs. 2-4: modal amplitudes, sensor voltages, actuator voltages."""
    plt = pyplot()

    figures = [("fig2_modal_amplitudes.png", "q", "modal amplitude", 1e6, "µm", PLATE),
               ("fig3_sensor_voltages.png", "v_sens", "sensor voltage", 1.0, "V", PLATE),
               ("fig4_actuator_voltages.png", "v_act", "actuator voltage", 1.0, "V", CTRL)]
    written = []
    for filename, base, label, scale, unit, prefix in figures:
        first = next(iter(runs.values()))
        n = max(r.matrix(prefix, base).shape[1] for r in runs.values())
        if n == 0:
            continue
        fig, axes = plt.subplots(n, 1, sharex=True, figsize=(9, 2.6 * n + 0.6),
                                 constrained_layout=True, squeeze=False)
        for i, ax in enumerate(axes[:, 0]):
            for name, results in runs.items():
                data = results.matrix(prefix, base)
                if data.shape[1] > i:
                    ax.plot(results.time, data[:, i] * scale, lw=0.9, label=name,
                            ls="--" if name == "open-loop" else "-")
            modes = first.metadata.get("modes") or []
            index_label = (f"mode {i + 1}" + (f" {tuple(modes[i])}" if i < len(modes) else "")
                           if base == "q" else f"patch {i + 1}")
            ax.set_ylabel(f"{label} {i + 1} [{unit}]")
            ax.set_title(f"{label}, {index_label}", fontsize=10)
            ax.grid(True, alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
        axes[-1, 0].set_xlabel("time [s]")
        fig.suptitle(f"{scenario.description}", fontsize=10)
        path = out_dir / filename
        try:
            with atomic_path(path) as tmp:
                fig.savefig(tmp, dpi=110, format="png")
        finally:
            plt.close(fig)
        written.append(path)
    return written
