"""``cosim frf``: frequency responses (analytic and measured), margins and closed-loop damping."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from fmu_plate import PlateModel

from .. import frf
from ..locate import ensure_fmus, run_labels, truth_plate
from ..master import ConfigurationError, CoSimulationError
from ..system import GAUSS_SEIDEL, JACOBI
from .common import common_options, plate_modes_option


def parse_frequencies(text: str) -> list[float]:
    """'10,50.5,100' -> [10.0, 50.5, 100.0] (Hz)."""
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigurationError(f"--frequencies {text!r}: a comma-separated list of numbers "
                                 "in Hz, e.g. 50,100,200") from None
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise ConfigurationError(f"--frequencies {text!r}: every frequency must be > 0 Hz")
    return values


def add_commands(sub: argparse._SubParsersAction) -> None:
    """Add ``frf``."""
    p = sub.add_parser(
        "frf", help="frequency responses, margins and closed-loop damping",
        description="Frequency responses of the plate (each actuator to each sensor, f_ext to "
        "w_probe) or of the closed loop with a controller: analytic from the modal model and "
        "the controller's linear model (sample-and-hold and the ordering's delay included), "
        "and measured through the FMUs with a stepped sine through the master. Writes frf.csv "
        "and bode.png, prints the gain and phase margins and the damping of each mode where "
        "a linear model exists. With --frequencies: one channel (--input, --output) at those "
        "frequencies; frf.csv then has exactly the columns " + ", ".join(
            frf.SINGLE_CHANNEL_COLUMNS) + ".")
    p.add_argument("--controller", default=None, metavar="NAME|PATH",
                   help="a built-in law or a controller FMU (default: the plate alone)")
    p.add_argument("--input", default=None, metavar="NAME",
                   help="f_ext (N) or v_act[k] (V, plate alone only); default f_ext")
    p.add_argument("--output", default=None, metavar="NAME",
                   help="w_probe (m), v_sens[k] (V), q[i] (m) or qd[i] (m/s); default w_probe")
    p.add_argument("--frequencies", default=None, metavar="F1,F2,...",
                   help="frequencies in Hz for one channel (the scripted form)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="parameter on every FMU that has NAME; plate.NAME / ctrl.NAME for one")
    p.add_argument("--step", type=float, default=1e-4, help="communication step in s")
    p.add_argument("--ordering", default=GAUSS_SEIDEL, choices=[GAUSS_SEIDEL, JACOBI])
    p.add_argument("--amplitude", type=float, default=None,
                   help="stepped-sine amplitude (default 0.01 N for f_ext, 1 V for v_act)")
    p.add_argument("--settle", type=float, default=None,
                   help="s of each stepped-sine run before the measured periods (default: "
                        "seven time constants of the slowest mode, at most 4 s)")
    p.add_argument("--no-measure", action="store_true",
                   help="analytic only (measured columns are nan)")
    plate_modes_option(p)
    common_options(p, "out/frf")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        return _run(args)
    except ConfigurationError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except CoSimulationError as exc:
        print(f"error: the stepped-sine run failed: {exc}", file=sys.stderr)
        return 1


def _run(args: argparse.Namespace) -> int:
    fmu_dir = Path(args.fmus)
    ensure_fmus(fmu_dir, args.quiet)
    plate_fmu = truth_plate(fmu_dir, args.plate_modes, args.quiet)
    ctrl_fmu = run_labels([args.controller], fmu_dir)[0][1] if args.controller else None
    if not (math.isfinite(args.step) and args.step > 0):
        raise ConfigurationError(f"--step must be > 0 s (got {args.step!r})")
    plate, controller = frf.pure_models(plate_fmu, ctrl_fmu, args.set, skip_foreign=False)
    loop = None
    if ctrl_fmu is None or controller is not None:
        loop = frf.LinearLoop(plate, controller, args.step, args.ordering)
    if args.settle is not None:
        frf.check_settle(args.settle)
    settle = args.settle if args.settle is not None else frf.default_settle(loop, plate)
    if args.settle is None and settle >= 4.0 and not args.no_measure and not args.quiet:
        print("note: the slowest transient decays over more than the 4 s each stepped-sine run "
              "waits (an adaptive law's integral action?); --settle sets a longer wait",
              file=sys.stderr)
    plan = frf.StepPlan(settle=settle)
    out = Path(args.out)
    say = (lambda _m: None) if args.quiet else (lambda m: print(m, file=sys.stderr))
    closed = ctrl_fmu is not None
    label = "closed loop" if closed else "plate"

    if args.frequencies is not None:
        freqs = parse_frequencies(args.frequencies)
        frf.check_frequencies(freqs, args.step, 0.0 if args.no_measure else frf.LOWEST_FREQUENCY)
        channel = (args.input or "f_ext", args.output or "w_probe")
        if loop is not None:  # validates the names before any run
            analytic = loop.response(*channel, freqs)
        else:
            analytic = None
            frf.LinearLoop(plate, None, args.step).plant.output_row(channel[1])
        measured = None
        if not args.no_measure:
            measured = frf.measure(plate_fmu, ctrl_fmu, channel[0], [channel[1]], freqs, plan,
                                   args.set, args.step, args.ordering, args.amplitude,
                                   say)[channel[1]]
        path = frf.write_single_channel_csv(out / "frf.csv", freqs, analytic, measured)
        curves, points = {}, {}
        key = f"{channel[0]} -> {channel[1]} ({label})"
        unit = frf.channel_unit(*channel)
        if loop is not None:
            dense = _dense_grid(plate, args.step, freqs)
            curves[key] = (dense, loop.response(*channel, dense), unit)
        if measured is not None:
            points[key] = (np.array(freqs), measured)
            if key not in curves:
                curves[key] = (np.array(freqs), measured, unit)
        frf.plot_bode(out / "bode.png", curves, points, title=_title(args))
        _print_table(freqs, analytic, measured, frf.channel_unit(*channel))
    else:
        path = _overview(args, plate, loop, plate_fmu, ctrl_fmu, plan, out, say)
    _report(loop, controller, args, out)
    print(f"frf.csv, bode.png and analysis.json in {out} ({path.name})")
    return 0


def _title(args: argparse.Namespace) -> str:
    who = args.controller or "plate alone"
    return f"{who}, step {args.step:g} s, {args.ordering}"


def _dense_grid(plate, step: float, extra) -> np.ndarray:  # noqa: ANN001
    model = PlateModel(plate.with_(nonlinear=False))
    top = min(0.5 / step * 0.99, max(2000.0, 1.5 * max(extra)))
    base = [np.geomspace(10.0, top, 600)]
    for w in model.omega:
        f0 = w / (2 * math.pi)
        base.append(np.linspace(0.9 * f0, 1.1 * f0, 200))
    grid = np.unique(np.concatenate(base + [np.asarray(extra, dtype=float)]))
    return grid[grid < 0.5 / step]


def _overview(args, plate, loop, plate_fmu, ctrl_fmu, plan, out, say) -> Path:  # noqa: ANN001
    """Every actuator to every sensor and f_ext to w_probe (plate), or f_ext to w_probe and the
    sensors (closed loop), measured at a few frequencies around the modes.
    """
    model = PlateModel(plate.with_(nonlinear=False))
    p = model.n_patches
    f_modes = model.omega / (2 * math.pi)
    freqs = frf.overview_frequencies(f_modes, args.step, modelled=loop is not None)
    sensors = [f"v_sens[{k + 1}]" for k in range(p)]
    inputs = {"f_ext": ["w_probe", *sensors]}
    if ctrl_fmu is None:
        inputs |= {f"v_act[{k + 1}]": sensors for k in range(p)}
    channels, curves, points = {}, {}, {}
    dense = _dense_grid(plate, args.step, freqs)
    label = "closed loop" if ctrl_fmu is not None else "plate"
    for input_name, outputs in inputs.items():
        measured = {}
        if not args.no_measure:
            measured = frf.measure(plate_fmu, ctrl_fmu, input_name, outputs, freqs, plan,
                                   args.set, args.step, args.ordering, args.amplitude, say)
        for output_name in outputs:
            key = f"{input_name}->{output_name}"
            analytic = loop.response(input_name, output_name, freqs) if loop else None
            channels[key] = (analytic, measured.get(output_name))
            if output_name in ("w_probe", "v_sens[1]"):
                name = f"{input_name} -> {output_name} ({label})"
                unit = frf.channel_unit(input_name, output_name)
                if loop is not None:
                    curves[name] = (dense, loop.response(input_name, output_name, dense), unit)
                if output_name in measured:
                    points[name] = (np.array(freqs), measured[output_name])
                    curves.setdefault(name, (np.array(freqs), measured[output_name], unit))
    if ctrl_fmu is not None:
        open_loop = frf.LinearLoop(plate, None, args.step)
        curves["f_ext -> w_probe (plate alone)"] = (
            dense, open_loop.response("f_ext", "w_probe", dense), "m/N")
    frf.plot_bode(out / "bode.png", {k: v for k, v in curves.items() if v[2] == "m/N"},
                  points, title=_title(args))
    return frf.write_channels_csv(out / "frf.csv", freqs, channels)


def _print_table(freqs, analytic, measured, unit: str) -> None:  # noqa: ANN001
    print(f"{'f [Hz]':>10} {'|H| analytic':>14} {'phase':>8} {'|H| measured':>14} {'phase':>8}"
          f"   [{unit}, deg]")
    for j, f in enumerate(freqs):
        a = f"{abs(analytic[j]):14.5g} {frf.phase_deg(analytic[j:j + 1])[0]:8.2f}" \
            if analytic is not None else f"{'-':>14} {'-':>8}"
        m = f"{abs(measured[j]):14.5g} {frf.phase_deg(measured[j:j + 1])[0]:8.2f}" \
            if measured is not None else f"{'-':>14} {'-':>8}"
        print(f"{f:10.4g} {a} {m}")


def _report(loop, controller, args, out: Path) -> None:  # noqa: ANN001
    """Print and save the margins and the damping of each mode."""
    info: dict = {"controller": args.controller, "step": args.step, "ordering": args.ordering,
                  "parameters": list(args.set), "plate_modes": [list(m) for m in
                                                                loop.plant.model.modes]
                  if loop is not None else None}
    if loop is None:
        print(f"no linear model for {args.controller}: measured closed-loop responses only; "
              "gain and phase margins and closed-loop damping need the loop's model (a "
              "registered law, see 'Adding a controller')")
        info["linear_model"] = False
    else:
        info["linear_model"] = True
        info["exact"] = loop.exact
        info["stable"] = loop.stable
        if not loop.exact:
            print("note: the analytic model of an adaptive law is its linear equivalent "
                  "(PD + integral + the basis as a resonator bank)")
        print(f"{'mode':<8}{'f open [Hz]':>12}{'zeta open':>11}{'f closed [Hz]':>15}"
              f"{'zeta closed':>13}")
        rows = loop.mode_damping()
        for r in rows:
            print(f"{str(r.mode):<8}{r.frequency_open_hz:>12.2f}{r.damping_open:>11.4f}"
                  f"{r.frequency_closed_hz:>15.2f}{r.damping_closed:>13.4f}")
        info["modes"] = [r.__dict__ for r in rows]
        if controller is not None:
            growing = loop.fastest_growing()
            if growing is not None:
                info["growth_time_s"] = growing.time_constant
                info["growing_pole"] = {"frequency_hz": growing.frequency_hz,
                                        "mode": list(growing.mode),
                                        "in_design_model": growing.mode in
                                        controller.nominal.modes}
                spill = "" if growing.mode in controller.nominal.modes else \
                    ", which the controller's design model does not have (spillover)"
                print(f"the closed loop's model is UNSTABLE: a pole outside the unit circle at "
                      f"{growing.frequency_hz:.4g} Hz, mostly mode ({growing.mode[0]},"
                      f"{growing.mode[1]}){spill}, growth time constant "
                      f"{growing.time_constant:.3g} s")
            margins = loop.margins()
            print(f"{'actuator':<10}{'gain margin [dB]':>18}{'at [Hz]':>10}"
                  f"{'phase margin [deg]':>20}{'at [Hz]':>10}")
            for m in margins:
                print(f"{m.channel:<10}{m.gain_margin_db:>18.2f}{m.gain_margin_hz:>10.4g}"
                      f"{m.phase_margin_deg:>20.1f}{m.phase_margin_hz:>10.4g}")
            info["margins"] = [m.__dict__ for m in margins]
    out.mkdir(parents=True, exist_ok=True)
    (out / "analysis.json").write_text(json.dumps(_finite(info), indent=2))


def _finite(value: object) -> object:
    """JSON-safe: inf and nan as strings."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return str(value)
    return value
