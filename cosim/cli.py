"""``cosim``: build, validate and run the smart-plate co-simulation from the command line."""

from __future__ import annotations

import argparse
import math
import os
import shlex
import signal
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from fmu_controller.registry import model_identifiers

from .build import BuildError, add_build_arguments, build_all, modes_arg
from .fmi import FmuFileError
from .locate import DEFAULT_FMUS, OPEN_LOOP, ensure_fmus, names_list, run_labels
from .master import ConfigurationError, CoSimulation, CoSimulationError
from .results import divergence, divergence_text, metrics_table, run_metrics, write_csv, write_run
from .scenarios import SCENARIOS, Scenario
from .system import GAUSS_SEIDEL, JACOBI, registered_law

# Signals received (SIGINT, SIGTERM): a run they stop is reported as interrupted.
_signals: list[int] = []
FORCE_QUIT_SIGNALS = 3  # the third signal ends the process at once, cleanup or not


def _interrupt(signum: int, _frame: object) -> None:
    """The first signal interrupts the work; a second one only is noted, so the cleanup it
    starts (saving finished runs, freeing FMUs, removing their extraction folders) completes;
    a third ends the process at once."""
    _signals.append(signum)
    if len(_signals) >= FORCE_QUIT_SIGNALS:
        os._exit(130)
    if len(_signals) == 1:
        raise KeyboardInterrupt


class _Parser(argparse.ArgumentParser):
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


def simulate(plate: Path, controller: Path | None, scenario: Scenario, settings: Sequence[str],
             stop_time: float, step: float, ordering: str, leave: Sequence[str],
             quiet: bool, label: str, logging_on: bool = False,
             timeout: float | None = None):  # noqa: ANN201 - Results
    """One run of the scenario: the plate, optionally a controller; ``settings`` after the
    scenario's own assignments (a built-in law's included), so the user's win."""
    if not quiet:
        print(f"running {label} ({scenario.name}, {stop_time:g} s, step {step:g} s, "
              f"{ordering})", file=sys.stderr)
    law = registered_law(controller) if controller is not None else None
    assignments = [*scenario.assignments(law, settings), *settings]
    if controller is not None:
        for line in [*unshared_warnings(controller, scenario),
                     *run_warnings(plate, controller, scenario, assignments, stop_time, step,
                                   ordering)]:
            print(f"warning: {label}: {line}", file=sys.stderr)
    sim = CoSimulation(plate, controller, assignments,
                       f_ext=scenario.f_ext(), leave_unconnected=["f_ext", *leave],
                       skip_foreign_parameters=controller is None, logging_on=logging_on)
    return sim.run(stop_time, step, ordering, progress=False if quiet else None,
                   timeout=timeout)


def parameter_names(fmu: Path) -> set[str]:
    """The parameters an FMU declares (none if its model description cannot be read)."""
    from .fmi import model_description

    try:
        return {v.name for v in model_description(fmu).modelVariables
                if v.causality == "parameter"}
    except Exception:  # noqa: BLE001 - not a readable FMU: the master says why when it loads it
        return set()


def unshared_warnings(controller: Path, scenario: Scenario) -> list[str]:
    """A warning if the scenario's shared plate parameters do not all reach the controller."""
    names = parameter_names(controller)
    missing = scenario.unshared(names) if names else []  # (unreadable: the master says why)
    if not missing:
        return []
    return [f"scenario {scenario.name!r} sets {', '.join(missing)} on the plate, but "
            f"{controller.name} has no parameter of that name: its model of the plate differs "
            "from the plate"]


def run_warnings(plate: Path, controller: Path, scenario: Scenario, assignments: Sequence[str],
                 stop_time: float, step: float, ordering: str) -> list[str]:
    """``cosim.advice`` warnings for a built-in law's FMU ([] for other FMUs or settings the
    master will refuse with its own message); ``assignments`` include the scenario's."""
    from .advice import pre_run_warnings
    from .frf import pure_models

    try:
        params, pure = pure_models(plate, controller, assignments, quiet_plate=False)
        if pure is None:
            return []
        return pre_run_warnings(params, pure, stop_time, step, ordering, scenario.f_ext())
    except Exception:  # advice never stops a run: the master refuses a bad FMU or setting
        return []       # with its own one-line message


