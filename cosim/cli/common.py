"""What every command family of ``cosim`` shares: the parser's error style, option types, the
common and simulation options, and the record of the signals that stop a run.
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import tempfile
from pathlib import Path

from ..actuation import Amplifier
from ..build import DEFAULT_FMUS, DEFAULT_FMUS_TEXT
from ..master import ConfigurationError
from ..scenarios import SCENARIOS, Scenario
from ..system import GAUSS_SEIDEL, JACOBI

# Signals received (SIGINT, SIGTERM): a run they stop is reported as interrupted.
signals: list[int] = []
FORCE_QUIT_SIGNALS = 3  # the third signal ends the process at once, cleanup or not


def interrupt(signum: int, _frame: object) -> None:
    """The first signal interrupts the work; a second one only is noted, so the cleanup it
    starts (saving finished runs, freeing FMUs, removing their extraction folders) completes;
    a third ends the process at once.
    """
    signals.append(signum)
    if len(signals) >= FORCE_QUIT_SIGNALS:
        os._exit(130)
    if len(signals) == 1:
        raise KeyboardInterrupt


class Parser(argparse.ArgumentParser):
    """Usage errors as one line on stderr, exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        print(f"{self.prog}: error: {message} (see {self.prog} --help)", file=sys.stderr)
        sys.exit(2)


def finite_float(text: str) -> float:
    """A finite number for an option (argparse type)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return value


def writable_folder(out: Path) -> None:
    """Raise ConfigurationError unless ``out`` can be created and written, before a run."""
    try:
        out.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=out, prefix=".cosim-write-check-") as probe:
            probe.write(b"x")
            probe.flush()
    except OSError as exc:
        raise ConfigurationError(f"--out {out}: cannot write results there "
                                 f"({exc.strerror or exc})") from exc


def signal_name() -> str:
    """The name of the first signal received (SIGINT when none was)."""
    return signal.Signals(signals[0]).name if signals else "SIGINT"


def plate_modes_option(p: argparse.ArgumentParser) -> None:
    """--plate-modes: the truth plate's mode count, independent of the controllers'."""
    p.add_argument("--plate-modes", type=int, default=None, metavar="N",
                   help="run against a plate with the N lowest modes (the truth), whatever "
                        "modes the controllers were designed on (their nominal model); built "
                        "into FMUS/truth-plates/ the first time (default: FMUS/Plate.fmu)")


def common_options(p: argparse.ArgumentParser, out: str) -> None:
    """--fmus, --out, --quiet."""
    p.add_argument("--fmus", default=str(DEFAULT_FMUS),
                   help="folder of the FMUs, built there if missing or built from other "
                        "sources (default: "
                        f"{DEFAULT_FMUS_TEXT})")
    p.add_argument("--out", default=out, help=f"output folder (default: {out})")
    p.add_argument("--quiet", action="store_true", help="no progress bar or messages")


def sensor_path_options(p: argparse.ArgumentParser, seeding: str) -> None:
    """--sensor-noise and --delay: the sensor path between plate and controller."""
    p.add_argument("--sensor-noise", type=finite_float, default=0.0, metavar="V_RMS",
                   help="Gaussian white noise on every sensor voltage the controller reads, in "
                        f"V RMS, {seeding} (default 0: none)")
    p.add_argument("--delay", type=int, default=0, metavar="STEPS",
                   help="measurement delay between plate and controller, in communication "
                        "steps, shorter than the runs (default 0)")


def amplifier_options(p: argparse.ArgumentParser) -> None:
    """--amp-bandwidth, --amp-current and --amp-field: the drive between controller and plate."""
    p.add_argument("--amp-bandwidth", type=finite_float, default=math.inf, metavar="HZ",
                   help="the voltage amplifier's -3 dB corner (first order) between the "
                        "controller's v_act and the patches, in Hz (default: none)")
    p.add_argument("--amp-current", type=finite_float, default=math.inf, metavar="A",
                   help="the amplifier's current limit per channel in A: into the patch "
                        "capacitance it limits the slew rate to I / C_p (default: none)")
    p.add_argument("--amp-field", default=None, metavar="MIN:MAX",
                   help="the piezo layers' field limits in V/m, against and along the poling, "
                        "e.g. -0.35e6:2e6 (depolarisation below MIN); the drive stays within "
                        "MIN h_p and MAX h_p (default: none)")


def amplifier_from_args(args: argparse.Namespace) -> Amplifier | None:
    """The amplifier the options describe (None: the ideal voltage source)."""
    low, high = -math.inf, math.inf
    field = getattr(args, "amp_field", None)
    if field is not None:
        try:
            low_text, high_text = field.split(":")
            low, high = float(low_text), float(high_text)
        except ValueError:
            raise ConfigurationError(f"--amp-field {field!r}: give MIN:MAX in V/m, e.g. "
                                     "-0.35e6:2e6") from None
    try:
        amplifier = Amplifier(getattr(args, "amp_bandwidth", math.inf),
                              getattr(args, "amp_current", math.inf), high, low)
    except ValueError as exc:
        raise ConfigurationError(f"--amp-bandwidth / --amp-current / --amp-field: {exc}") \
            from None
    return amplifier if amplifier.active else None


def scenario_from_args(args: argparse.Namespace) -> Scenario:
    """The run's scenario, its load mismatched by --period-error / --frequency-drift."""
    try:
        return SCENARIOS[args.scenario].mismatched(getattr(args, "period_error", None),
                                                   getattr(args, "frequency_drift", None))
    except ValueError as exc:
        raise ConfigurationError(f"--period-error / --frequency-drift: {exc}") from None


