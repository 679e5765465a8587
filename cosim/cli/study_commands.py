"""``cosim sweep`` and ``cosim score``: the command-line face of ``cosim.study``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fmu_controller.registry import CONTROLLERS

from ..scenarios import SCENARIOS
from ..study import (
    BATTERY_SAMPLES,
    BATTERY_SEED,
    BATTERY_VARIATIONS,
    MAX_RUNS,
    ROBUSTNESS_BATTERY,
    SweepSpec,
    battery_scenarios,
    run_sweep,
    score,
    summary_text,
)
from ..system import GAUSS_SEIDEL, JACOBI, ConfigurationError
from ..tune import read_params
from .common import common_options, sensor_path_options
from .tune_command import params_gains


def _params_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", action="append", default=[], metavar="FILE",
                   help="a parameter file of cosim tune: its law's tuned gains in every "
                        "scenario of the study (repeatable, one per law)")


def _cluster_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="start a dask LocalCluster of N single-threaded worker processes "
                        "(default: the number of cores)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="use this running dask scheduler and its workers instead")
    sensor_path_options(p, "seeded per sample")
    p.add_argument("--run-timeout", type=float, default=None, metavar="S",
                   help="seconds of wall time per run; a run still going then is a failed "
                        "row (checked between steps; default: no limit)")
    p.add_argument("--max-runs", type=int, default=MAX_RUNS, metavar="N",
                   help=f"refuse a study of more runs than this before planning it (default "
                        f"{MAX_RUNS:,})")


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``sweep`` and ``score`` to the cosim command line."""
    sweep = sub.add_parser(
        "sweep", help="controllers x scenarios x parameter samples on dask.distributed",
        description="Runs the cartesian product of controllers, scenarios and parameter samples "
        "(plus the open loop of every scenario and sample, the reference of the metrics) on a "
        "dask cluster. One row per run is appended to OUT/runs.csv as runs finish (and "
        "OUT/runs.parquet is written at the end if pyarrow is installed); rerunning the same "
        "command with the same --out resumes. Writes box plots per metric, metrics against "
        "each varied parameter and OUT/report.html.")
    sweep.add_argument("--controllers", default=",".join(CONTROLLERS),
                       help="comma-separated law names or FMU paths (default: every built-in "
                            "law)")
    sweep.add_argument("--scenarios", default="paper",
                       help="comma-separated scenarios (default paper): "
                            + ", ".join(SCENARIOS))
    sweep.add_argument("--vary", action="append", default=[], metavar="NAME=SPREAD",
                       help="a varied parameter (repeatable): plate.E=10%% is uniform within "
                            "+-10 %% of the nominal value, plate.zeta[1]=0.002:0.02 uniform in "
                            "an absolute range; plate.NAME varies the plate only (model "
                            "uncertainty: the controller keeps its nominal model); "
                            "scenario.period_error=-0.02:0.02 and scenario.frequency_drift "
                            "vary the load of sine and periodic, not what the controllers "
                            "are told")
    sweep.add_argument("--plate-modes", default=None, metavar="N1,N2,...",
                       help="run every case against plates with the N lowest modes each (the "
                            "truths, e.g. 2,6,12,24), whatever modes the controllers were "
                            "designed on; built into FMUS/truth-plates/ the first time "
                            "(default: FMUS/Plate.fmu)")
    sweep.add_argument("--samples", type=int, default=None, metavar="N",
                       help="random samples (default 16 with --vary, else 1); with --grid, "
                            "levels per parameter (default 3)")
    sweep.add_argument("--seed", type=int, default=0,
                       help="seed of the samples and of the sensor noise (default 0)")
    sweep.add_argument("--grid", action="store_true",
                       help="full factorial of --samples evenly spaced levels per parameter "
                            "instead of random samples")
    sweep.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                       help="fixed parameter, as in cosim run (repeatable); "
                            "scenario.period_error=0.01 fixes the load's mismatch")
    sweep.add_argument("--stop-time", type=float, default=None,
                       help="simulated time in s (default: each scenario's)")
    sweep.add_argument("--step", type=float, default=1e-4,
                       help="communication step in s (default 1e-4)")
    sweep.add_argument("--ordering", default=GAUSS_SEIDEL, choices=[GAUSS_SEIDEL, JACOBI])
    _params_option(sweep)
    _cluster_options(sweep)
    common_options(sweep, "out/sweep")
    sweep.set_defaults(func=cmd_sweep)

    score_parser = sub.add_parser(
        "score", help="scorecard of a controller against the built-in baselines",
        description="Runs a fixed battery, the disturbance library ("
        + ", ".join(battery_scenarios()) + ") x a seeded Monte Carlo of plant uncertainty ("
        + ", ".join(BATTERY_VARIATIONS) + f"; {BATTERY_SAMPLES} samples, seed {BATTERY_SEED}), "
        "for the given controller, every built-in law and the open loop. Writes "
        "DIR/scorecard.csv (one row per controller and scenario: median, 5th and 95th "
        "percentile of each metric, failures), DIR/runs.csv and DIR/report.html.")
    score_parser.add_argument("--controller", required=True, metavar="NAME|PATH",
                              help="a built-in law or any FMU with inputs v_sens[k] and outputs "
                                   "v_act[k]")
    score_parser.add_argument("--samples", type=int, default=BATTERY_SAMPLES, metavar="N",
                              help=f"Monte Carlo samples of the plant (default {BATTERY_SAMPLES})")
    score_parser.add_argument("--seed", type=int, default=BATTERY_SEED,
                              help=f"seed of the Monte Carlo (default {BATTERY_SEED})")
    score_parser.add_argument("--stop-time", type=float, default=None,
                              help="shorten every scenario to this time in s, for a quick check "
                                   "(default: each scenario's own)")
    score_parser.add_argument("--step", type=float, default=1e-4,
                              help="communication step in s (default 1e-4)")
    score_parser.add_argument("--plate-modes", default=None, metavar="N1,N2,...",
                              help="score against truth plates of the N lowest modes each "
                                   "(e.g. 12,24; default: FMUS/Plate.fmu): whether each law "
                                   "stays stable against modes its design model lacks")
    score_parser.add_argument("--scenarios", default=None,
                              help="comma-separated scenarios instead of the battery's, e.g. "
                                   "low-voltage (the battery's plant variations stay)")
    score_parser.add_argument("--robustness", action="store_true",
                              help="run the battery once per row of the robustness battery: "
                                   + "; ".join(c.describe() for c in ROBUSTNESS_BATTERY)
                                   .replace("%", "%%")
                                   + " (not with --plate-modes or --sensor-noise)")
    score_parser.add_argument("--budget-peak-v", type=float, default=0.0, metavar="V",
                              help="equal effort: tune every built-in law to this peak voltage "
                                   "on each scenario first (cosim tune, its scorecard gains), "
                                   "then score it with v_max = V; the scorecard says how much "
                                   "of the budget each law uses")
    score_parser.add_argument("--budget-rms-v", type=float, default=0.0, metavar="V",
                              help="the same with an RMS voltage budget (a penalty above it)")
    score_parser.add_argument("--controller-gains", default="", metavar="NAME[=LOW:HIGH],...",
                              help="with a budget and a controller FMU from elsewhere: tune "
                                   "these of its parameters too, as the built-in laws are "
                                   "(default: it runs at its own settings; either way its "
                                   "patches are held within the peak budget by the drive)")
    score_parser.add_argument("--tune-generations", type=int, default=4, metavar="N",
                              help="generations of each tuning at a budget (default 4)")
    _params_option(score_parser)
    _cluster_options(score_parser)
    common_options(score_parser, "out/score")
    score_parser.set_defaults(func=cmd_score)


