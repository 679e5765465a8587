"""Spillover: how far each built-in law's gain can go against truth plates with more modes
than its 2-mode design model (the table of the user guide, docs/guide/analysis.md, "Spillover").

    .venv/bin/python benchmarks/spillover.py [--modes 2,3,4,6,12,24]

For each law with a linear model, the largest stable value of its main gain (the others at
their defaults) from the sampled-data linear loop (``cosim.frf.largest_stable_gain``), and
whether the default gains are stable, with the growing pole's plate mode when they are not.
The analysis is checked against time runs in ``tests/test_truth_plate.py``.

``--figure PATH``: the largest stable loop gain of DVF, PPF and VVEC (as a multiple of its
default) and the closed-loop damping ratio of CPPF's two design modes against 2 to 48 modes
(the figure in ``docs/figures/spillover.png``).

``--rolloff``: the same loop with a Butterworth low-pass on every sensor voltage ahead of the
controller (its discrete state space composed with the controller's linear model), for DVF,
to see whether a sensor roll-off alone restores stability against the truth plates.

``--protection``: DVF, PPF and VVEC with the residual-mode observer (``observer_modes = 24``)
and with the roll-off (``ROLL_OFF``: ``sensor_lowpass_hz``, ``sensor_lowpass_order``,
``est_bandwidth``) against truth plates of 2 to 48 modes, the 24-mode plate with its Young's
modulus 5 % off and a 48-mode plate with less damping, and the damping the law adds to its two
modes against 24 modes (the trade-off table of docs/guide/analysis.md).
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy import signal

from cosim.frf import DiscreteController, LinearLoop, controller_model, largest_stable_gain
from fmu_controller import make_controller
from fmu_plate import PlateParams

STEP = 1e-4
DEFAULT_MODES = "2,3,4,6,12,24"
# law, its loop gain (None: the law has none that scales the loop alone), the range searched
LAWS = (("dvf", "G_v", 0.01, 1e5), ("ppf", "g", 1e-4, 0.999), ("vvec", "K_ds", 0.01, 1e5),
        ("fbl", None, 0, 0), ("bsc", None, 0, 0), ("cppf", "g", 1e-4, 0.999))


def with_sensor_lowpass(model: DiscreteController, corner_hz: float, order: int,
                        n_patches: int) -> DiscreteController:
    """``model`` behind a Butterworth low-pass (bilinear, prewarped) on each sensor voltage."""
    sos = signal.butter(order, corner_hz, fs=1 / STEP, output="sos")
    a, b, c, d = signal.zpk2ss(*signal.sos2zpk(sos))
    eye = np.eye(n_patches)
    fa, fb, fc, fd = (np.kron(eye, m) for m in (a, b, c, d))
    nf, nc = fa.shape[0], model.A.shape[0]
    big = np.zeros((nf + nc, nf + nc))
    big[:nf, :nf], big[nf:, :nf], big[nf:, nf:] = fa, model.B @ fc, model.A
    return DiscreteController(big, np.vstack([fb, model.B @ fd]),
                              np.hstack([model.D @ fc, model.C]), model.D @ fd, model.exact)


def rolloff_table(counts: list[int]) -> None:
    design = PlateParams()
    print("| DVF G_v | corner, order | " + " | ".join(f"{n} modes" for n in counts) + " |")
    print("|---|---|" + "---|" * len(counts))
    for g_v in (30.0, 100.0, 300.0):
        model = controller_model(make_controller("dvf", design, G_v=g_v), STEP)
        assert model is not None
        for corner, order in ((None, 0), (150.0, 2), (400.0, 2), (1000.0, 2), (400.0, 4)):
            used = model if corner is None else with_sensor_lowpass(model, corner, order,
                                                                   design.n_patches)
            cells = ["stable" if LinearLoop(PlateParams(n_modes=n), used, STEP).stable
                     else "unstable" for n in counts]
            shown = "none" if corner is None else f"{corner:g} Hz, {order}"
            print(f"| {g_v:g} | {shown} | " + " | ".join(cells) + " |")


ROLL_OFF = (("sensor_lowpass_hz", 200.0), ("sensor_lowpass_order", 4),
            ("est_bandwidth", 2 * np.pi * 200.0))
"""The roll-off of the table: a 4th-order Butterworth at 200 Hz, the estimator at 200 Hz."""


def protection_table(counts: list[int]) -> None:
    design = PlateParams()
    truths = [(f"{n} modes", PlateParams(n_modes=n)) for n in counts] + [
        (f"24 modes, E {factor:+.0%}", PlateParams(n_modes=24, E=design.E * (1 + factor)))
        for factor in (0.05, -0.05)] + [
        ("48 modes, zeta 0.002", PlateParams(n_modes=48, zeta=0.002))]
    print("| law, gain | estimator | " + " | ".join(name for name, _ in truths)
          + " | damping of (1,1), (2,1) against 24 modes |")
    print("|---|---|" + "---|" * (len(truths) + 1))
    observer = (("observer_modes", 24),)
    cases = (("dvf", "G_v", 300.0, ((), observer, ROLL_OFF)),
             ("dvf", "G_v", 80.0, ((), ROLL_OFF)),
             ("ppf", "g", 0.5, ((), observer, ROLL_OFF)),
             ("ppf", "g", 0.05, ((), ROLL_OFF)),
             ("vvec", "K_ds", 300.0, ((), observer, ROLL_OFF)),
             ("vvec", "K_ds", 30.0, ((), ROLL_OFF)))
    for law, gain, value, settings in cases:
        for setting in settings:
            controller = make_controller(law, design, **{gain: value}, **dict(setting))
            stable = [LinearLoop(truth, controller, STEP).stable for _, truth in truths]
            cells = ["stable" if ok else "**unstable**" for ok in stable]
            if setting is observer:
                shown, damping = "observer_modes = 24", "as on the design model"
            else:
                shown = "roll-off" if setting is ROLL_OFF else "per-mode (default)"
                against_24 = LinearLoop(PlateParams(n_modes=24), controller, STEP)
                damping = ", ".join(f"{row.damping_closed:.3f}"
                                    for row in against_24.mode_damping()[:2]) \
                    if against_24.stable else "-"
            print(f"| {law}, {gain} = {value:g} | {shown} | " + " | ".join(cells)
                  + f" | {damping} |")


def figure(path: str) -> None:
    from cosim.plotting import pyplot

    plt = pyplot()
    design = PlateParams()
    counts = list(range(2, 13)) + [16, 20, 24, 32, 48]
    fig, (left, right) = plt.subplots(1, 2, figsize=(9.0, 3.4))
    for law, gain, low, high in LAWS:
        if gain is None or law == "cppf":
            continue
        default = getattr(make_controller(law, design).gains, gain)
        ratios = []
        for n in counts:
            limit = largest_stable_gain(PlateParams(n_modes=n), lambda g, law=law, gain=gain:
                                        make_controller(law, design, **{gain: g}), low, high,
                                        STEP)
            ratios.append(np.nan if limit is None else limit / default)
        left.semilogy(counts, ratios, "o-", ms=3, label=f"{law} ({gain} = {default:g})")
    left.axhline(1.0, color="k", lw=0.8, ls="--")
    left.set_xlabel("truth plate: the N lowest modes")
    left.set_ylabel("largest stable gain / default")
    left.set_title("laws on the 2-mode modal estimate", fontsize=10)
    left.legend(fontsize=8)
    damping = np.array([[row.damping_closed for row in LinearLoop(
        PlateParams(n_modes=n), make_controller("cppf", design), STEP).mode_damping()[:2]]
        for n in counts])
    right.plot(counts, damping[:, 0], "o-", ms=3, label="mode (1,1)")
    right.plot(counts, damping[:, 1], "o-", ms=3, label="mode (2,1)")
    right.axhline(design.zeta, color="k", lw=0.8, ls="--", label="open loop")
    right.set_ylim(0, None)
    right.set_xlabel("truth plate: the N lowest modes")
    right.set_ylabel("closed-loop damping ratio")
    right.set_title("CPPF (collocated), g = 0.5: stable throughout", fontsize=10)
    right.legend(fontsize=8)
    for ax in (left, right):
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=100, metadata={"Software": None})
    print(f"wrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--modes", default=DEFAULT_MODES,
                        help="truth plates: the N lowest modes each (default 2,3,4,6,12,24)")
    parser.add_argument("--figure", default=None, metavar="PATH",
                        help="write the spillover figure (PNG) instead of the table")
    parser.add_argument("--protection", action="store_true",
                        help="the residual-mode observer's table instead of the laws' table")
    parser.add_argument("--rolloff", action="store_true",
                        help="DVF behind a sensor low-pass instead of the table of the laws")
    args = parser.parse_args()
    counts = [int(m) for m in args.modes.split(",")]
    if args.rolloff:
        rolloff_table(counts)
        return
    if args.protection:
        protection_table([2, 6, 12, 24, 48] if args.modes == DEFAULT_MODES else counts)
        return
    if args.figure:
        figure(args.figure)
        return
    design = PlateParams()  # the controllers' nominal model: the 2 lowest modes
    print("| law | gain | " + " | ".join(f"{n} modes" for n in counts) + " |")
    print("|---|---|" + "---|" * len(counts))
    for law, gain, low, high in LAWS:
        cells = []
        for n in counts:
            truth = PlateParams(n_modes=n)
            growing = LinearLoop(truth, make_controller(law, design), STEP).fastest_growing()
            verdict = "stable" if growing is None else \
                f"unstable ({growing.mode[0]},{growing.mode[1]})"
            if gain is not None:
                limit = largest_stable_gain(truth, lambda g, law=law, gain=gain: make_controller(
                    law, design, **{gain: g}), low, high, STEP)
                bound = "none" if limit is None else "any" if limit == high else \
                    f"< {limit:.3g}"
                verdict = f"{bound}; default {verdict}"
            cells.append(verdict)
        shown = "defaults" if gain is None else \
            f"{gain} (default {getattr(make_controller(law, design).gains, gain):g})"
        print(f"| {law} | {shown} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
