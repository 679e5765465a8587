"""Sweep throughput on dask.distributed: runs per second with 1 and 2 workers.

    .venv/bin/python benchmarks/bench_sweep.py [--runs-per-controller 8] [--stop-time 0.5]

One sweep (controllers vvec, dvf, ppf x the impulse scenario x a Monte Carlo of plate.E and
plate.zeta[1], plus the open loops) is timed three ways in the same run: the same runs one after
the other in this process without dask (the floor), on a LocalCluster of 1 single-threaded worker
process and on one of 2. Each cluster is warmed up first (FMUs shipped and unpacked, modules
imported) with a sweep of other samples; the timed sweep then writes its rows to a fresh folder.
Parallel efficiency = (runs/s with 2 workers) / (2 x runs/s with 1 worker). It is the product of
how busy the workers were (time inside runs over the time they had: what dask and the client
cost) and of how much slower one run became with 2 workers (cores shared with other processes,
memory bandwidth), both printed. FMUs are built into fmus/ if missing.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from cosim.locate import ensure_fmus  # noqa: E402
from cosim.study import SweepSpec, connect, execute_run, plan, run_sweep  # noqa: E402


def spec(fmus: Path, samples: int, stop_time: float, seed: int) -> SweepSpec:
    return SweepSpec(controllers=["vvec", "dvf", "ppf"], scenarios=["impulse"],
                     vary=["plate.E=10%", "plate.zeta[1]=0.002:0.02"], samples=samples,
                     seed=seed, stop_time=stop_time, fmu_dir=fmus)


def blas_threads(client: object) -> set[int]:
    """The BLAS thread counts the workers' numpy would use."""
    def probe() -> list[int]:
        import numpy  # noqa: F401 - loads the BLAS threadpoolctl reports on
        from threadpoolctl import threadpool_info
        return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]

    per_worker = client.run(probe)  # type: ignore[attr-defined]
    return {n for counts in per_worker.values() for n in counts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs-per-controller", type=int, default=8,
                        help="Monte Carlo samples (runs per controller and the open loop)")
    parser.add_argument("--stop-time", type=float, default=0.5)
    parser.add_argument("--fmus", type=Path, default=ROOT / "fmus")
    args = parser.parse_args()
    ensure_fmus(args.fmus, quiet=True)
    load_before = os.getloadavg()[0]
    timed = spec(args.fmus, args.runs_per_controller, args.stop_time, seed=1)
    runs, blobs = plan(timed)
    print(f"{len(runs)} runs of {args.stop_time:g} s (impulse; vvec, dvf, ppf, open loop); "
          f"{os.cpu_count()} cores")

    # Floor: the same runs one after the other in this process, no dask.
    by_key = {r.key: r for r in runs}
    references: dict[str, dict] = {}
    start = time.perf_counter()
    for run in runs:  # open loops first, as the plan orders them
        reference = references.get(run.reference_key) if run.reference_key else None
        row = execute_run(run, blobs[run.plate_digest],
                          blobs[run.controller_digest] if run.controller_digest else None,
                          reference)
        assert row["status"] == "ok", row["error"]
        if run.reference_key is None:
            references[run.key] = row
    serial = time.perf_counter() - start
    assert len(by_key) == len(runs)
    rates = {"serial, in-process (no dask)": len(runs) / serial}
    busy = {"serial, in-process (no dask)": 1.0}
    per_run = {"serial, in-process (no dask)": serial / len(runs)}
    for workers in (1, 2):
        with connect(workers=workers) as client, tempfile.TemporaryDirectory() as tmp:
            threads = blas_threads(client)
            run_sweep(spec(args.fmus, 2 * workers, args.stop_time, seed=99), Path(tmp) / "warm",
                      client=client, progress=False, report=False)
            start = time.perf_counter()
            result = run_sweep(timed, Path(tmp) / "timed", client=client, progress=False,
                               report=False)
            wall = time.perf_counter() - start
            assert result.computed == len(runs) and result.failed == 0
            label = f"LocalCluster, {workers} worker{'s' if workers > 1 else ''}"
            rates[label] = len(runs) / wall
            # Busy fraction: time the workers spent inside runs over the time they had; the
            # rest is dask's and this client's overhead (scheduling, transfers, row writing).
            busy[label] = float(result.runs["wall_s"].sum()) / (workers * wall)
            per_run[label] = float(result.runs["wall_s"].mean())
            print(f"  {workers} worker(s): BLAS threads per worker {sorted(threads)}")
    print()
    print("| sweep | runs/s | wall time | mean time per run | workers busy |")
    print("|---|---:|---:|---:|---:|")
    for label, rate in rates.items():
        print(f"| {label} | {rate:.2f} | {len(runs) / rate:.1f} s | {per_run[label]:.3f} s | "
              f"{100 * busy[label]:.0f} % |")
    one = rates["LocalCluster, 1 worker"]
    two = rates["LocalCluster, 2 workers"]
    print()
    serial_rate = rates["serial, in-process (no dask)"]
    one_label, two_label = "LocalCluster, 1 worker", "LocalCluster, 2 workers"
    print(f"1 worker / serial: {one / serial_rate:.2f}; parallel efficiency on 2 workers: "
          f"{100 * two / (2 * one):.0f} % = workers busy {100 * busy[two_label]:.0f} % x "
          f"run-time ratio {per_run[one_label] / per_run[two_label]:.2f} "
          f"(1 worker / 2 workers) / busy with 1 worker {100 * busy[one_label]:.0f} %; "
          "load average before/after: "
          f"{load_before:.2f} / {os.getloadavg()[0]:.2f} (other processes compete for the "
          "cores when it exceeds the workers)")


if __name__ == "__main__":
    main()
