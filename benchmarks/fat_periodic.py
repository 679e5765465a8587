"""Where FAT earns its keep: the `periodic` and `sine` scenarios, FAT-VVEC as a repetitive
controller (restarted window = the load's period) against DVF, DVF at raised gains, and
FAT-VVEC's own PD part (Q_eta = Q_M = 0); the equal-effort comparison (FAT-VVEC held at DVF's
peak voltage by v_max); freeze against the augmented error under actuator limits and its
drift protection; and the robust term's share in the paper's scenario. Pure closed loop
(identical to the co-simulation).

    .venv/bin/python benchmarks/fat_periodic.py
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cosim.metrics import attenuation_db, rms, window_mask
from cosim.scenarios import SCENARIOS
from fmu_controller import make_controller, run_closed_loop
from fmu_plate import PlateModel

STEP = 1e-4
# FAT-VVEC tuned as a repetitive controller: a steep sliding surface (the adaptation's driver
# s = q' + Lambda q then follows the position at the low harmonics), 30 basis terms (the fifth
# harmonic needs them), Q_eta = 3e4; the window is the scenario's period. Lambda = 200 came
# from a coarse grid on `periodic` (Lambda 150-500, Q_eta 1e4-1e5, fat_n 30 or 45): the best
# unclipped, within 0.5 dB of the best at v_max = 466 V.
REPETITIVE = {"Lambda": 200.0, "Q_eta": 3e4, "fat_n": 30}
RUNS = [("dvf", {}), ("dvf G_v=3e3", {"G_v": 3e3}), ("dvf G_v=1.5e4", {"G_v": 1.5e4}),
        ("vvec PD part", {"Lambda": 200.0, "Q_eta": 0.0, "Q_M": 0.0}),
        ("vvec repetitive", REPETITIVE)]
# DVF's gain raised toward its stability limit (G_v = 1.7e4 diverges on `periodic`).
DVF_GAINS = (1e4, 1.5e4, 1.6e4, 1.7e4)
# Limits under which freeze and the augmented error are compared (same gains, same limit).
LIMITS = [("periodic", {"v_max": 350.0}), ("periodic", {"v_max": 100.0}),
          ("periodic", {"slew_rate": 2e5}), ("sine", {"v_max": 300.0}),
          ("sine", {"v_max": 200.0})]


class Scenario:
    """A scenario's plate, load and open-loop reference RMS over its metric window."""

    def __init__(self, name: str) -> None:
        self.spec = SCENARIOS[name]
        self.params = self.spec.plate_params()
        self.force = self.spec.f_ext()
        open_loop = run_closed_loop(PlateModel(self.params), None, self.spec.stop_time, STEP,
                                    self.force)
        self.mask = window_mask(open_loop.t, self.spec.window_start)
        self.reference = rms(open_loop.q[self.mask])

    def run(self, law: str, **gains: Any) -> tuple[float, float]:
        """(attenuation dB in the window, peak V over the run); the FAT laws' window is the
        period."""
        if law == "vvec" and gains.get("Q_eta", 1.0) > 0:
            gains = {"period": self.spec.period, **gains}
        controller = make_controller(law, self.params, **gains)
        result = run_closed_loop(PlateModel(self.params), controller, self.spec.stop_time,
                                 STEP, self.force)
        return (attenuation_db(rms(result.q[self.mask]), self.reference),
                float(np.abs(result.v_act).max()))


def table(name: str) -> list[tuple[str, float, float]]:
    """(run, attenuation dB, peak V) in the scenario's window."""
    scenario = Scenario(name)
    return [(label, *scenario.run(label.split()[0], **gains)) for label, gains in RUNS]


def dvf_limit(scenario: Scenario) -> list[tuple[float, float | None, float | None]]:
    """(G_v, dB, peak V) of DVF at raised gains; None where the loop diverges."""
    rows: list[tuple[float, float | None, float | None]] = []
    for g_v in DVF_GAINS:
        try:
            rows.append((g_v, *scenario.run("dvf", G_v=g_v)))
        except FloatingPointError:  # the plate's step refuses a diverging state
            rows.append((g_v, None, None))
    return rows


def equal_effort() -> tuple[list[tuple[float, float | None, float | None]],
                            list[tuple[str, float, float]], float]:
    """`periodic`: DVF's gain raised to its stability limit, and FAT-VVEC unclipped and held
    by v_max at DVF's peak voltage at its highest stable gain (freeze and augmented); the lead
    (dB) of the better FAT run at equal peak voltage."""
    scenario = Scenario("periodic")
    dvf = dvf_limit(scenario)
    g_v, dvf_db, dvf_volts = [row for row in dvf if row[1] is not None][-1]
    assert dvf_db is not None and dvf_volts is not None
    fat = [("unclipped", *scenario.run("vvec", **REPETITIVE))]
    for mode, label in ((0, "freeze"), (1, "augmented")):
        fat.append((f"v_max = {dvf_volts:.0f} V, {label}",
                    *scenario.run("vvec", v_max=dvf_volts, saturation_adaptation=mode,
                                  **REPETITIVE)))
    lead = dvf_db - min(db for _, db, _ in fat[1:])
    return dvf, fat, lead


def at_field_limit(e_max: float = 1e6) -> list[tuple[str, float, float]]:
    """`periodic` with both laws held at a typical PZT field limit (E_max = 1 kV/mm, 250 V in
    the 0.25 mm patches): DVF at raised gains, the repetitive FAT-VVEC with either adaptation."""
    scenario = Scenario("periodic")
    rows = [(f"DVF, G_v = {g_v:g}", *scenario.run("dvf", G_v=g_v, E_max=e_max))
            for g_v in (3e3, 1.6e4)]
    for mode, label in ((0, "freeze"), (1, "augmented")):
        rows.append((f"FAT-VVEC repetitive, {label}",
                     *scenario.run("vvec", E_max=e_max, saturation_adaptation=mode,
                                   **REPETITIVE)))
    return rows


