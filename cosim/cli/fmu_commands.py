"""``cosim build``, ``validate``, ``retarget``, ``export`` and ``parameters``: the FMUs
themselves, their system structures, and what can be set on them.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from fmu_controller.controller_fmu import NOMINAL_PLATE
from fmu_controller.registry import CONTROLLERS, law_named
from fmu_plate import PlateParams
from fmu_runtime.parameters import declared
from fmu_runtime.relocation import RelocationError, retarget

from ..build import (
    DEFAULT_FMUS,
    DEFAULT_FMUS_TEXT,
    add_build_arguments,
    build_from_args,
)
from ..export import ORDERING_NOTE, SSV_RESOURCE, c_host_warnings, export_ssp_and_osp
from ..fmi import validate
from ..locate import ensure_fmus, run_labels, truth_plate
from ..master import ConfigurationError
from ..system import registered_law
from .common import amplifier_from_args, common_options, scenario_from_args, simulation_options
from .run_commands import unshared_warnings
from .tune_command import settings_with_params


def cmd_build(args: argparse.Namespace) -> int:
    """cosim build: every FMU, as build_fmus.py."""
    return build_from_args(args)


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
    fmu_dir = Path(args.fmus)
    ensure_fmus(fmu_dir, args.quiet)
    try:
        scenario = scenario_from_args(args)
    except ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    stop_time = args.stop_time if args.stop_time is not None else scenario.stop_time
    if args.sensor_noise or args.delay:
        print("error: a system structure file cannot express the sensor path (--sensor-noise, "
              "--delay); export without them", file=sys.stderr)
        return 2
    try:
        amplifier = amplifier_from_args(args)
    except ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if amplifier is not None:
        print("error: a system structure file cannot express the amplifier (--amp-bandwidth, "
              "--amp-current, --amp-field); export without it", file=sys.stderr)
        return 2
    if scenario.f_ext() is not None:
        print(f"error: scenario {scenario.name!r} drives f_ext with a time function, which a "
              "system structure file cannot express; choose another scenario", file=sys.stderr)
        return 2
    try:
        [(label, ctrl)] = run_labels([args.controller], fmu_dir)
        given = settings_with_params(args, [label], one=True)
        settings = [*scenario.assignments(registered_law(ctrl), given), *given]
        for line in [*unshared_warnings(ctrl, scenario), *c_host_warnings(ctrl)]:
            print(f"warning: {label}: {line}", file=sys.stderr)
        out = Path(args.out)
        ssp, osp = export_ssp_and_osp(out / f"SmartPlate_{label}.ssp", out / f"osp_{label}",
                                      truth_plate(fmu_dir, args.plate_modes, args.quiet), ctrl,
                                      settings, args.step,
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


def cmd_parameters(args: argparse.Namespace) -> int:
    """cosim parameters: the declared parameters of the plate or of a law's FMU."""
    if args.controller is None:
        print("Plate.fmu parameters (plate.NAME=VALUE):")
        lines = [p.summary() for p in declared(PlateParams)]
    else:
        try:
            law = law_named(args.controller)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        print(f"{law.model_identifier}.fmu parameters (ctrl.NAME=VALUE): {law.title}")
        lines = [p.summary() for p in declared(law.gains_type)]
        lines += [f"{dataclasses.replace(p, tunable=False).summary()} (nominal plate: the "
                  "design model, fixed)" for p in declared(PlateParams) if p.name in NOMINAL_PLATE]
    print("\n".join(f"  {line}" for line in lines))
    return 0


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``export``, ``build``, ``retarget``, ``validate`` and ``parameters``."""
    export_parser = sub.add_parser(
        "export", help="SSP 1.0 package and OSP system structure",
        description="Writes, for the plate and one controller, an SSP 1.0 package "
        "(SystemStructure.ssd with connections and parameter values, plus the FMUs) and an "
        "OspSystemStructure.xml with the FMUs beside it, for libcosim and other FMI tools. "
        "libcosim steps them in this project's Jacobi ordering.")
    export_parser.add_argument("--controller", default="vvec", metavar="NAME|PATH",
                               help="controller name or FMU path (default vvec)")
    export_parser.add_argument("--worker-threads", type=_worker_threads, default=0, metavar="N",
                               help="libcosim worker threads the SSP package asks for "
                                    "(numWorkerThreads; default 0: libcosim steps the FMUs in the "
                                    "calling thread, which is fastest for two small FMUs)")
    common_options(export_parser, "out/export")
    simulation_options(export_parser)
    export_parser.set_defaults(func=cmd_export)

    build_parser = sub.add_parser("build", help="build every FMU (same as build_fmus.py)",
                                  description="Builds and validates the project's FMUs.")
    add_build_arguments(build_parser)
    build_parser.set_defaults(func=cmd_build)

    retarget_parser = sub.add_parser(
        "retarget", help="point FMUs at another Python (for C hosts)",
        description="Rewrites resources/python_runtime.txt, the Python runtime a non-Python "
        "host loads, for another interpreter (another virtual environment, machine layout or "
        "Python version), after checking that it is Python 3.10 or newer with a shared "
        "libpython and that it instantiates the FMU's slave (its code, numpy, scipy and "
        "threadpoolctl). Each FMU is rewritten "
        "atomically; one that is refused stays as it was. Without retargeting, the environment "
        "variable SMARTPLATE_PYTHON names an interpreter of the FMU's Python version at run "
        "time.")
    retarget_parser.add_argument("fmu", nargs="+", type=Path, help="FMU files to rewrite")
    retarget_parser.add_argument("--python", required=True, type=Path,
                                 help="the interpreter to record (e.g. /opt/venv/bin/python)")
    retarget_parser.set_defaults(func=cmd_retarget)

    validate_parser = sub.add_parser(
        "validate", help="fmpy validation of every FMU",
        description="Runs fmpy's validation on every FMU in the folder; exits non-zero on any "
        "problem.")
    validate_parser.add_argument("--fmus", default=str(DEFAULT_FMUS),
                                 help=f"folder of the FMUs (default: {DEFAULT_FMUS_TEXT})")
    validate_parser.set_defaults(func=cmd_validate)

    parameters_parser = sub.add_parser(
        "parameters", help="what --set can change: every parameter, its unit and range",
        description="Lists the plate's parameters, or with --controller a law's gains and the "
        "nominal-plate parameters of its design model: name ([mode] or [patch]: one value "
        "each, set as NAME[1], NAME[2], ...), unit, description, the allowed values, and "
        "whether it may change during a run (tunable). From the declarations the FMUs are "
        "built from; no FMU is needed.")
    parameters_parser.add_argument("--controller", default=None, metavar="NAME",
                                   help=f"a built-in law: {', '.join(CONTROLLERS)}")
    parameters_parser.set_defaults(func=cmd_parameters)
