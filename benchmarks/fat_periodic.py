"""Where FAT earns its keep: the `periodic` and `sine` scenarios, FAT-VVEC as a repetitive
controller (restarted window = the load's period) against DVF, DVF at raised gains, and
FAT-VVEC's own PD part (Q_eta = Q_M = 0); and the robust term's share in the paper's scenario.
Pure closed loop (identical to the co-simulation).

    .venv/bin/python benchmarks/fat_periodic.py
"""

from __future__ import annotations

import numpy as np

from cosim.metrics import attenuation_db, rms, window_mask
from cosim.scenarios import SCENARIOS
from fmu_controller import make_controller, run_closed_loop
from fmu_plate import PlateModel

STEP = 1e-4
# FAT-VVEC tuned as a repetitive controller: a steeper sliding surface (the adaptation's driver
# s = q' + Lambda q then follows the position at the low harmonics), 30 basis terms (the fifth
# harmonic needs them), Q_eta = 3e4; the window is the scenario's period.
REPETITIVE = {"Lambda": 300.0, "Q_eta": 3e4, "fat_n": 30}
RUNS = [("dvf", {}), ("dvf G_v=3e3", {"G_v": 3e3}), ("dvf G_v=1.5e4", {"G_v": 1.5e4}),
        ("vvec PD part", {"Lambda": 300.0, "Q_eta": 0.0, "Q_M": 0.0}),
        ("vvec repetitive", REPETITIVE)]


def table(name: str) -> list[tuple[str, float, float]]:
    """(run, attenuation dB, peak V) in the scenario's window."""
    scenario = SCENARIOS[name]
    params = scenario.plate_params()
    force = scenario.f_ext()
    open_loop = run_closed_loop(PlateModel(params), None, scenario.stop_time, STEP, force)
    mask = window_mask(open_loop.t, scenario.window_start)
    reference = rms(open_loop.q[mask])
    rows = []
    for label, gains in RUNS:
        law = label.split()[0]
        settings = dict(gains)
        if label == "vvec repetitive":
            settings["period"] = scenario.period
        result = run_closed_loop(PlateModel(params), make_controller(law, params, **settings),
                                 scenario.stop_time, STEP, force)
        rows.append((label, attenuation_db(rms(result.q[mask]), reference),
                     float(np.abs(result.v_act).max())))
    return rows


def robust_share() -> list[tuple[str, float]]:
    """The paper's scenario: VVEC, VVEC without its robust term (kappa = 0), DVF (dB)."""
    scenario = SCENARIOS["paper"]
    params = scenario.plate_params()
    open_loop = run_closed_loop(PlateModel(params), None, scenario.stop_time, STEP)
    mask = window_mask(open_loop.t, scenario.window_start)
    reference = rms(open_loop.q[mask])
    rows = []
    for label, law, gains in [("vvec", "vvec", {}), ("vvec kappa=0", "vvec", {"kappa": 0.0}),
                              ("dvf", "dvf", {})]:
        result = run_closed_loop(PlateModel(params), make_controller(law, params, **gains),
                                 scenario.stop_time, STEP)
        rows.append((label, attenuation_db(rms(result.q[mask]), reference)))
    return rows


def long_run(seconds: int = 5) -> list[tuple[int, float, float]]:
    """The repetitive FAT-VVEC over a longer `periodic` run: (second, RMS q [m], peak V)."""
    scenario = SCENARIOS["periodic"]
    params = scenario.plate_params()
    controller = make_controller("vvec", params, period=scenario.period, **REPETITIVE)
    result = run_closed_loop(PlateModel(params), controller, float(seconds), STEP,
                             scenario.f_ext())
    per_second = round(1.0 / STEP)
    rows = []
    for k in range(seconds):
        part = slice(k * per_second, (k + 1) * per_second)
        rows.append((k, rms(result.q[part]), float(np.abs(result.v_act[part]).max())))
    return rows


def main() -> None:
    print("paper (robust term's share):")
    for label, db in robust_share():
        print(f"  {label}: {db:.2f} dB")
    for name in ("periodic", "sine"):
        print(f"\n{name}: {SCENARIOS[name].description}")
        print("| run | attenuation [dB] | peak V |\n|---|---:|---:|")
        for label, db, volts in table(name):
            print(f"| {label} | {db:.1f} | {volts:.0f} |")
    print("\nrepetitive FAT-VVEC, periodic, per second of a 5 s run:")
    for k, value, volts in long_run():
        print(f"  {k}-{k + 1} s: RMS q {value:.3g} m, peak {volts:.0f} V")


if __name__ == "__main__":
    main()
