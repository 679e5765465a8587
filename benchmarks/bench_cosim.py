"""Co-simulation cost as multiples of the FMI floor measured in the same run.

    .venv/bin/python benchmarks/bench_cosim.py [--stop-time 0.5] [--repeat 3] [--markdown]

The floor is the same fmpy master driving do-nothing **native C** FMUs with exactly the
variables of Plate.fmu and ControllerVVEC.fmu (generated from their model descriptions,
``native_null.py``): what the master and the FMI calls alone cost. Timed, each as the minimum
of ``--repeat`` interleaved runs of the paper's scenario (1e-4 s step, Gauss-Seidel):

* every built-in controller with the 2-mode plate, VVEC once more with its gains in physical
  terms (``PHYSICAL_GAINS``: per-mode gains, field limit, slew rate, all in the native kernel),
  the monolithic reference (the same pure code stepped in-process, no FMI) and the Python
  do-nothing FMU pair (pythonfmu's own overhead);
* the 20-mode plate alone (2 patches) against the native do-nothing FMU with its variables;
* libcosim (libcosimpy) on the exported OSP system against the fmpy master with the Jacobi
  ordering (what libcosim's fixed-step algorithm does) on the same FMUs; libcosim once with its
  setup (loading and instantiating the FMUs), as the fmpy runs are timed, and once stepping
  only.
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

from cosim.build import build_all, controller_recipe, plate_recipe  # noqa: E402
from cosim.export import export_osp  # noqa: E402
from cosim.master import CoSimulation  # noqa: E402
from cosim.reference import run_reference  # noqa: E402
from cosim.system import structure_for  # noqa: E402
from fmu_controller.registry import model_identifiers  # noqa: E402
from fmu_runtime.packaging import FmuRecipe, build_fmu, compile_front  # noqa: E402

# VVEC with added damping, an adaptation time constant (on a 0.1 s fold period), the patches'
# field limit (1 kV in 0.25 mm patches) and an amplifier slew rate.
PHYSICAL_GAINS = ("ctrl.zeta_add=0.1", "ctrl.adapt_time=1", "ctrl.fat_window=0.05",
                  "ctrl.E_max=4e6", "ctrl.slew_rate=5e5")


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
    parser.add_argument("--markdown", action="store_true", help="print Markdown tables")
    args = parser.parse_args()
    steps = int(round(args.stop_time / args.step))
    laws = model_identifiers()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        fmus, big = out / "fmus", out / "fmus_big"
        build_all(fmus, log=lambda _m: None)
        build_all(big, modes=args.plate_modes, n_patches=2, laws=[], log=lambda _m: None)
        front = compile_front(out)
        py_null_plate, py_null_ctrl = (build_fmu(r, out, front) for r in python_null_recipes())
        plate = fmus / "Plate.fmu"
        null_plate = native_null_fmu(plate, out)
        null_ctrl = native_null_fmu(fmus / "ControllerVVEC.fmu", out)
        big_plate = big / "Plate.fmu"
        (out / "big_null").mkdir()
        null_big = native_null_fmu(big_plate, out / "big_null")
        osp = export_osp(out / "osp", plate, fmus / "ControllerVVEC.fmu", step=args.step,
                         stop_time=args.stop_time).parent

        def cosim(p: Path, c: Path | None, ordering: str = "gauss-seidel",
                  parameters: tuple[str, ...] = ()) -> Callable[[], None]:
            return lambda: CoSimulation(p, c, parameters, leave_unconnected=["f_ext"]).run(
                args.stop_time, args.step, ordering) and None

        pair_runs: dict[str, Callable[[], None]] = {
            "native floor (C do-nothing FMUs)": cosim(null_plate, null_ctrl)}
        for name, identifier in laws.items():
            pair_runs[f"co-simulation, {name} (Plate + {identifier})"] = cosim(
                plate, fmus / f"{identifier}.fmu")
        pair_runs["co-simulation, vvec, physical gains (zeta_add, adapt_time, E_max, "
                  "slew_rate)"] = cosim(plate, fmus / "ControllerVVEC.fmu",
                                        parameters=PHYSICAL_GAINS)
        pair_runs["monolithic reference, vvec (no FMI)"] = lambda: run_reference(
            "vvec", stop_time=args.stop_time, step=args.step) and None
        pair_runs["Python do-nothing FMUs (pythonfmu)"] = cosim(py_null_plate, py_null_ctrl)
        big_runs: dict[str, Callable[[], None]] = {
            f"native floor ({args.plate_modes}-mode plate variables)": cosim(null_big, None),
            f"plate alone, {args.plate_modes} modes": cosim(big_plate, None)}
        engine_runs: dict[str, Callable[[], None]] = {
            "fmpy master, Jacobi (Plate + ControllerVVEC)": cosim(
                plate, fmus / "ControllerVVEC.fmu", "jacobi"),
            "libcosim, exported OSP system, with its setup": lambda: libcosim_simulate(
                osp, args.stop_time) and None}
        pair = fastest(pair_runs, args.repeat)
        alone = fastest(big_runs, args.repeat)
        engines = fastest(engine_runs, args.repeat)
        engines["libcosim, exported OSP system, stepping only"] = min(
            libcosim_simulate(osp, args.stop_time) for _ in range(args.repeat))

    print(f"{args.stop_time:g} s simulated, step {args.step:g} s ({steps} steps), minimum of "
          f"{args.repeat} interleaved runs\n")
    table("paper scenario, 2 modes, 2 patches", pair, steps, args.stop_time, args.markdown)
    table(f"plate alone, {args.plate_modes} modes, 2 patches", alone, steps, args.stop_time,
          args.markdown)
    table("libcosim against the fmpy master", engines, steps, args.stop_time, args.markdown,
          floor=pair[next(iter(pair))])
    fmpy_jacobi, with_setup, stepping = engines.values()
    print(f"libcosim / fmpy master: {with_setup / fmpy_jacobi:.2f} with libcosim's setup, "
          f"{stepping / fmpy_jacobi:.2f} stepping only")


def libcosim_simulate(osp_dir: Path, stop_time: float) -> float:
    """Run the OSP system in libcosim; returns the wall time of the stepping alone."""
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.ERROR)
    execution = CosimExecution.from_osp_config_file(str(osp_dir))
    start = time.perf_counter()
    if not execution.simulate_until(int(round(stop_time * 1e9))):
        raise RuntimeError("libcosim could not run the exported system")
    return time.perf_counter() - start


def table(title: str, runs: dict[str, float], steps: int, stop_time: float, markdown: bool,
          floor: float | None = None) -> None:
    """One table; the floor is the first run unless given."""
    floor_wall = floor if floor is not None else next(iter(runs.values()))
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