def simulation_options(p: argparse.ArgumentParser) -> None:
    """The options of a run: scenario, parameters, time, ordering, limits, logging."""
    p.add_argument("--scenario", default="paper", choices=sorted(SCENARIOS),
                   help="load case: " + "; ".join(f"{s.name}: {s.description}"
                                                  for s in SCENARIOS.values()))
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="parameter on every FMU that has NAME; plate.NAME=VALUE or "
                        "ctrl.NAME=VALUE for one, LAW.NAME=VALUE for one controller's run "
                        "(repeatable), e.g. --set K_ds=150 --set plate.nonlinear=false "
                        "--set vvec.Q_eta=3e4. On a periodic scenario (sine, periodic) "
                        "the laws with a period (FAT, resonant) get period=<the scenario's "
                        "period> unless period, "
                        "fat_window or fat_mapping is set. 'cosim parameters [--controller NAME]' "
                        "lists every parameter with its unit and range")
    p.add_argument("--params", action="append", default=[], metavar="FILE",
                   help="a parameter file of cosim tune (tuned.json): its law's tuned gains, "
                        "set before --set (repeatable, one per law)")
    plate_modes_option(p)
    p.add_argument("--stop-time", type=finite_float, default=None,
                   help="simulated time in s (default: the scenario's)")
    p.add_argument("--step", type=finite_float, default=1e-4,
                   help="communication step in s (default 1e-4)")
    p.add_argument("--ordering", default=GAUSS_SEIDEL, choices=[GAUSS_SEIDEL, JACOBI],
                   help="Gauss-Seidel: controller then plate, zero delay (default); Jacobi: "
                        "both from the previous outputs, one step of delay")
    p.add_argument("--leave", action="append", default=[], metavar="INPUT",
                   help="leave an unconnected input at its start value (plate f_ext is "
                        "always left or driven by the scenario)")
    p.add_argument("--period-error", type=finite_float, default=None, metavar="FRACTION",
                   help="the load's period is the scenario's times (1 + FRACTION), while the "
                        "controllers keep the scenario's period (e.g. 0.01: 1 %% longer; sine "
                        "and periodic only)")
    p.add_argument("--frequency-drift", type=finite_float, default=None, metavar="PER_S",
                   help="the load's frequencies drift as f (1 + PER_S t) (sine and periodic "
                        "only)")
    sensor_path_options(p, "seeded (--noise-seed)")
    amplifier_options(p)
    p.add_argument("--noise-seed", type=int, default=0, metavar="N",
                   help="seed of the sensor noise (default 0)")
    p.add_argument("--timeout", type=finite_float, default=None, metavar="S",
                   help="seconds of wall time per run; a run still going then stops with "
                        "its results so far (checked between steps; default: no limit)")
    p.add_argument("--fmu-log", action="store_true",
                   help="turn the FMUs' logging on: a pythonfmu FMU from elsewhere forwards "
                        "its messages (a failure's traceback included) only then")
