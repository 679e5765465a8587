"""What a study's rows say: summaries (median and 5th/95th percentiles), the plots, the
self-contained ``report.html`` and the scorecard table.
"""

from __future__ import annotations

import base64
import html
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from ..locate import OPEN_LOOP
from ..plotting import pyplot
from .table import METRICS, STATUS_DIVERGED, STATUS_OK


# ---- tables ----
def summarize(runs: pd.DataFrame, metrics: Sequence[str] = METRICS) -> pd.DataFrame:
    """Per controller and scenario (and truth plate, in a study with several:
    ``plate_modes``): runs, failures, median and 5th/95th percentile of each metric over the
    runs that succeeded.
    """
    rows = []  # ordered as the runs first appear (run_sweep orders them as planned)
    keys = ["scenario", *_case_keys(runs), "controller"]
    for values, group in runs.groupby(keys, sort=False):
        ok = group[group["status"] == STATUS_OK]
        row: dict[str, Any] = dict(zip(keys, values, strict=True))
        row = {"controller": row.pop("controller"), **row, "runs": len(group),
               "failed": int((group["status"] != STATUS_OK).sum()),
               "diverged": int((group["status"] == STATUS_DIVERGED).sum())}
        for metric in metrics:
            values = ok[metric].to_numpy(dtype=float)
            values = values[~np.isnan(values)]
            for label, q in (("median", 50), ("p05", 5), ("p95", 95)):
                row[f"{metric}_{label}"] = _percentile(values, q)
        rows.append(row)
    table = pd.DataFrame(rows)
    if table.empty:
        return table
    case = list(zip(*(table[k] for k in keys[:-1]), strict=True))
    case_rank = {c: i for i, c in enumerate(dict.fromkeys(
        zip(*(runs[k] for k in keys[:-1]), strict=True)))}
    controller_rank = {name: i for i, name in enumerate(dict.fromkeys(runs["controller"]))}
    controller_rank[OPEN_LOOP] = -1
    rank = [(case_rank[k], controller_rank[c])
            for k, c in zip(case, table["controller"], strict=True)]
    return table.iloc[sorted(range(len(rank)), key=rank.__getitem__)].reset_index(drop=True)


def _case_keys(runs: pd.DataFrame) -> list[str]:
    """What besides the scenario sets a case apart: the robustness battery's row, or the truth
    plate in a study against several.
    """
    return ["condition"] if "condition" in runs else \
        ["plate_modes"] if "plate_modes" in runs else []


def _percentile(values: np.ndarray, q: float) -> float:
    """Linear-interpolation percentile that keeps inf (a run that never settles) meaningful."""
    if not values.size:
        return math.nan
    if np.isfinite(values).all():
        return float(np.percentile(values, q))
    low = float(np.percentile(values, q, method="lower"))
    high = float(np.percentile(values, q, method="higher"))
    if low == high or math.isfinite(low) and math.isfinite(high):
        return float(np.percentile(values, q)) if math.isfinite(low + high) else low
    return high if math.isinf(high) and high > 0 else low


def summary_text(summary: pd.DataFrame) -> str:
    """A compact fixed-width summary: medians with the 5-95 % range of the attenuation."""
    if summary.empty:
        return "no runs"
    view = pd.DataFrame({
        "scenario": summary["scenario"],
        **({"condition": summary["condition"]} if "condition" in summary else {}),
        **({"plate modes": summary["plate_modes"]} if "plate_modes" in summary else {}),
        "controller": summary["controller"],
        "runs": summary["runs"], "failed": summary["failed"],
        "diverged": summary["diverged"],
        "atten. dB (median)": summary["attenuation_db_median"].round(1),
        "atten. dB (5-95 %)": [f"{a:.1f} .. {b:.1f}" for a, b in
                               zip(summary["attenuation_db_p05"], summary["attenuation_db_p95"],
                                   strict=True)],
        "settling s": summary["settling_s_median"].round(3),
        "peak V": summary["peak_v_median"].round(0),
        "RMS V": summary["rms_v_median"].round(1),
        **({"budget used": [f"{100 * u:.0f} %" if u == u else "-"
                            for u in summary["budget_use"]]} if "budget_use" in summary else {}),
        **({"flag": summary["budget_flag"].fillna("")} if "budget_flag" in summary else {})})
    return view.to_string(index=False)