def _progress(args: argparse.Namespace) -> bool | None:
    return False if args.quiet else None


def cmd_sweep(args: argparse.Namespace) -> int:
    try:
        samples = args.samples if args.samples is not None else \
            (1 if not args.vary else 3 if args.grid else 16)
        spec = SweepSpec(controllers=args.controllers,
                         scenarios=args.scenarios,
                         fixed=args.set, vary=args.vary, samples=samples, seed=args.seed,
                         grid=args.grid, stop_time=args.stop_time, step=args.step,
                         ordering=args.ordering, sensor_noise=args.sensor_noise,
                         delay=args.delay, fmu_dir=Path(args.fmus),
                         run_timeout=args.run_timeout, max_runs=args.max_runs,
                         plate_modes=_mode_counts(args.plate_modes))
        tuned = params_gains(args.params, list(spec.controllers))
        if tuned:
            spec.law_gains = {scenario: tuned for scenario in spec.scenarios}
        result = run_sweep(spec, Path(args.out), workers=args.workers,
                           scheduler=args.scheduler, progress=_progress(args))
    except ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(summary_text(result.summary()))
    print(f"{result.computed} runs computed, {result.skipped} already done, "
          f"{result.failed} failed; results and report.html in {result.out}")
    return 0


def _mode_counts(text: str | None) -> list[int] | None:
    """'2,6,12' -> [2, 6, 12] (--plate-modes of a sweep)."""
    if text is None:
        return None
    try:
        return [int(part) for part in text.split(",")]
    except ValueError:
        raise ConfigurationError(f"--plate-modes {text!r}: a comma-separated list of mode "
                                 "counts, e.g. 2,6,12") from None


def cmd_score(args: argparse.Namespace) -> int:
    try:
        card, result = score(args.controller, Path(args.out), samples=args.samples,
                             run_timeout=args.run_timeout, max_runs=args.max_runs,
                             seed=args.seed, stop_time=args.stop_time, step=args.step,
                             sensor_noise=args.sensor_noise, delay=args.delay,
                             fmu_dir=Path(args.fmus), workers=args.workers,
                             scheduler=args.scheduler, progress=_progress(args),
                             scenarios=None if args.scenarios is None else
                             args.scenarios.split(","),
                             plate_modes=_mode_counts(args.plate_modes),
                             conditions=ROBUSTNESS_BATTERY if args.robustness else None,
                             budget_peak_v=args.budget_peak_v, budget_rms_v=args.budget_rms_v,
                             tune_generations=args.tune_generations,
                             params=[read_params(path) for path in args.params],
                             controller_gains=[g for g in args.controller_gains.split(",")
                                               if g])
    except ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(summary_text(card))
    print(f"{result.computed} runs computed, {result.skipped} already done, "
          f"{result.failed} failed; scorecard.csv and report.html in {result.out}")
    return 0
