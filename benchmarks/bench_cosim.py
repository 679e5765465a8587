"""Co-simulation cost as multiples of the FMI floor measured in the same run.

    .venv/bin/python benchmarks/bench_cosim.py [--stop-time 0.5] [--repeat 3] [--markdown]
                                               [--libcosim-only]
    .venv/bin/python benchmarks/bench_cosim.py --plate-alone [--plate-modes 20]   # that table only
    .venv/bin/python benchmarks/bench_cosim.py --truth [--truth-modes 24]   # a truth plate only
    .venv/bin/python benchmarks/bench_cosim.py --standalone   # the standalone Plate FMU only

The floor is the same fmpy master driving do-nothing **native C** FMUs with exactly the
variables of Plate.fmu and ControllerVVEC.fmu (generated from their model descriptions,
``native_null.py``): what the master and the FMI calls alone cost. Timed, each as the minimum
of ``--repeat`` interleaved runs of the paper's scenario (1e-4 s step, Gauss-Seidel):

* every built-in controller with the 2-mode plate, FxLMS once more with references (without a
  period it is DVF), VVEC once more with its gains in physical
  terms (``PHYSICAL_GAINS``: per-mode gains, field limit, slew rate, all in the native kernel),
  the monolithic reference (the same pure code stepped in-process, no FMI) and the Python
  do-nothing FMU pair (pythonfmu's own overhead);
* the 20-mode plate alone (2 patches) against the native do-nothing FMU with its variables;
* ``--truth``: the 24-mode truth plate with the 2-mode DVF (G_v = 0.5 N s/m, stable against it,
  see "Spillover" in docs/guide/analysis.md; and with its two spillover protections, whose
  low-passed estimators step in the kernel as matrices) and the plate alone, against the native
  do-nothing FMU with the 24-mode plate's variables (the plate-alone floor) and the do-nothing pair;
* ``--standalone``: the standalone FMUs (their models in C, no Python at run time) against
  the Python ones: the plate alone, with ControllerDVF, and the ``--truth-modes`` plate with
  ControllerDVF's residual-mode observer of as many modes, against the native do-nothing FMUs;
  and each FMU's instantiation time (fmi2Instantiate to the end of initialization, minimum of
  20) and size;
* libcosim (libcosimpy) on the exported systems against the fmpy master with the Jacobi
  ordering (what libcosim's fixed-step algorithm does) on the same FMUs, and against its own
  floor: libcosim driving the do-nothing FMUs, exported the same way. Two exports: the OSP
  file (libcosim's default pool of worker threads, one fewer than the cores) and the SSP
  package (``numWorkerThreads`` 0, the export's default: the FMUs step in the calling thread).
  libcosim is timed with its setup (loading and instantiating the FMUs, as the fmpy runs are
  timed) and stepping only. ``--libcosim-only`` runs just this part.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path[:0] = [str(ROOT), str(HERE)]

from native_null import native_null_fmu  # noqa: E402

from cosim.build import (  # noqa: E402
    build_all,
    build_standalone_all,
    controller_recipe,
    plate_recipe,
)
from cosim.export import export_ssp_and_osp  # noqa: E402
from cosim.fmi import FmuInstance  # noqa: E402
from cosim.locate import truth_plate  # noqa: E402
from cosim.master import CoSimulation  # noqa: E402
from cosim.reference import run_reference  # noqa: E402
from cosim.system import structure_for  # noqa: E402
from fmu_controller.registry import model_identifiers  # noqa: E402
from fmu_runtime.packaging import FmuRecipe, build_fmu  # noqa: E402

# VVEC with added damping, an adaptation time constant (on a 0.1 s fold period), the patches'
# field limit (1 kV in 0.25 mm patches) and an amplifier slew rate.
PHYSICAL_GAINS = ("ctrl.zeta_add=0.1", "ctrl.adapt_time=1", "ctrl.fat_window=0.05",
                  "ctrl.E_max=4e6", "ctrl.slew_rate=5e5")
# FxLMS with references (without a period it is DVF): 5 harmonics of the first mode's period
FXLMS_REFERENCES = ("ctrl.period=0.00617", "ctrl.n_harmonics=5", "ctrl.adapt_time=0.15")


def python_null_recipes() -> list[FmuRecipe]:
    structure = structure_for()
    plate = plate_recipe(structure)
    ctrl = controller_recipe("vvec", structure)
    keep = ("__main__.py",)

    def null(recipe: FmuRecipe, identifier: str, script: str, what: str) -> FmuRecipe:
        return FmuRecipe(**{**recipe.__dict__, "model_identifier": identifier,
                            "script_name": script,
                            "script_source": (HERE / "null_fmus" / f"{script}.py").read_text(),
                            "exclude": keep,
                            "summary": f"{what} variables, empty step (benchmark floor)"})

    return [null(plate, "NullPlate", "null_plate_fmu", "plate"),
            null(ctrl, "NullController", "null_controller_fmu", "controller")]


def fastest(runs: dict[str, Callable[[], None]], repeat: int) -> dict[str, float]:
    """Minimum wall time of each run over ``repeat`` interleaved rounds."""
    best = {name: float("inf") for name in runs}
    for _ in range(repeat):
        for name, run in runs.items():
            start = time.perf_counter()
            run()
            best[name] = min(best[name], time.perf_counter() - start)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stop-time", type=float, default=0.5)
    parser.add_argument("--step", type=float, default=1e-4)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--plate-modes", type=int, default=20,
                        help="modes of the plate-alone run")
    parser.add_argument("--plate-alone", action="store_true",
                        help="run only the plate-alone table (the plate and its floor)")
    parser.add_argument("--truth", action="store_true",
                        help="run only the truth-plate table: a 2-mode controller against it")
    parser.add_argument("--truth-modes", type=int, default=24,
                        help="modes of the truth plate of --truth (default 24)")
    parser.add_argument("--standalone", action="store_true",
                        help="run only the standalone Plate FMU's tables")
    parser.add_argument("--markdown", action="store_true", help="print Markdown tables")
    parser.add_argument("--libcosim-only", action="store_true",
                        help="only libcosim against the fmpy master and its own floor")
    args = parser.parse_args()
    steps = int(round(args.stop_time / args.step))
    if args.plate_alone:
        with tempfile.TemporaryDirectory() as tmp:
            alone = fastest(plate_alone_runs(Path(tmp), args), args.repeat)
        print(f"{args.stop_time:g} s simulated, step {args.step:g} s ({steps} steps), minimum "
              f"of {args.repeat} interleaved runs\n")
        table(f"plate alone, {args.plate_modes} modes, 2 patches", alone, steps,
              args.stop_time, args.markdown)
        return
    if args.truth:
        with tempfile.TemporaryDirectory() as tmp:
            truth = fastest(truth_runs(Path(tmp), args), args.repeat)
        print(f"{args.stop_time:g} s simulated, step {args.step:g} s ({steps} steps), minimum "
              f"of {args.repeat} interleaved runs\n")
        table(f"{args.truth_modes}-mode truth plate, 2-mode controller, 2 patches", truth,
              steps, args.stop_time, args.markdown)
        return
    if args.standalone:
        with tempfile.TemporaryDirectory() as tmp:
            alone_runs, pair_runs, observer_runs, plates = standalone_runs(Path(tmp), args)
            timed = fastest({**alone_runs, **pair_runs, **observer_runs}, args.repeat)
            setup = {name: instantiation(path) for name, path in plates.items()}
            sizes = {name: path.stat().st_size for name, path in plates.items()}
        print(f"{args.stop_time:g} s simulated, step {args.step:g} s ({steps} steps), minimum "
              f"of {args.repeat} interleaved runs\n")
        table("the Plate FMU alone, 2 modes, 2 patches", {n: timed[n] for n in alone_runs},
              steps, args.stop_time, args.markdown)
        table("the Plate FMU with ControllerDVF",
              {n: timed[n] for n in pair_runs}, steps, args.stop_time, args.markdown)
        table(f"the {args.truth_modes}-mode Plate FMU with ControllerDVF's residual-mode "
              f"observer (observer_modes = {args.truth_modes})",
              {n: timed[n] for n in observer_runs}, steps, args.stop_time, args.markdown)
        setup_table(setup, sizes, args.markdown)
        return
    laws = model_identifiers()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        fmus = out / "fmus"
        build_all(fmus, laws=["vvec"] if args.libcosim_only else None, log=lambda _m: None)
        plate, ctrl = fmus / "Plate.fmu", fmus / "ControllerVVEC.fmu"
        null_plate = native_null_fmu(plate, out)
        null_ctrl = native_null_fmu(ctrl, out)

        def cosim(p: Path, c: Path | None, ordering: str = "gauss-seidel",
                  parameters: tuple[str, ...] = ()) -> Callable[[], None]:
            return cosim_run(p, c, args, ordering, parameters)

        engines = libcosim_comparison(out, (plate, ctrl), (null_plate, null_ctrl), cosim, args)
        if not args.libcosim_only:
            py_null_plate, py_null_ctrl = (build_fmu(r, out) for r in python_null_recipes())
            pair_runs: dict[str, Callable[[], None]] = {
                "native floor (C do-nothing FMUs)": cosim(null_plate, null_ctrl)}
            for name, identifier in laws.items():
                pair_runs[f"co-simulation, {name} (Plate + {identifier})"] = cosim(
                    plate, fmus / f"{identifier}.fmu")
            pair_runs["co-simulation, vvec, physical gains (zeta_add, adapt_time, E_max, "
                      "slew_rate)"] = cosim(plate, ctrl, parameters=PHYSICAL_GAINS)
            pair_runs["co-simulation, fxlms, 5 references (period, n_harmonics)"] = cosim(
                plate, fmus / f"{laws['fxlms']}.fmu", parameters=FXLMS_REFERENCES)
            pair_runs["monolithic reference, vvec (no FMI)"] = lambda: run_reference(
                "vvec", stop_time=args.stop_time, step=args.step) and None
            pair_runs["Python do-nothing FMUs (pythonfmu)"] = cosim(py_null_plate, py_null_ctrl)
            big_runs = plate_alone_runs(out, args)
            pair = fastest(pair_runs, args.repeat)
            alone = fastest(big_runs, args.repeat)
        samples = engines.measure(args.repeat)

    print(f"{args.stop_time:g} s simulated, step {args.step:g} s ({steps} steps), minimum of "
          f"{args.repeat} interleaved runs\n")
    if not args.libcosim_only:
        table("paper scenario, 2 modes, 2 patches", pair, steps, args.stop_time, args.markdown)
        table(f"plate alone, {args.plate_modes} modes, 2 patches", alone, steps,
              args.stop_time, args.markdown)
    engines.report(samples, steps, args.markdown)


class LibcosimComparison:
    """libcosim on the exported systems, the fmpy master (Jacobi) and their floors.

    Every run is timed in each of ``repeat`` interleaved rounds; a libcosim run gives its time
    with setup and stepping only. Each row is compared with its floor (the same master on the
    do-nothing FMUs, exported the same way) and with the fmpy master on the same FMUs."""

    FMPY_FLOOR = "fmpy master, Jacobi, do-nothing FMUs (fmpy floor)"
    FMPY = "fmpy master, Jacobi (Plate + ControllerVVEC)"

    def __init__(self, fmpy_runs: dict[str, Callable[[], None]],
                 systems: dict[str, tuple[Path, Path]], stop_time: float) -> None:
        self.fmpy_runs = fmpy_runs
        self.systems = systems  # configuration -> (exported system, its do-nothing twin)
        self.stop_time = stop_time

    def measure(self, repeat: int) -> dict[str, list[float]]:
        samples: dict[str, list[float]] = {}
        for _ in range(repeat):
            for name, run in self.fmpy_runs.items():
                start = time.perf_counter()
                run()
                samples.setdefault(name, []).append(time.perf_counter() - start)
            for config, (system, floor) in self.systems.items():
                for label, path in ((f"libcosim floor ({config})", floor),
                                    (f"libcosim ({config})", system)):
                    with_setup, stepping = libcosim_simulate(path, self.stop_time)
                    samples.setdefault(f"{label}, stepping only", []).append(stepping)
                    samples.setdefault(f"{label}, with its setup", []).append(with_setup)
        return samples

    def report(self, samples: dict[str, list[float]], steps: int, markdown: bool) -> None:
        stop_time = self.stop_time
        best = {name: min(values) for name, values in samples.items()}
        rows = []  # (name, wall, floor wall, fmpy master wall or None)
        rows.append((self.FMPY_FLOOR, best[self.FMPY_FLOOR], best[self.FMPY_FLOOR], None))
        rows.append((self.FMPY, best[self.FMPY], best[self.FMPY_FLOOR], best[self.FMPY]))
        for config in self.systems:
            for timing in ("stepping only", "with its setup"):
                floor = best[f"libcosim floor ({config}), {timing}"]
                rows.append((f"libcosim floor ({config}), {timing}", floor, floor,
                             best[self.FMPY]))
            for timing in ("stepping only", "with its setup"):
                rows.append((f"libcosim ({config}), {timing}",
                             best[f"libcosim ({config}), {timing}"],
                             best[f"libcosim floor ({config}), {timing}"], best[self.FMPY]))
        title = "libcosim against the fmpy master and against its own floor"
        if markdown:
            print(f"**{title}**\n")
            print("| run | per step | real-time factor | floor per step | multiple of the floor "
                  "| multiple of the fmpy master |")
            print("|---|---:|---:|---:|---:|---:|")
            for name, wall, floor, fmpy in rows:
                versus = "" if fmpy is None else f"{wall / fmpy:.2f}"
                print(f"| {name} | {1e6 * wall / steps:.1f} µs | {stop_time / wall:.2f} | "
                      f"{1e6 * floor / steps:.1f} µs | {wall / floor:.1f} | {versus} |")
            print()
        else:
            print(title)
            print(f"{'run':<56}{'per step [us]':>14}{'RTF':>8}{'floor [us]':>12}"
                  f"{'x floor':>9}{'x fmpy':>8}")
            for name, wall, floor, fmpy in rows:
                versus = "" if fmpy is None else f"{wall / fmpy:.2f}"
                print(f"{name:<56}{1e6 * wall / steps:>14.1f}{stop_time / wall:>8.2f}"
                      f"{1e6 * floor / steps:>12.1f}{wall / floor:>9.1f}{versus:>8}")
            print()
        print("per step, fastest and slowest round:")
        for name, values in samples.items():
            if name.startswith("libcosim") and name.endswith("stepping only"):
                print(f"  {name}: {1e6 * min(values) / steps:.1f} to "
                      f"{1e6 * max(values) / steps:.1f} µs")
        print()


def libcosim_comparison(out: Path, fmus: tuple[Path, Path], null_fmus: tuple[Path, Path],
                        cosim: Callable[..., Callable[[], None]],
                        args: argparse.Namespace) -> LibcosimComparison:
    """Export the system and its do-nothing twin as OSP and as SSP, as ``cosim export`` does."""
    systems: dict[str, tuple[Path, Path]] = {}
    ssp, osp = {}, {}
    for kind, pair in (("fmus", fmus), ("null", null_fmus)):
        ssp[kind], osp_file = export_ssp_and_osp(out / f"system_{kind}.ssp", out / f"osp_{kind}",
                                                 *pair, step=args.step, stop_time=args.stop_time)
        osp[kind] = osp_file.parent
    systems["OSP, worker threads"] = (osp["fmus"], osp["null"])
    systems["SSP, calling thread"] = (ssp["fmus"], ssp["null"])
    return LibcosimComparison({LibcosimComparison.FMPY_FLOOR: cosim(*null_fmus, "jacobi"),
                               LibcosimComparison.FMPY: cosim(*fmus, "jacobi")},
                              systems, args.stop_time)


def cosim_run(plate: Path, controller: Path | None, args: argparse.Namespace,
              ordering: str = "gauss-seidel",
              parameters: tuple[str, ...] = ()) -> Callable[[], None]:
    return lambda: CoSimulation(plate, controller, parameters,
                                leave_unconnected=["f_ext"]).run(
        args.stop_time, args.step, ordering) and None


def plate_alone_runs(out: Path, args: argparse.Namespace) -> dict[str, Callable[[], None]]:
    """The plate with ``--plate-modes`` modes (2 patches) alone, and its native floor."""
    big = out / "fmus_big"
    build_all(big, modes=args.plate_modes, n_patches=2, laws=[], log=lambda _m: None)
    big_plate = big / "Plate.fmu"
    (out / "big_null").mkdir()
    null_big = native_null_fmu(big_plate, out / "big_null")
    return {f"native floor ({args.plate_modes}-mode plate variables)": cosim_run(
                null_big, None, args),
            f"plate alone, {args.plate_modes} modes": cosim_run(big_plate, None, args)}


def standalone_runs(out: Path, args: argparse.Namespace
                    ) -> tuple[dict[str, Callable[[], None]], dict[str, Callable[[], None]],
                               dict[str, Callable[[], None]], dict[str, Path]]:
    """The standalone and the Python Plate FMU alone, with ControllerDVF, and the
    ``--truth-modes`` plate with ControllerDVF's residual-mode observer, each with its floor
    first; the FMUs' files."""
    fmus = out / "fmus"
    build_all(fmus, laws=["dvf"], log=lambda _m: None)
    build_standalone_all(fmus, log=lambda _m: None)
    plate, standalone = fmus / "Plate.fmu", fmus / "standalone" / "Plate.fmu"
    ctrl = fmus / "ControllerDVF.fmu"
    null_plate, null_ctrl = native_null_fmu(plate, out), native_null_fmu(ctrl, out)
    alone = {"native floor (C do-nothing FMU, plate variables)": cosim_run(
                 null_plate, None, args),
             "standalone Plate alone": cosim_run(standalone, None, args),
             "Python Plate alone": cosim_run(plate, None, args)}
    standalone_ctrl = fmus / "standalone" / "ControllerDVF.fmu"
    pair = {"native floor (C do-nothing FMUs, plate and controller variables)": cosim_run(
                null_plate, null_ctrl, args),
            "standalone Plate + standalone ControllerDVF": cosim_run(standalone,
                                                                      standalone_ctrl, args),
            "standalone Plate + Python ControllerDVF": cosim_run(standalone, ctrl, args),
            "Python Plate + Python ControllerDVF": cosim_run(plate, ctrl, args)}
    # The residual-mode observer against the plate it models: the --truth-modes plate (its
    # standalone twin for the standalone pair) under DVF with observer_modes = that many.
    n = args.truth_modes
    truth, standalone_truth = truth_plate(fmus, n, True), truth_plate(fmus / "standalone", n, True)
    (out / "null_truth").mkdir()
    null_truth = native_null_fmu(truth, out / "null_truth")
    observer = (f"ctrl.observer_modes={n}",)
    observed = {f"native floor ({n}-mode plate and controller variables)": cosim_run(
                    null_truth, null_ctrl, args),
                f"standalone {n}-mode Plate + standalone ControllerDVF, observer_modes = {n}":
                    cosim_run(standalone_truth, standalone_ctrl, args, parameters=observer),
                f"Python {n}-mode Plate + Python ControllerDVF, observer_modes = {n}":
                    cosim_run(truth, ctrl, args, parameters=observer)}
    return alone, pair, observed, {"standalone Plate.fmu": standalone, "Python Plate.fmu": plate,
                                   "standalone ControllerDVF.fmu": standalone_ctrl,
                                   "Python ControllerDVF.fmu": ctrl}


