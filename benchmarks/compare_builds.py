"""Do two sets of FMUs give bit-identical results for the paper's scenario?

    .venv/bin/python benchmarks/compare_builds.py OLD_FMU_DIR NEW_FMU_DIR [--stop-time 2]

Runs the paper's scenario (10 N pulse for 1 s at the centre, 2 modes, 1e-4 s step,
Gauss-Seidel: controller then plate) open loop and with every controller present in both
folders, and reports per run whether every output is bit-identical, and the largest difference
otherwise. Each run is a fresh Python process that sees only fmpy and the FMU's own resources
(not this project's installed source tree), driven by a plain fmpy loop, so each FMU runs the
code it ships. Use it after a refactoring that must not change behaviour: build the FMUs
from the old revision into one folder, from the new one into another, and compare. Exits 1 when
any run differs.
"""

from __future__ import annotations

import argparse
import shutil
import site
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

RUNNER = r"""
import sys, json
import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

plate_path, ctrl_path, stop_time, out = sys.argv[1], sys.argv[2] or None, float(sys.argv[3]), \
    sys.argv[4]
step = 1e-4


def load(path, name):
    md = read_model_description(path)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(path),
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    slave.instantiate()
    slave.setupExperiment(startTime=0.0, stopTime=stop_time)
    slave.enterInitializationMode()
    slave.exitInitializationMode()
    refs = {v.name: v.valueReference for v in md.modelVariables}
    outputs = [v.name for v in md.modelVariables if v.causality == "output"
               and v.type == "Real"]
    return slave, refs, outputs


def indexed(refs, base):
    names = sorted((n for n in refs if n.startswith(base + "[")),
                   key=lambda n: int(n[len(base) + 1:-1]))
    return [refs[n] for n in names]


plate, p_refs, p_out = load(plate_path, "plate")
units = [("plate", plate, p_refs, p_out)]
if ctrl_path:
    ctrl, c_refs, c_out = load(ctrl_path, "ctrl")
    units.append(("ctrl", ctrl, c_refs, c_out))
n_steps = int(round(stop_time / step))
rows = []


def sample():
    row = []
    for _, slave, refs, outs in units:
        row += slave.getReal([refs[n] for n in outs])
    rows.append(row)


sample()
for k in range(n_steps):
    t = k * step
    if ctrl_path:
        ctrl.setReal(indexed(c_refs, "v_sens"), plate.getReal(indexed(p_refs, "v_sens")))
        ctrl.doStep(t, step)
        plate.setReal(indexed(p_refs, "v_act"), ctrl.getReal(indexed(c_refs, "v_act")))
    plate.doStep(t, step)
    sample()
names = [f"{key}.{n}" for key, _, _, outs in units for n in outs]
np.savez(out, names=np.array(names), data=np.array(rows))
"""


def paper_run(fmu_dir: Path, controller: str | None, stop_time: float,
              work: Path) -> dict[str, np.ndarray]:
    """Every Real output of one run, from a process that sees only the FMUs' own code."""
    out = work / f"{fmu_dir.name}_{controller or 'open'}.npz"
    ctrl = str(fmu_dir / f"{controller}.fmu") if controller else ""
    site_packages = [p for p in site.getsitepackages() if Path(p).exists()]
    script = f"import sys; sys.path[:0] = {site_packages!r}\n" + RUNNER
    result = subprocess.run([sys.executable, "-S", "-c", script, str(fmu_dir / "Plate.fmu"),
                             ctrl, repr(stop_time), str(out)], capture_output=True, text=True,
                            cwd=work)
    if result.returncode != 0:
        raise SystemExit(f"{fmu_dir} {controller or 'open loop'} failed:\n{result.stderr}")
    with np.load(out) as archive:
        return dict(zip(archive["names"].tolist(), archive["data"].T, strict=True))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    parser.add_argument("--stop-time", type=float, default=2.0)
    args = parser.parse_args()
    controllers = sorted({p.stem for p in args.old.glob("Controller*.fmu")}
                         & {p.stem for p in args.new.glob("Controller*.fmu")})
    differ = 0
    work = Path(tempfile.mkdtemp(prefix="compare_builds_"))
    for controller in [None, *controllers]:
        old = paper_run(args.old.resolve(), controller, args.stop_time, work)
        new = paper_run(args.new.resolve(), controller, args.stop_time, work)
        label = controller or "open loop"
        if old.keys() != new.keys():
            print(f"{label:<16} different outputs: {sorted(old.keys() ^ new.keys())}")
            differ += 1
            continue
        worst = max(float(np.max(np.abs(old[k] - new[k]))) for k in old)
        identical = all(np.array_equal(old[k], new[k]) for k in old)
        points = len(next(iter(old.values())))
        print(f"{label:<16} {'bit-identical' if identical else f'max |diff| = {worst:.3g}'} "
              f"({len(old)} outputs x {points} points)")
        differ += not identical
    shutil.rmtree(work, ignore_errors=True)
    return 1 if differ else 0


if __name__ == "__main__":
    raise SystemExit(main())
