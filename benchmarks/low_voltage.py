"""The voltage each built-in law needs on the paper's plate, against the patch size: the paper's
25 mm patches, larger ones at the same centres, and the `low-voltage` scenario (100 mm patches
on the plate and in the controllers, PPF g = 0.3, DOB dob_share = 0.8). Pure closed loop, which
the co-simulation reproduces (`cosim compare --scenario low-voltage` prints the same numbers
through the FMUs).

    .venv/bin/python benchmarks/low_voltage.py
"""

from __future__ import annotations

import numpy as np

from cosim.metrics import attenuation_db, rms, settling_time, window_mask
from cosim.scenarios import LOW_VOLTAGE_PATCH, SCENARIOS, Scenario
from fmu_controller import CONTROLLERS, run_closed_loop
from fmu_plate import PlateModel

STEP = 1e-4
LIMIT = 200.0  # V
SIZES = (0.025, 0.05, 0.075, LOW_VOLTAGE_PATCH, 0.15)  # m, square patches


def law_table(scenario: Scenario) -> list[tuple[str, float, float, float, float]]:
    """(law, attenuation dB, settling s, peak V, RMS V in the window) of every built-in law as
    the scenario configures it."""
    plate = scenario.plate_params()
    open_loop = run_closed_loop(PlateModel(plate), None, scenario.stop_time, STEP,
                                scenario.f_ext())
    mask = window_mask(open_loop.t, scenario.window_start)
    threshold = 0.05 * np.abs(open_loop.q[mask]).max()
    rows = []
    for name in CONTROLLERS:
        r = run_closed_loop(PlateModel(plate), scenario.controller(name), scenario.stop_time, STEP,
                            scenario.f_ext())
        rows.append((name, attenuation_db(rms(r.q[mask]), rms(open_loop.q[mask])),
                     settling_time(r.t, r.q, threshold, scenario.window_start),
                     float(np.abs(r.v_act).max()), rms(r.v_act[mask])))
    return rows


def main() -> None:
    paper, low = SCENARIOS["paper"], SCENARIOS["low-voltage"]
    print("modal force per volt of one patch and peak voltage at every law's default gains, "
          "paper's load case:")
    print("| patch | (1,1) [N/V] | (2,1) [N/V] | " + " | ".join(CONTROLLERS) + " |")
    print("|---|---:|---:|" + "---:|" * len(CONTROLLERS))
    for size in SIZES:
        scenario = Scenario(f"{size * 1e3:g} mm", "", paper.stop_time, paper.window_start,
                            shared_changes={"patch_a": size, "patch_b": size})
        actuator = PlateModel(scenario.plate_params()).actuator
        peaks = [f"{volts:.0f}" for _, _, _, volts, _ in law_table(scenario)]
        print(f"| {size * 1e3:g} mm | {abs(actuator[0, 0]):.3g} | {abs(actuator[1, 0]):.3g} | "
              + " | ".join(peaks) + " |")
    print(f"\n{low.name}: {low.description}")
    print("| law | setting | attenuation [dB] | settling [s] | peak V | RMS V |")
    print("|---|---|---:|---:|---:|---:|")
    worst = 0.0
    for name, db, settle, peak, rms_v in law_table(low):
        setting = ", ".join(f"{k} = {v:g}" for k, v in low.law_changes.get(name, {}).items())
        print(f"| {name} | {setting or 'defaults'} | {db:.1f} | {settle:.3f} | {peak:.0f} | "
              f"{rms_v:.1f} |")
        worst = max(worst, peak)
    print(f"\nhighest peak {worst:.0f} V: " + ("under" if worst < LIMIT else "NOT under")
          + f" {LIMIT:.0f} V")


if __name__ == "__main__":
    main()