def instantiation(path: Path, repeat: int = 20) -> float:
    """The fastest of ``repeat`` instantiations through the end of initialization (s)."""
    best = float("inf")
    with FmuInstance(path):  # the first one loads the binary (and, in the Python FMU, Python)
        pass
    for _ in range(repeat):
        start = time.perf_counter()
        with FmuInstance(path) as fmu:
            fmu.initialize()
            best = min(best, time.perf_counter() - start)
    return best


def setup_table(setup: dict[str, float], sizes: dict[str, int], markdown: bool) -> None:
    if markdown:
        print("| FMU | instantiation and initialization | size |\n|---|---:|---:|")
        for name, seconds in setup.items():
            print(f"| {name} | {1e3 * seconds:.2f} ms | {sizes[name] / 1024:.0f} KiB |")
        print()
        return
    print(f"{'FMU':<32}{'setup [ms]':>12}{'size [KiB]':>12}")
    for name, seconds in setup.items():
        print(f"{name:<32}{1e3 * seconds:>12.2f}{sizes[name] / 1024:>12.0f}")
    print()


# the roll-off of docs/guide/analysis.md, "Residual-mode protection in the modal laws"
ROLL_OFF = ("ctrl.G_v=80", "ctrl.sensor_lowpass_hz=200", "ctrl.sensor_lowpass_order=4",
            "ctrl.est_bandwidth=1256.6")