def _law_prefix(setting: str, labels: Sequence[str]) -> str | None:
    """'vvec' for 'vvec.Q_eta=3e4' when vvec is one of the runs' labels."""
    head = setting.split("=", 1)[0]
    prefix = head.split(".", 1)[0] if "." in head else ""
    return prefix if prefix in labels else None


def law_settings(settings: Sequence[str], label: str, labels: Sequence[str]) -> list[str]:
    """The settings of one controller's run: the shared ones and its own ``LABEL.NAME=VALUE``
    (as ``ctrl.NAME=VALUE``)."""
    out = []
    for s in settings:
        prefix = _law_prefix(s, labels)
        if prefix is None:
            out.append(s)
        elif prefix == label:
            out.append("ctrl." + s[len(prefix) + 1:])
    return out


def run_many(args: argparse.Namespace, controllers: Sequence[str]) -> int:
    """The open loop and each controller on one scenario; write results, metrics, figures."""
    fmu_dir = Path(args.fmus)
    ensure_fmus(fmu_dir, args.quiet)
    scenario = SCENARIOS[args.scenario]
    stop_time = args.stop_time if args.stop_time is not None else scenario.stop_time
    out = Path(args.out)
    plate = fmu_dir / "Plate.fmu"
    runs, metrics = {}, {}

    def finished(label: str, results) -> None:  # noqa: ANN001 - Results
        """A finished run is on disk at once: a later failure or signal does not lose it."""
        write_csv(results, out / f"{label}.csv")
        runs[label] = results

    try:
        labelled = run_labels(controllers, fmu_dir)
        labels = [label for label, _ in labelled]
        shared = [s for s in args.set if not _law_prefix(s, labels)]
        writable_folder(out)
        logging_on, timeout = getattr(args, "fmu_log", False), getattr(args, "timeout", None)
        finished(OPEN_LOOP, simulate(plate, None, scenario, shared, stop_time, args.step,
                                     args.ordering, args.leave, args.quiet, "open loop",
                                     logging_on, timeout))
        for label, path in labelled:
            settings = law_settings(args.set, label, labels)
            finished(label, simulate(plate, path, scenario, settings, stop_time, args.step,
                                     args.ordering, args.leave, args.quiet, label, logging_on,
                                     timeout))
    except ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # outside the stepping loop: the advice, loading the FMUs
        print(f"interrupted by {_signal_name()} before every run had finished; "
              f"{_saved(runs, out)}", file=sys.stderr)
        return 130
    except CoSimulationError as exc:
        failed = Path(out) / "failed_run.csv"
        write_csv(exc.results, failed)
        if _signals:  # the signal may have hit inside an FMU: not the FMU's failure
            name = signal.Signals(_signals[-1]).name
            reached = exc.results.time[-1] if len(exc.results.time) else 0.0
            print(f"interrupted by {name} at t = {reached:.6g} s; the results up to then are "
                  f"in {failed}; {_saved(runs, out)}", file=sys.stderr)
            return 130
        diverged = divergence(exc.results)
        if diverged is not None:  # the plate's blow-up guard stopped a diverging loop
            print(f"error: {divergence_text('the run', diverged)}; then {exc}; the results up "
                  f"to the failure are in {failed}", file=sys.stderr)
            return 1
        print(f"error: {exc}; the results up to the failure are in {failed}", file=sys.stderr)
        return 1
    if stop_time <= scenario.window_start:  # run_metrics then measures the whole run
        print(f"warning: --stop-time {stop_time:g} s ends before scenario "
              f"{scenario.name!r} starts measuring (t = {scenario.window_start:g} s): the "
              f"metrics cover the whole run, [0, {stop_time:g}] s, transient included",
              file=sys.stderr)
    try:
        for name, results in runs.items():
            metrics[name] = run_metrics(results, runs[OPEN_LOOP], scenario)
        write_run(out, runs, metrics, scenario, {"command": args.command_line},
                  write_csvs=False)
        table = metrics_table(metrics, limited={label for label, path in labelled
                                                if "v_max" in parameter_names(path)})
    except KeyboardInterrupt:
        print(f"interrupted by {_signal_name()} while computing or writing the metrics and "
              f"figures; {_saved(runs, out)}", file=sys.stderr)
        return 130
    print(table)
    print(f"results, metrics.json and figures in {out}")
    diverged = [name for name, m in metrics.items() if m.get("diverged")]
    for name in diverged:
        print(f"error: {divergence_text(name, metrics[name]['diverged'])}: its numbers are "
              "outside the model's range and are not reported as an attenuation",
              file=sys.stderr)
    return 1 if diverged else 0