# ---- plots and the report ----
_LABELS = {"attenuation_db": "attenuation [dB]", "settling_s": "settling time [s]",
           "peak_v": "peak patch voltage [V]", "rms_v": "RMS patch voltage [V]"}


def _plot_distributions(runs: pd.DataFrame, out: Path) -> list[Path]:
    plt = pyplot()

    ok = runs[runs["status"] == STATUS_OK]
    scenarios = list(dict.fromkeys(runs["scenario"]))
    controllers = [c for c in dict.fromkeys(runs["controller"]) if c != OPEN_LOOP]
    written = []
    for metric in METRICS:
        panels = [s for s in scenarios
                  if np.isfinite(ok[ok["scenario"] == s][metric].to_numpy(float)).any()]
        if not panels or not controllers:
            continue
        cols = min(4, len(panels))
        rows = math.ceil(len(panels) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols + 0.4, 2.7 * rows + 0.5),
                                 squeeze=False)
        _margins(fig, left=0.55, bottom=0.65, top=0.55, wspace=0.3, hspace=0.55)
        for ax, scenario in zip(axes.flat, panels, strict=False):
            data, names = [], []
            for c in controllers:
                values = ok[(ok["scenario"] == scenario) & (ok["controller"] == c)][metric]
                values = values.to_numpy(float)
                values = values[np.isfinite(values)]
                if values.size:
                    data.append(values)
                    names.append(c)
            if data:
                ax.boxplot(data, showfliers=True, widths=0.6)
                ax.set_xticks(range(1, len(names) + 1), names, rotation=30, fontsize=8)
            ax.set_title(scenario, fontsize=9)
            ax.grid(True, axis="y", alpha=0.3)
            ax.tick_params(axis="y", labelsize=8)
        for ax in list(axes.flat)[len(panels):]:
            ax.set_visible(False)
        fig.suptitle(f"{_LABELS[metric]} per controller and scenario", fontsize=10)
        path = out / f"box_{metric}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def _plot_against_parameters(runs: pd.DataFrame, out: Path, varied: Sequence[str]) -> list[Path]:
    plt = pyplot()

    ok = runs[runs["status"] == STATUS_OK]
    controllers = [c for c in dict.fromkeys(runs["controller"]) if c != OPEN_LOOP]
    scenarios = list(dict.fromkeys(runs["scenario"]))
    written = []
    for name in varied:
        if name not in ok or not np.isfinite(ok[name].to_numpy(float)).any() or not controllers:
            continue
        metrics = ["attenuation_db", "peak_v"]
        fig, axes = plt.subplots(len(metrics), len(scenarios),
                                 figsize=(3.0 * len(scenarios) + 1.2, 2.5 * len(metrics) + 0.5),
                                 squeeze=False, sharex=True)
        _margins(fig, left=0.9, bottom=0.6, top=0.55, wspace=0.35, hspace=0.25)
        for j, scenario in enumerate(scenarios):
            part = ok[ok["scenario"] == scenario]
            for i, metric in enumerate(metrics):
                ax = axes[i, j]
                for c in controllers:
                    sel = part[part["controller"] == c]
                    ax.plot(sel[name], sel[metric], "o", ms=3, alpha=0.75, label=c)
                if i == 0:
                    ax.set_title(scenario, fontsize=9)
                if j == 0:
                    ax.set_ylabel(_LABELS[metric], fontsize=8)
                if i == len(metrics) - 1:
                    ax.set_xlabel(name, fontsize=8)
                ax.grid(True, alpha=0.3)
                ax.tick_params(labelsize=7)
        axes[0, -1].legend(fontsize=7, loc="best")
        fig.suptitle(f"metrics against {name}", fontsize=10)
        path = out / f"vs_{_safe(name)}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        written.append(path)
    return written