def truth_runs(out: Path, args: argparse.Namespace) -> dict[str, Callable[[], None]]:
    """The ``--truth-modes`` plate alone and with the 2-mode DVF, and their native floors."""
    n = args.truth_modes
    design, truth = out / "fmus_design", out / "fmus_truth"
    build_all(design, laws=["dvf"], log=lambda _m: None)
    build_all(truth, modes=n, n_patches=2, laws=[], log=lambda _m: None)
    plate, ctrl = truth / "Plate.fmu", design / "ControllerDVF.fmu"
    (out / "null_truth").mkdir()
    null_plate = native_null_fmu(plate, out / "null_truth")
    null_ctrl = native_null_fmu(ctrl, out / "null_truth")
    return {f"native floor ({n}-mode plate variables, plate alone)": cosim_run(
                null_plate, None, args),
            f"native floor ({n}-mode plate and controller variables)": cosim_run(
                null_plate, null_ctrl, args),
            f"plate alone, {n} modes": cosim_run(plate, None, args),
            f"{n}-mode plate + 2-mode DVF (G_v = 0.5)": cosim_run(
                plate, ctrl, args, parameters=("ctrl.G_v=0.5",)),
            f"{n}-mode plate + 2-mode DVF behind the roll-off (G_v = 80)": cosim_run(
                plate, ctrl, args, parameters=ROLL_OFF),
            f"{n}-mode plate + 2-mode DVF, observer_modes = {n}": cosim_run(
                plate, ctrl, args, parameters=(f"ctrl.observer_modes={n}",))}