def _signal_name() -> str:
    return signal.Signals(_signals[0]).name if _signals else "SIGINT"


def _saved(runs: dict, out: Path) -> str:
    if not runs:
        return "no run had finished"
    return f"the finished runs ({', '.join(runs)}) are in {out}"


def cmd_demo(args: argparse.Namespace) -> int:
    """cosim demo: the paper's scenario, open loop against FAT-VVEC."""
    args.scenario, args.set, args.leave = "paper", [], []
    args.stop_time, args.step, args.ordering = None, 1e-4, GAUSS_SEIDEL
    return run_many(args, ["vvec"])


def cmd_run(args: argparse.Namespace) -> int:
    """cosim run: one controller and the open loop."""
    return run_many(args, [args.controller])


def cmd_compare(args: argparse.Namespace) -> int:
    """cosim compare: several controllers on one scenario."""
    try:
        names = names_list("--controllers", args.controllers)
    except ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return run_many(args, names)


def cmd_build(args: argparse.Namespace) -> int:
    """cosim build: every FMU, as build_fmus.py."""
    try:
        build_all(Path(args.out), modes_arg(args), args.patches, python=args.python)
    except BuildError as exc:
        print(f"build failed: {exc}", file=sys.stderr)
        return 1
    return 0


def _worker_threads(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be an integer >= 0 (got {text!r})")
    return value


def cmd_export(args: argparse.Namespace) -> int:
    """cosim export: SSP 1.0 package and OSP system structure of plate and controller."""
    from .export import ORDERING_NOTE, SSV_RESOURCE, c_host_warnings, export_ssp_and_osp

    fmu_dir = Path(args.fmus)
    ensure_fmus(fmu_dir, args.quiet)
    scenario = SCENARIOS[args.scenario]
    stop_time = args.stop_time if args.stop_time is not None else scenario.stop_time
    if scenario.f_ext() is not None:
        print(f"error: scenario {scenario.name!r} drives f_ext with a time function, which a "
              "system structure file cannot express; choose another scenario", file=sys.stderr)
        return 2
    try:
        [(label, ctrl)] = run_labels([args.controller], fmu_dir)
        settings = [*scenario.assignments(registered_law(ctrl), args.set), *args.set]
        for line in [*unshared_warnings(ctrl, scenario), *c_host_warnings(ctrl)]:
            print(f"warning: {label}: {line}", file=sys.stderr)
        out = Path(args.out)
        ssp, osp = export_ssp_and_osp(out / f"SmartPlate_{label}.ssp", out / f"osp_{label}",
                                      fmu_dir / "Plate.fmu", ctrl, settings, args.step,
                                      stop_time, worker_threads=args.worker_threads)
    except ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {ssp} (SSP 1.0) and {osp} (OSP, with the FMUs beside it)")
    print(f"note: {ORDERING_NOTE}\nnote: fmpy.ssp ignores the SSD's parameter bindings; pass "
          f"parameter_set=fmpy.ssp.ssd.read_ssv(SSP, resource={SSV_RESOURCE!r})")
    return 0


def cmd_retarget(args: argparse.Namespace) -> int:
    """cosim retarget: record another Python as the FMUs' runtime for C hosts."""
    from fmu_runtime.relocation import RelocationError, retarget

    status = 0
    for fmu in args.fmu:
        try:
            runtime = retarget(fmu, args.python)
        except (RelocationError, OSError, KeyError) as exc:
            print(f"error: {fmu}: {exc}", file=sys.stderr)
            status = 2
            continue
        print(f"{fmu}: Python {runtime['version']} at {runtime['executable']} "
              f"({runtime['libpython']})")
    return status


def cmd_validate(args: argparse.Namespace) -> int:
    """cosim validate: fmpy validation of every FMU in the folder."""
    from .fmi import validate

    fmus = sorted(Path(args.fmus).glob("*.fmu"))
    if not fmus:
        print(f"error: no FMUs in {args.fmus} (run 'cosim build')", file=sys.stderr)
        return 2
    bad = 0
    for path in fmus:
        problems = validate(path)
        print(f"{path.name}: {'ok' if not problems else f'{len(problems)} problem(s)'}")
        for p in problems:
            print(f"  {p}")
        bad += bool(problems)
    return 1 if bad else 0


def parser() -> argparse.ArgumentParser:
    """The argument parser of every cosim command."""
    top = _Parser(
        prog="cosim", description="Co-simulation of the nonlinear smart plate (Plate.fmu) with "
        "vibration controllers (Controller*.fmu) on fmpy. SI units throughout.")
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def common(p: argparse.ArgumentParser, out: str) -> None:
        p.add_argument("--fmus", default=str(DEFAULT_FMUS),
                       help="folder of the FMUs, built there if missing (default: fmus/)")
        p.add_argument("--out", default=out, help=f"output folder (default: {out})")
        p.add_argument("--quiet", action="store_true", help="no progress bar or messages")

    def sim_options(p: argparse.ArgumentParser) -> None:
        p.add_argument("--scenario", default="paper", choices=sorted(SCENARIOS),
                       help="load case: " + "; ".join(f"{s.name}: {s.description}"
                                                      for s in SCENARIOS.values()))
        p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                       help="parameter on every FMU that has NAME; plate.NAME=VALUE or "
                            "ctrl.NAME=VALUE for one, LAW.NAME=VALUE for one controller's run "
                            "(repeatable), e.g. --set K_ds=150 --set plate.nonlinear=false "
                            "--set vvec.Q_eta=3e4. On a periodic scenario (sine, periodic) "
                            "the FAT laws get period=<the scenario's period> unless period, "
                            "fat_window or fat_mapping is set")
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
        p.add_argument("--timeout", type=finite_float, default=None, metavar="S",
                       help="seconds of wall time per run; a run still going then stops with "
                            "its results so far (checked between steps; default: no limit)")
        p.add_argument("--fmu-log", action="store_true",
                       help="turn the FMUs' logging on: a pythonfmu FMU from elsewhere forwards "
                            "its messages (a failure's traceback included) only then")

    demo = sub.add_parser("demo", help="the paper's scenario: open loop vs FAT-VVEC, Figs. 2-4",
                          description="Builds the FMUs if missing and runs the paper's scenario "
                          "(10 N pulse for 1 s at the centre, 2 modes) open loop and with "
                          "FAT-VVEC; writes the paper's Figs. 2-4 as PNG, the CSV results, "
                          "metrics.json and prints a metrics table.")
    common(demo, "out/demo")
    demo.set_defaults(func=cmd_demo)

    run = sub.add_parser("run", help="one controller (and the open loop for reference)",
                         description="Runs one controller FMU against the plate, plus the open "
                         "loop for the attenuation metrics.")
    run.add_argument("--controller", required=True, metavar="NAME|PATH",
                     help=f"one of {', '.join(model_identifiers())} or the path of an FMU that "
                          "follows the contract (inputs v_sens[k], outputs v_act[k])")
    common(run, "out/run")
    sim_options(run)
    run.set_defaults(func=cmd_run)

    compare = sub.add_parser("compare", help="several controllers on the same plate and scenario",
                             description="Runs every listed controller on the same plate and "
                             "scenario; prints and saves a metrics table and overlay plots.")
    compare.add_argument("--controllers", default=",".join(model_identifiers()),
                         help="comma-separated names or FMU paths (default: every "
                              "built-in law)")
    common(compare, "out/compare")
    sim_options(compare)
    compare.set_defaults(func=cmd_compare)

    export = sub.add_parser("export", help="SSP 1.0 package and OSP system structure",
                            description="Writes, for the plate and one controller, an SSP 1.0 "
                            "package (SystemStructure.ssd with connections and parameter "
                            "values, plus the FMUs) and an OspSystemStructure.xml with the FMUs "
                            "beside it, for libcosim and other FMI tools. libcosim steps them "
                            "in this project's Jacobi ordering.")
    export.add_argument("--controller", default="vvec", metavar="NAME|PATH",
                        help="controller name or FMU path (default vvec)")
    export.add_argument("--worker-threads", type=_worker_threads, default=0, metavar="N",
                        help="libcosim worker threads the SSP package asks for "
                             "(numWorkerThreads; default 0: libcosim steps the FMUs in the "
                             "calling thread, which is fastest for two small FMUs)")
    common(export, "out/export")
    sim_options(export)
    export.set_defaults(func=cmd_export)

    from .frf_command import add_parser as add_frf_parser

    add_frf_parser(sub, common)

    build = sub.add_parser("build", help="build every FMU (same as build_fmus.py)",
                           description="Builds and validates the project's FMUs.")
    add_build_arguments(build)
    build.set_defaults(func=cmd_build)

    retarget = sub.add_parser(
        "retarget", help="point FMUs at another Python (for C hosts)",
        description="Rewrites resources/python_runtime.txt, the Python runtime a non-Python "
        "host loads, for another interpreter (another virtual environment, machine layout or "
        "Python version), after checking that it is Python 3.10 or newer with a shared "
        "libpython and that it instantiates the FMU's slave (its code, numpy, scipy and "
        "threadpoolctl). Each FMU is rewritten "
        "atomically; one that is refused stays as it was. Without retargeting, the environment "
        "variable SMARTPLATE_PYTHON names an interpreter of the FMU's Python version at run "
        "time.")
    retarget.add_argument("fmu", nargs="+", type=Path, help="FMU files to rewrite")
    retarget.add_argument("--python", required=True, type=Path,
                          help="the interpreter to record (e.g. /opt/venv/bin/python)")
    retarget.set_defaults(func=cmd_retarget)

    validate = sub.add_parser("validate", help="fmpy validation of every FMU",
                              description="Runs fmpy's validation on every FMU in the folder; "
                              "exits non-zero on any problem.")
    validate.add_argument("--fmus", default=str(DEFAULT_FMUS), help="folder of the FMUs")
    validate.set_defaults(func=cmd_validate)

    from .study_cli import add_study_commands  # sweep, score (cosim.study on dask)

    add_study_commands(sub, common)
    return top


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the cosim command; returns the exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = parser().parse_args(argv)
    args.command_line = shlex.join(["cosim", *argv])
    # SIGTERM (timeout, CI cancels, batch schedulers) ends a run like Ctrl-C: partial results
    # are saved and temporary folders removed.
    previous = {sig: signal.signal(sig, _interrupt) for sig in (signal.SIGINT, signal.SIGTERM)}
    _signals.clear()
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except BuildError as exc:
        print(f"build failed: {exc}", file=sys.stderr)
        return 1
    except (FmuFileError, ConfigurationError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        if exc.filename is None:  # not a file: a connection (a scheduler that went away)
            print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 1
        # writing the results (a full disk, a vanished folder)
        print(f"error: {exc.strerror or exc}: {exc.filename}; the run's results were "
              "not written completely (no partial file was left)", file=sys.stderr)
        return 1
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