def _margins(fig: Any, left: float, bottom: float, top: float, wspace: float,
             hspace: float) -> None:
    """Fixed margins in inches (a layout engine costs seconds on figures with many axes)."""
    width, height = fig.get_size_inches()
    fig.subplots_adjust(left=left / width, right=1 - 0.15 / width, bottom=bottom / height,
                        top=1 - top / height, wspace=wspace, hspace=hspace)


def _safe(name: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_")


def write_report(runs: pd.DataFrame, out: Path | str, varied: Sequence[str],
                 title: str = "Controller study", definition: dict[str, Any] | None = None,
                 extra_tables: dict[str, pd.DataFrame] | None = None) -> Path:
    """Box plots per metric, metrics against each varied parameter, and ``report.html``: one
    self-contained page (images inlined) with the plots, the summary and the failures.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    _write_parquet(runs, out)
    cases = runs
    if "condition" in runs:  # the plots' panels: each scenario in each battery row
        cases = runs.assign(scenario=[f"{s}, {c}" for s, c in
                                      zip(runs["scenario"], runs["condition"], strict=True)])
    elif "plate_modes" in runs:  # each scenario against each truth plate
        cases = runs.assign(scenario=[f"{s}, {int(m)} modes" for s, m in
                                      zip(runs["scenario"], runs["plate_modes"], strict=True)])
    images = _plot_distributions(cases, out) + _plot_against_parameters(cases, out, varied)
    summary = summarize(runs)
    failures = runs[runs["status"] != STATUS_OK][
        ["controller", "scenario", *_case_keys(runs), "sample", "error"]]
    parts = [f"<h1>{html.escape(title)}</h1>",
             f"<p>{len(runs)} runs, {int((runs['status'] != STATUS_OK).sum())} failed. Metrics: "
             "attenuation of the RMS modal amplitude against the open loop of the same "
             "scenario and sample (dB, negative is better), settling time to 5 % of the open "
             "loop's peak (free-decay scenarios), peak and RMS actuator voltage.</p>"]
    if definition:
        parts.append("<h2>Definition</h2><table>" + "".join(
            f"<tr><th>{html.escape(k)}</th><td>{html.escape(str(v))}</td></tr>"
            for k, v in definition.items()) + "</table>")
    for name, table in (extra_tables or {}).items():
        parts.append(f"<h2>{html.escape(name)}</h2>" + table.to_html(index=False,
                                                                      float_format=_fmt))
    parts.append("<h2>Summary (median, 5th and 95th percentile)</h2>"
                 + summary.to_html(index=False, float_format=_fmt))
    for image in images:
        encoded = base64.b64encode(image.read_bytes()).decode()
        parts.append(f'<h2>{html.escape(image.stem)}</h2><img alt="{html.escape(image.stem)}" '
                     f'src="data:image/png;base64,{encoded}">')
    parts.append("<h2>Failures</h2>" + (failures.to_html(index=False) if len(failures)
                                          else "<p>none</p>"))
    page = ("<!DOCTYPE html><html><head><meta charset='utf-8'><title>" + html.escape(title)
            + "</title><style>body{font-family:sans-serif;margin:2em;max-width:1400px}"
            "table{border-collapse:collapse;font-size:12px;margin-bottom:1em}"
            "td,th{border:1px solid #bbb;padding:2px 6px;text-align:right}"
            "img{max-width:100%}</style></head><body>" + "\n".join(parts) + "</body></html>")
    path = out / "report.html"
    path.write_text(page)
    return path


def _fmt(value: float) -> str:
    return f"{value:.4g}"


def _write_parquet(runs: pd.DataFrame, out: Path) -> Path | None:
    """``runs.parquet`` beside runs.csv when pyarrow is installed."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return None
    path = out / "runs.parquet"
    runs.to_parquet(path, index=False)
    return path


# ---- the scorecard ----
def scorecard(runs: pd.DataFrame) -> pd.DataFrame:
    """One row per controller and scenario: runs, failures, median and 5th/95th percentiles."""
    return summarize(runs)
