"""Cost of the plate model's hot paths: one sigma(q) evaluation and one 1e-4 s step.

    .venv/bin/python benchmarks/bench_plate.py [--markdown]

Prints the median over repeated timings for N = 2, 6, 12 and 20 modes (square-ish paper plate,
nonlinear, immovable edges, amplitudes of a few micrometres, two patch pairs), the number of
stress-function terms the membrane coupling uses and the non-zero fraction of the stacked stress
matrices, and the step of the pure API (``PlateModel.step``: the native kernel when built)
against the numpy reference (``step_reference``), measured in the same run.
"""

from __future__ import annotations

import argparse
import statistics
import timeit

import numpy as np

from fmu_plate import PlateModel, PlateParams


def median_seconds(func: object, number: int, repeat: int) -> float:
    times = timeit.repeat(func, number=number, repeat=repeat)  # type: ignore[arg-type]
    return statistics.median(times) / number


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--modes", type=int, nargs="+", default=[2, 6, 12, 20])
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--markdown", action="store_true", help="print a Markdown table")
    args = parser.parse_args()
    if args.markdown:
        print("| N modes | stress terms | non-zeros of G_s | sigma(q) | substeps | step, numpy "
              "reference | step, pure API | speed-up |")
        print("|---:|---:|---:|---:|---:|---:|---:|---:|")
    else:
        print(f"{'N':>4} {'terms':>6} {'nnz G':>7} {'sigma(q) [us]':>14} {'substeps':>9} "
              f"{'numpy step [us]':>16} {'API step [us]':>14} {'speed-up':>9}")
    for n in args.modes:
        model = PlateModel(PlateParams(n_modes=n))
        rng = np.random.default_rng(0)
        x = np.concatenate([rng.normal(size=n) * 5e-6, rng.normal(size=n) * 1e-3])
        q = x[:n]
        v_act = np.zeros(model.n_patches)
        sigma = median_seconds(lambda q=q, m=model: m.membrane.force(q), 5000, args.repeat)
        step = median_seconds(lambda x=x, m=model, v=v_act: m.step(x, 0.0, 1e-4, v), 500,
                              args.repeat)
        reference = median_seconds(
            lambda x=x, m=model, v=v_act: m.step_reference(x, 0.0, 1e-4, v), 500, args.repeat)
        g = model.membrane.g_stacked
        nnz = f"{100 * np.count_nonzero(g) / g.size:.1f} %"
        api = f"{step * 1e6:.1f}" + ("" if model.native else " (numpy: no kernel)")
        if args.markdown:
            print(f"| {n} | {model.membrane.n_terms} | {nnz} | {sigma * 1e6:.1f} µs | "
                  f"{model.substeps(x, 1e-4)} | {reference * 1e6:.1f} µs | {api} µs | "
                  f"{reference / step:.1f} |")
        else:
            print(f"{n:>4} {model.membrane.n_terms:>6} {nnz:>7} {sigma * 1e6:>14.2f} "
                  f"{model.substeps(x, 1e-4):>9} {reference * 1e6:>16.1f} {api:>14} "
                  f"{reference / step:>9.1f}")


if __name__ == "__main__":
    main()
