"""The tuned, equal-effort contest on the periodic loads: every law's gains tuned by the same
optimiser (``cosim tune``) on `sine` and `periodic` at the same peak budget (250 V by default),
then run, at the same limit, with the load's period off by 1 % and 2 % (the laws keep the
scenario's period), with 1 and 10 mV RMS of seeded white noise on the sensor readings, and
against a truth plate of 24 modes (the nonlinear plate the scenario loads, its design model's
modes and 22 more: spillover in time), and the tuned loop's linear stability (v_max left out) on
the design model and against 12 modes ("-" for a law without a linear model): a tuned gain the
limit alone holds is unstable on both. The tables of docs/guide/which-controller.md.

    .venv/bin/python benchmarks/tuned_contest.py [--workers 2] [--budget 250] [--truth-tuned]

``--truth-tuned``: the contest for a real plate. Every law is tuned with its linear loop stable
against the 24-mode truth plate (``cosim tune --plate-modes 24``: unstable candidates are
refused before they run), the velocity-feedback laws on the modal estimate (DVF, resonant,
FxLMS, FAT-VVEC) behind the roll-off of docs/guide/analysis.md (``spillover.ROLL_OFF``: 200 Hz,
order 4, the estimator at 200 Hz), which they need to be stable there at any useful gain; PPF
(stable at low gains without it) and LQG (no modal estimate) as they are. The resonant law and
FxLMS tune their ``n_harmonics`` too (1 to 5): a resonator or a reference near a residual mode
makes the loop unstable against the truth plate at any gain (the optimiser picks how many
harmonics stay); the resonant law its resonators' damping ``zeta_r`` as well (the roll-off's
phase lag at `periodic`'s 35.5 Hz makes an undamped resonator unstable at any K_r), and
FAT-VVEC tunes its K_ds and a basis from one term up (fat_n = 1:45; the basis's higher
harmonics are resonators near the residual modes too). A law with no stable
candidate in its ranges gets a row that says so. ``--laws DVF,FAT-VVEC`` runs only those rows.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402
from spillover import ROLL_OFF  # noqa: E402

from cosim.frf import LinearLoop  # noqa: E402
from cosim.metrics import attenuation_db, rms, window_mask  # noqa: E402
from cosim.scenarios import SCENARIOS  # noqa: E402
from cosim.sensing import SensorPath  # noqa: E402
from cosim.study import connect  # noqa: E402
from cosim.system import ConfigurationError  # noqa: E402
from cosim.tune import TuneSpec, evaluate, tune  # noqa: E402
from fmu_controller import run_closed_loop  # noqa: E402
from fmu_controller.laws import ModalController  # noqa: E402
from fmu_plate import PlateModel  # noqa: E402
from fmu_plate.model import AmplitudeBlowUp  # noqa: E402

TRUTH_MODES = 12  # the linear stability column
TRUTH_RUN_MODES = 24  # the time run against a truer plate
NOISE_RMS = (1e-3, 1e-2)  # V

# The gains each law is tuned in (ranges wide enough to hold the untuned defaults); the FAT
# law's window is the scenario's period, as every periodic run sets it.
LAWS = [
    ("DVF", "dvf", ["G_v=10:3e4"]),
    ("PPF", "ppf", ["g", "zeta_f=0.02:0.9", "filter_ratio=0.7:1.3"]),
    ("LQG", "lqg", ["lqr_voltage=10:1e5", "kf_force=0.01:100"]),
    ("resonant", "resonant", ["G_v=30:3e4", "K_r=1e3:4e5"]),
    ("FxLMS", "fxlms", ["G_v=30:3e4", "adapt_time=0.15:2"]),
    ("FAT-VVEC", "vvec", ["Lambda=20:500", "Q_eta=100:1e5", "fat_n=10:45"]),
]
ERRORS = (0.01, 0.02)
ROLLED_OFF = ("dvf", "resonant", "fxlms", "vvec")  # behind ROLL_OFF with --truth-tuned
HARMONICS_TUNED = ("resonant", "fxlms")  # and n_harmonics tuned with --truth-tuned
# FAT-VVEC's gains with --truth-tuned: its K_ds too, and a basis from one term up
TRUTH_VVEC = ["Lambda=20:500", "Q_eta=100:1e5", "fat_n=1:45", "K_ds=3:3e3"]


def linearly_stable(scenario: str, law: str, gains: dict[str, float],
                    modes: int | None = None) -> str:
    """Whether the tuned loop is linearly stable on the design model or against a truth plate
    of ``modes`` ("-": the law has no linear model)."""
    spec = SCENARIOS[scenario]
    controller = spec.controller(law, **gains)
    plate = spec.nominal_params()
    plate = plate.with_(n_modes=modes) if modes else plate
    try:
        return "yes" if LinearLoop(plate, controller, 1e-4).stable else "no"
    except Exception:  # noqa: BLE001 - a law without a linear model
        return "-"


class NoisySensors:
    """A controller that reads the sensors through seeded white noise (``SensorPath``)."""

    def __init__(self, controller: ModalController, noise_rms: float, seed: int = 0) -> None:
        self.controller = controller
        self.channel = SensorPath(noise_rms=noise_rms, seed=seed).channel(controller.n_patches)

    def __getattr__(self, name: str) -> object:
        return getattr(self.controller, name)

    def step(self, t: float, h: float, v_sens: np.ndarray) -> np.ndarray:
        return self.controller.step(t, h, self.channel(np.asarray(v_sens)))


def attenuation(scenario: str, law: str, gains: dict[str, float], noise_rms: float = 0.0,
                modes: int | None = None) -> str:
    """The tuned law's attenuation (dB, against the open loop on the same plate) with sensor
    noise or against a truth plate of ``modes``, or how the run ended."""
    spec = SCENARIOS[scenario]
    params = spec.plate_params()
    params = params.with_(n_modes=modes) if modes else params
    step = 1e-4
    open_loop = run_closed_loop(PlateModel(params), None, spec.stop_time, step, spec.f_ext())
    mask = window_mask(open_loop.t, spec.window_start)
    controller = spec.controller(law, **gains)
    used = NoisySensors(controller, noise_rms) if noise_rms else controller
    try:
        with np.errstate(over="raise", invalid="raise"):
            run = run_closed_loop(PlateModel(params), used, spec.stop_time, step, spec.f_ext())
    except (AmplitudeBlowUp, FloatingPointError):
        return "diverged"
    return f"{attenuation_db(rms(run.q[mask]), rms(open_loop.q[mask])):.1f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--budget", type=float, default=250.0)
    parser.add_argument("--laws", default=None, metavar="LABEL,...",
                        help="only these rows, e.g. DVF,FAT-VVEC (default: all)")
    parser.add_argument("--truth-tuned", action="store_true",
                        help=f"tune for stability against {TRUTH_RUN_MODES} modes, the "
                             "velocity-feedback laws behind the roll-off")
    args = parser.parse_args()
    with connect(args.workers) as client:
        for scenario in ("periodic", "sine"):
            how = f", stable against {TRUTH_RUN_MODES} modes" if args.truth_tuned else ""
            print(f"\n`{scenario}`, tuned at {args.budget:g} V{how}:")
            print(f"| law | tuned gains | exact [dB] | +1 % [dB] | +2 % [dB] | 1 mV noise "
                  f"[dB] | 10 mV noise [dB] | {TRUTH_RUN_MODES} modes [dB] | linear: design | "
                  f"{TRUTH_MODES} modes |\n|---|---|---:|---:|---:|---:|---:|---:|---|---|")
            for label, law, gains in LAWS:
                if args.laws is not None and label not in args.laws.split(","):
                    continue
                held = dict(ROLL_OFF) if args.truth_tuned and law in ROLLED_OFF else {}
                modes = TRUTH_RUN_MODES if args.truth_tuned else None
                if args.truth_tuned and law in HARMONICS_TUNED:
                    gains = [*gains, "n_harmonics=1:5"]
                if args.truth_tuned and law == "resonant":
                    gains = ["G_v=30:3e4", "K_r=10:4e5", "zeta_r=0.001:0.3", "n_harmonics=1:5"]
                if args.truth_tuned and law == "vvec":
                    gains = TRUTH_VVEC
                spec = TuneSpec(law, gains, scenario=scenario, budget_peak_v=args.budget,
                                seed=1, fixed=held, plate_modes=modes)
                with tempfile.TemporaryDirectory() as out:
                    try:
                        result = tune(spec, out, client=client)
                    except ConfigurationError as exc:  # no feasible candidate in the ranges
                        print(f"| {label} | {exc} |", flush=True)
                        continue
                tuned = result.tuned_gains
                shown = ", ".join(f"{k} = {v:.3g}" for k, v in tuned.items())
                cells = [f"{result.best['attenuation_db']:.1f}"]
                for error in ERRORS:
                    off = TuneSpec(law, gains, scenario=scenario, budget_peak_v=args.budget,
                                   period_error=error, fixed=held)
                    row = evaluate(off, tuned)
                    cells.append(f"{row['attenuation_db']:.1f}" if row["status"] == "ok"
                                 else row["status"].split(":")[0])
                chosen = spec.controller_gains(tuned)
                cells += [attenuation(scenario, law, chosen, noise_rms=noise)
                          for noise in NOISE_RMS]
                cells.append(attenuation(scenario, law, chosen, modes=TRUTH_RUN_MODES))
                cells += [linearly_stable(scenario, law, chosen),
                          linearly_stable(scenario, law, chosen, TRUTH_MODES)]
                print(f"| {label} | {shown} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
