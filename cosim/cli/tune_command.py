"""``cosim tune``: a built-in law's gains tuned on a scenario at a voltage budget
(``cosim.tune``), and ``--params FILE``, the tuned gains given to run, compare and export.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from ..build import DEFAULT_FMUS_TEXT
from ..system import ConfigurationError
from ..tune import TuneSpec, budget_rails, read_params, tune
from .common import finite_float


def _assignments(texts: Sequence[str], option: str) -> dict[str, float]:
    """NAME=VALUE texts as numbers (a law's gains)."""
    out = {}
    for text in texts:
        name, sep, value = (part.strip() for part in text.partition("="))
        try:
            if not sep or not name:
                raise ValueError
            out[name] = float(value)
        except ValueError:
            raise ConfigurationError(f"{option} {text!r} must look like NAME=NUMBER") from None
    return out


def cmd_tune(args: argparse.Namespace) -> int:
    try:
        spec = TuneSpec(args.controller, [g for g in args.gains.split(",") if g],
                        scenario=args.scenario, fixed=_assignments(args.set, "--set"),
                        start=_assignments(args.start, "--start"),
                        budget_peak_v=args.budget_peak_v, budget_rms_v=args.budget_rms_v,
                        plate_modes=args.plate_modes, period_error=args.period_error,
                        generations=args.generations, population=args.population,
                        seed=args.seed, step=args.step, fmu_dir=args.fmus)
        result = tune(spec, Path(args.out), workers=args.workers, scheduler=args.scheduler)
    except (ConfigurationError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    best = result.best
    gains = ", ".join(f"{name} = {value:.6g}" for name, value in result.tuned_gains.items())
    print(f"{spec.law} on {spec.scenario}: {gains}: {best['attenuation_db']:.2f} dB, peak "
          f"{best['peak_v']:.0f} V, RMS {best['rms_v']:.0f} V ({len(result.evaluations)} "
          f"evaluations, {result.computed} computed now)")
    if spec.is_fmu:
        settings = " ".join(f"--set ctrl.{name}={value!r}"
                            for name, value in spec.controller_gains(result.tuned_gains).items())
        rails = budget_rails(spec.plate_fmu, spec.budget_peak_v)
        if rails is not None:  # the budget it was tuned at, as the drive's field limits
            settings += f" --amp-field={rails.field_min:g}:{rails.field_max:g}"
        print(f"its settings for run, compare or export: {settings}; evaluations.csv, "
              f"tuned.json and convergence.png in {result.out}")
    else:
        print(f"parameter file {result.out / 'tuned.json'} (give it to run, compare or export "
              f"with --params); evaluations.csv and convergence.png in {result.out}")
    return 0


def settings_with_params(args: argparse.Namespace, controllers: Sequence[str],
                         one: bool = False) -> list[str]:
    """``args.set`` with the parameter files' gains first (``LAW.NAME=VALUE``, or
    ``ctrl.NAME=VALUE`` for ``one`` controller; --set, after them, wins).
    """
    out: list[str] = []
    for law, gains in params_gains(getattr(args, "params", []), controllers).items():
        prefix = "ctrl" if one else law
        out += [f"{prefix}.{name}={value!r}" for name, value in gains.items()]
    return out + list(args.set)


def params_gains(paths: Sequence[str], controllers: Sequence[str]) -> dict[str, dict[str, Any]]:
    """law -> gains of the parameter files (of a run, or of a study: every scenario gets
    them); a file of a law that is not among ``controllers`` is refused.
    """
    out: dict[str, dict[str, Any]] = {}
    for path in paths:
        law, gains = read_params(path)
        if law not in controllers:
            raise ConfigurationError(f"--params {path} tunes {law}, which is not among the "
                                     f"controllers ({', '.join(controllers)})")
        out[law] = {**out.get(law, {}), **gains}
    return out


def add_commands(sub: argparse._SubParsersAction) -> None:
    from ..scenarios import SCENARIOS

    p = sub.add_parser(
        "tune", help="tune a built-in law's gains on a scenario at a voltage budget",
        description="Tunes the named gains of a built-in law to the lowest attenuation of the "
        "scenario's metric with scipy's differential evolution (the pure closed loop, "
        "identical to the co-simulation), every evaluation on dask workers in parallel. "
        "--budget-peak-v runs every evaluation with v_max at the budget; --budget-rms-v "
        "penalises RMS voltage above it; --plate-modes refuses gains unstable against a truth "
        "plate. Writes evaluations.csv (appended as each evaluation finishes: a second call "
        "with the same definition resumes), tuned.json (a parameter file for run, compare and "
        "export: --params) and convergence.png. A controller FMU from elsewhere is tuned in "
        "its parameters by co-simulating it with --fmus's Plate.fmu, its patches held within "
        "--budget-peak-v by the drive's rails (it has no v_max the budget could set).")
    p.add_argument("--controller", required=True,
                   help="a built-in law, e.g. dvf, ppf, vvec, or a controller FMU's path")
    p.add_argument("--gains", required=True, metavar="NAME[=LOW:HIGH],...",
                   help="the gains to tune, e.g. G_v or Lambda,Q_eta=1e3:1e5,fat_n=10:45 "
                        "(default range: a decade either side of the default, within the "
                        "gain's bounds; log-uniform for ranges of a decade or more)")
    p.add_argument("--scenario", default="sine", choices=sorted(SCENARIOS),
                   help="the scenario whose attenuation is minimised (default sine)")
    p.add_argument("--budget-peak-v", type=finite_float, default=0.0, metavar="V",
                   help="peak voltage budget: every evaluation runs with v_max = V")
    p.add_argument("--budget-rms-v", type=finite_float, default=0.0, metavar="V",
                   help="RMS voltage budget over the run (a penalty above it)")
    p.add_argument("--plate-modes", type=int, default=None, metavar="N",
                   help="refuse gains whose loop is unstable against a truth plate of N modes")
    p.add_argument("--period-error", type=finite_float, default=0.0, metavar="FRACTION",
                   help="tune against a load whose period is off by FRACTION")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a gain held at VALUE while the others are tuned (repeatable)")
    p.add_argument("--start", action="append", default=[], metavar="NAME=VALUE",
                   help="a starting point to include in the first generation (repeatable)")
    p.add_argument("--generations", type=int, default=8, help="at most this many generations "
                   "after the first (default 8)")
    p.add_argument("--population", type=int, default=8,
                   help="candidates per tuned gain per generation (default 8)")
    p.add_argument("--seed", type=int, default=0, help="the optimiser's seed (default 0)")
    p.add_argument("--step", type=finite_float, default=1e-4,
                   help="communication step in s (default 1e-4)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="dask LocalCluster of N worker processes (default: the number of "
                        "cores; 0: evaluate here, no cluster)")
    p.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                   help="use this running dask scheduler and its workers instead")
    p.add_argument("--fmus", default=None,
                   help="for a controller FMU: the folder of the plate FMU it is co-simulated "
                        f"with (default: {DEFAULT_FMUS_TEXT}; built if missing)")
    p.add_argument("--out", default="out/tune", help="output folder (default: out/tune)")
    p.set_defaults(func=cmd_tune)