def saturation_table() -> list[tuple[str, str, float, float]]:
    """(scenario, limit, freeze dB, augmented dB) of the repetitive FAT-VVEC."""
    rows = []
    cache: dict[str, Scenario] = {}
    for name, limit in LIMITS:
        scenario = cache.setdefault(name, Scenario(name))
        frozen, _ = scenario.run("vvec", **limit, **REPETITIVE)
        augmented, _ = scenario.run("vvec", saturation_adaptation=1, **limit, **REPETITIVE)
        text = ", ".join(f"{key} = {value:g}" for key, value in limit.items())
        rows.append((name, text, frozen, augmented))
    return rows


def robust_share() -> list[tuple[str, float]]:
    """The paper's scenario: VVEC, VVEC without its robust term (kappa = 0), DVF (dB)."""
    scenario = Scenario("paper")
    return [(label, scenario.run(law, **gains)[0])
            for label, law, gains in [("vvec", "vvec", {}),
                                      ("vvec kappa=0", "vvec", {"kappa": 0.0}),
                                      ("dvf", "dvf", {})]]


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


# The sigma modification's leakage rate (1/s) compared with the projection below.
SIGMA_LEAK = 3.0


def drift_protection(seconds: int = 5) -> tuple[list[tuple[str, float, float]], float, float]:
    """`sine` at v_max = 200 V with the augmented error over ``seconds``: (drift protection,
    weight norm at the end, RMS q of the last second over the second's); and the unclipped
    repetitive FAT-VVEC's attenuation (dB) on `periodic` with the projection and with the
    sigma modification at SIGMA_LEAK."""
    spec = SCENARIOS["sine"]
    params = spec.plate_params()
    per_second = round(1.0 / STEP)
    rows = []
    for label, gains in (("projection, w_max = 2 N", {"w_max": 2.0}),
                         (f"sigma, sigma_leak = {SIGMA_LEAK:g} 1/s",
                          {"drift": 2, "sigma_leak": SIGMA_LEAK}),
                         ("projection, default w_max = 1e3 N", {})):
        controller = make_controller("vvec", params, period=spec.period, v_max=200.0,
                                     saturation_adaptation=1, **REPETITIVE, **gains)
        result = run_closed_loop(PlateModel(params), controller, float(seconds), STEP,
                                 spec.f_ext())
        growth = rms(result.q[-per_second:]) / rms(result.q[per_second:2 * per_second])
        rows.append((label, controller.weight_norm(), growth))
    periodic = Scenario("periodic")
    projected, _ = periodic.run("vvec", **REPETITIVE)
    leaking, _ = periodic.run("vvec", drift=2, sigma_leak=SIGMA_LEAK, **REPETITIVE)
    return rows, projected, leaking


def main() -> None:
    print("paper (robust term's share):")
    for label, db in robust_share():
        print(f"  {label}: {db:.2f} dB")
    for name in ("periodic", "sine"):
        print(f"\n{name}: {SCENARIOS[name].description}")
        print("| run | attenuation [dB] | peak V |\n|---|---:|---:|")
        for label, db, volts in table(name):
            print(f"| {label} | {db:.1f} | {volts:.0f} |")
    dvf, fat, lead = equal_effort()
    print("\nequal effort on periodic: DVF's gain raised")
    print("| G_v [N s/m] | attenuation [dB] | peak V |\n|---:|---:|---:|")
    for g_v, db, volts in dvf:
        print(f"| {g_v:g} | diverges | - |" if db is None or volts is None
              else f"| {g_v:g} | {db:.1f} | {volts:.0f} |")
    print("| FAT-VVEC repetitive | attenuation [dB] | peak V |\n|---|---:|---:|")
    for label, db, volts in fat:
        print(f"| {label} | {db:.1f} | {volts:.0f} |")
    print(f"lead of FAT-VVEC at DVF's peak voltage: {lead:.1f} dB")
    print("\nperiodic, both held at the field limit E_max = 1 kV/mm (250 V):")
    print("| run | attenuation [dB] | peak V |\n|---|---:|---:|")
    for label, db, volts in at_field_limit():
        print(f"| {label} | {db:.1f} | {volts:.0f} |")
    print("\nrepetitive FAT-VVEC under actuator limits, freeze vs augmented error:")
    print("| scenario | limit | freeze [dB] | augmented [dB] |\n|---|---|---:|---:|")
    for name, limit, frozen, augmented in saturation_table():
        print(f"| {name} | {limit} | {frozen:.1f} | {augmented:.1f} |")
    rows, projected, leaking = drift_protection()
    print("\nsine, v_max = 200 V, augmented error, 5 s: drift protection")
    print("| drift protection | weight norm at 5 s | RMS q 4-5 s / 1-2 s |\n|---|---:|---:|")
    for label, norm, growth in rows:
        print(f"| {label} | {norm:.3g} | {growth:.2f} |")
    print(f"periodic, unclipped: projection {projected:.1f} dB, sigma_leak = {SIGMA_LEAK:g} 1/s "
          f"{leaking:.1f} dB")
    print("\nrepetitive FAT-VVEC, periodic, per second of a 5 s run:")
    for k, value, volts in long_run():
        print(f"  {k}-{k + 1} s: RMS q {value:.3g} m, peak {volts:.0f} V")


if __name__ == "__main__":
    main()
