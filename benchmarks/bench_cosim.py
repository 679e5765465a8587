"""Co-simulation cost against the monolithic reference and the FMI-overhead floor.

    .venv/bin/python benchmarks/bench_cosim.py [--stop-time 2] [--step 1e-4] [--law vvec]

One run, three timings of the paper's scenario (2 modes, 10 N pulse, FAT-VVEC by default):
the fmpy co-simulation of Plate.fmu + Controller<LAW>.fmu, the monolithic reference (the same
pure code stepped in-process, no FMI), and the same master loop over two FMUs with the same
variables whose steps do nothing (the FMI-overhead floor). FMUs are built if missing.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
sys.path.insert(0, str(ROOT))

from cosim.build import build_all, controller_recipe, plate_recipe  # noqa: E402
from cosim.master import CoSimulation  # noqa: E402
from cosim.reference import run_reference  # noqa: E402
from cosim.system import structure_for  # noqa: E402
from fmu_controller.registry import model_identifiers  # noqa: E402
from fmu_runtime.packaging import FmuRecipe, build_fmu, compile_front  # noqa: E402


def null_recipes() -> list[FmuRecipe]:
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


def timed(label: str, func: object) -> float:
    start = time.perf_counter()
    func()  # type: ignore[operator]
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--stop-time", type=float, default=2.0)
    parser.add_argument("--step", type=float, default=1e-4)
    parser.add_argument("--law", default="vvec", choices=list(model_identifiers()))
    parser.add_argument("--fmus", type=Path, default=ROOT / "fmus")
    args = parser.parse_args()
    plate = args.fmus / "Plate.fmu"
    ctrl = args.fmus / f"{model_identifiers()[args.law]}.fmu"
    if not (plate.exists() and ctrl.exists()):
        build_all(args.fmus)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        front = compile_front(out)
        null_plate, null_ctrl = (build_fmu(r, out, front) for r in null_recipes())
        steps = int(round(args.stop_time / args.step))

        def cosim(p: Path, c: Path) -> None:
            CoSimulation(p, c, leave_unconnected=["f_ext"]).run(args.stop_time, args.step)

        runs = {
            "co-simulation (fmpy)": timed("cosim", lambda: cosim(plate, ctrl)),
            "monolithic reference": timed("mono", lambda: run_reference(
                args.law, stop_time=args.stop_time, step=args.step)),
            "FMI-overhead floor": timed("floor", lambda: cosim(null_plate, null_ctrl)),
        }
    print(f"paper scenario, {args.law}, {args.stop_time:g} s simulated, step {args.step:g} s "
          f"({steps} steps)")
    print(f"{'run':<24}{'wall [s]':>10}{'real-time factor':>18}{'per step [us]':>15}")
    for name, wall in runs.items():
        print(f"{name:<24}{wall:>10.3f}{args.stop_time / wall:>18.2f}{1e6 * wall / steps:>15.1f}")
    cos, mono, floor = (runs[k] for k in runs)
    print(f"co-simulation / monolithic: {cos / mono:.2f}   "
          f"(co-simulation - floor) / monolithic: {(cos - floor) / mono:.2f}")


if __name__ == "__main__":
    main()