def libcosim_simulate(system: Path, stop_time: float) -> tuple[float, float]:
    """Run an exported system (OSP folder or SSP package) in libcosim.

    Returns the wall time with the setup (loading and instantiating the FMUs) and of the
    stepping alone."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    start = time.perf_counter()
    if system.suffix == ".ssp":
        execution = CosimExecution.from_ssp_file(str(system))
    else:
        execution = CosimExecution.from_osp_config_file(str(system))
    stepping = time.perf_counter()
    if not execution.simulate_until(int(round(stop_time * 1e9))):
        raise RuntimeError(f"libcosim could not run {system}")
    end = time.perf_counter()
    del execution  # frees the FMU instances (and libcosim's worker threads)
    return end - start, end - stepping


def table(title: str, runs: dict[str, float], steps: int, stop_time: float,
          markdown: bool) -> None:
    """One table; the floor is its first run."""
    floor_wall = next(iter(runs.values()))
    floor_us = 1e6 * floor_wall / steps
    if markdown:
        print(f"**{title}**\n")
        print("| run | per step | real-time factor | floor per step | multiple of the floor |")
        print("|---|---:|---:|---:|---:|")
        for name, wall in runs.items():
            print(f"| {name} | {1e6 * wall / steps:.1f} µs | {stop_time / wall:.2f} | "
                  f"{floor_us:.1f} µs | {wall / floor_wall:.1f} |")
        print()
        return
    print(title)
    print(f"{'run':<52}{'per step [us]':>14}{'RTF':>8}{'floor [us]':>12}{'x floor':>9}")
    for name, wall in runs.items():
        print(f"{name:<52}{1e6 * wall / steps:>14.1f}{stop_time / wall:>8.2f}{floor_us:>12.1f}"
              f"{wall / floor_wall:>9.1f}")
    print()


if __name__ == "__main__":
    main()
