"""One-line warnings before a run, from the controller's linear model and its gains.

* **adaptation inert**: a FAT law whose integral action (``laws.adaptation_time``) is slower than
  the run cannot learn anything in it;
* **adaptation slowed**: ``adapt_time`` is the time constant against a quasi-static load on the
  linear plate; the plate's pulse deflects the cubic plate far enough that its stiffening slows
  the integral action by more than 15 % (``quasi_static_decay``), or its modal force exceeds the
  projection bound ``w_max`` the weights are kept in, so the integral action cannot cancel it;
* **damping short**: ``zeta_add`` falls short from the run's initial state
  (``damping_shortfall``);
* **field limit**: the peak voltage the linear closed loop needs for the scenario's load exceeds
  the patches' field limit, E_max patch_h (E_max as set on the controller, else
  ``TYPICAL_FIELD_LIMIT``);
* **unstable loop**: the linearized sampled-data closed loop (``cosim.frf.LinearLoop``) against
  the run's plate (the truth, which may have more modes than the controller's design model)
  has a pole outside the unit circle that grows within the run; the warning names the plate
  mode most involved and whether the controller's model has it (spillover).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from fmu_controller.laws import ModalController, adaptation_time
from fmu_controller.laws.fat import DRIFT_PROJECTION, FatController
from fmu_plate import PlateModel, PlateParams

from .frf import LinearLoop
from .system import GAUSS_SEIDEL

TYPICAL_FIELD_LIMIT = 1e6
"""V/m: about the coercive field of soft PZT, a usual limit of a bipolar drive (1 kV/mm)."""


def peak_voltage(plate: PlateParams, controller: ModalController, stop_time: float, step: float,
                 ordering: str = GAUSS_SEIDEL,
                 f_ext: Callable[[float], float] | None = None,
                 loop: LinearLoop | None = None) -> float:
    """The peak abs(v_act) (V) of the linear closed loop under the plate's pulse, f_ext and its
    initial state (an estimate: no saturation, no cubic stiffening); ``loop``: that closed
    loop, if already built.

    A stable loop's voltage after its forcing ends decays with the slowest pole, and under a
    persistent f_ext it is periodic once the transient has gone: the peak lies within
    ``horizon`` of the start, which is simulated instead of the whole run.
    """
    loop = loop or LinearLoop(plate, controller, step, ordering)
    model = loop.plant.model
    steps = max(1, round(min(stop_time, horizon(loop, plate, f_ext is not None)) / step))
    times = np.arange(steps) * step
    force = np.array([model.pulse(t) + (f_ext(t) if f_ext else 0.0) for t in times])
    volts = loop.simulate(force, model.initial_state())
    return float(np.abs(volts).max())


SETTLING_TIME_CONSTANTS = 7.0  # e^-7 < 1e-3: what is left of a transient after that
STEADY_PERIODS_WINDOW = 1.0  # s of steady periodic response looked at (periods below 1 s)


def horizon(loop: LinearLoop, plate: PlateParams, persistent_load: bool) -> float:
    """How long (s) the peak voltage of a stable linear loop takes to show: the pulse's end (or,
    under a persistent load, a window of its steady periods) plus the settling of the slowest
    pole; inf for a loop that is not stable.
    """
    radius = float(np.abs(loop.poles()).max())
    if radius >= 1.0:
        return math.inf
    settle = SETTLING_TIME_CONSTANTS * (loop.step / -math.log(radius) if radius > 0 else 0.0)
    forcing = plate.pulse_t0 + plate.pulse_T if plate.pulse_F != 0 else 0.0
    return max(forcing, STEADY_PERIODS_WINDOW if persistent_load else 0.0) + settle


# zeta_add is said to fall short when it delivers less than this share of itself
DAMPING_SHORTFALL = 0.85


def damping_shortfall(plate: PlateParams, controller: ModalController) -> list[str]:
    """A warning when the damping ratio ``zeta_add`` asks for is not what the law delivers
    from the run's initial state (FAT-VVEC's robust term saturates beyond its boundary layer,
    so the share of zeta_add it was given is lost at large amplitudes).
    """
    delivered = getattr(controller, "delivered_damping", None)
    zeta_add = getattr(controller.gains, "zeta_add", 0.0)
    if delivered is None or zeta_add <= 0:
        return []
    n = controller.n_modes
    q0 = np.resize(np.asarray(plate.q0, dtype=float), max(n, 1))[:n]
    qd0 = np.resize(np.asarray(plate.qd0, dtype=float), max(n, 1))[:n]
    omega = controller.nominal.omega
    slope = float(getattr(controller.gains, "Lambda", 0.0))
    # a free vibration q = A cos(w t + phase): s = q' + Lambda q swings with A sqrt(w^2 + L^2)
    amplitude = np.hypot(q0, qd0 / omega) * np.hypot(omega, slope)
    share = delivered(amplitude) / zeta_add
    worst = int(np.argmin(share))
    if share[worst] >= DAMPING_SHORTFALL:
        return []
    mode = controller.nominal.modes[worst]
    g = controller.gains
    return [f"zeta_add = {zeta_add:g} holds inside the robust term's boundary layer (|s| < Phi "
            f"= {g.Phi:g} m/s); from this initial state |s| reaches {amplitude[worst]:.3g} m/s "
            f"on mode ({mode[0]},{mode[1]}), where the law adds a damping ratio of about "
            f"{zeta_add * share[worst]:.3g} ({100 * share[worst]:.0f} % of it): set kappa = 0 "
            "to put all of zeta_add in K_ds"]


# adapt_time is said to fall short when the deflection takes this much longer to fall by e
ADAPTATION_SHORTFALL = 1.15


def quasi_static_decay(plate: PlateParams, controller: FatController, fraction: float = 1.0,
                       model: PlateModel | None = None) -> tuple[int, float, float]:
    """(mode, W/h, seconds): how long a FAT law's integral action takes to bring the plate's
    quasi-static deflection under its pulse force from ``fraction`` of its static value to
    fraction / e of it, on the mode the pulse deflects most, and that mode's static amplitude
    over the plate's thickness.

    The static deflection q_s solves (K + K_fb) q + sigma(q) = phi F (K_fb the law's position
    feedback, sigma the cubic stiffening); as the integral action removes it, the local time
    constant is the adaptation mapping's at the plate's tangent stiffness K + dsigma/dq
    (``adaptation_time``), so the time is the integral of tau(r q_s) / r over r from
    fraction / e to fraction. On the linear plate it is adapt_time's time constant itself.
    Needs the plate to have the controller's modes (``model``: the plate's, if built).
    """
    from scipy.optimize import fsolve

    model = model or PlateModel(plate)
    n = controller.n_modes
    feedback = -np.diag(controller.linear_parts()[1][:, :n])
    stiffness, load = model.stiffness, model.load_shape * plate.pulse_F
    held = stiffness + feedback
    static = fsolve(lambda q: held * q + model.restoring_force(q) - load, load / held,
                    xtol=1e-12)
    mode = int(np.argmax(np.abs(static)))
    unit = np.eye(n)[mode]

    def tau(r: float) -> float:
        q = r * static
        dq = 1e-6 * abs(q[mode]) + 1e-12
        tangent = stiffness.copy()
        tangent[mode] += (model.restoring_force(q + dq * unit)[mode]
                          - model.restoring_force(q - dq * unit)[mode]) / (2 * dq)
        return adaptation_time(controller, mode, tangent)

    ratios = np.linspace(fraction / math.e, fraction, 41)
    taus = np.array([tau(float(r)) for r in ratios])
    return mode, float(abs(static[mode]) / plate.h), float(np.trapezoid(taus / ratios, ratios))


def adaptation_shortfall(plate: PlateParams, controller: ModalController) -> list[str]:
    """Warnings when the plate's pulse is a quasi-static load that a FAT law's integral action
    removes slower than ``adapt_time`` promises (the cubic stiffening), or cannot cancel (a
    modal force beyond the projection bound ``w_max``).
    """
    if not isinstance(controller, FatController) or plate.pulse_F == 0 or plate.pulse_T <= 0 \
            or not np.all(controller.q_eta > 0):
        return []
    model = PlateModel(plate)
    if tuple(model.modes) != tuple(controller.nominal.modes):
        return []  # a truth plate: its other modes are for the stability check
    g, out = controller.gains, []
    load = np.abs(model.load_shape * plate.pulse_F)
    worst = int(np.argmax(load))
    if g.drift == DRIFT_PROJECTION and load[worst] > g.w_max:
        mode = controller.nominal.modes[worst]
        out.append(f"the pulse's modal force on mode ({mode[0]},{mode[1]}), {load[worst]:.3g} "
                   f"N, exceeds the projection bound w_max = {g.w_max:g} N: the weights cannot "
                   "grow to cancel the load; raise w_max above it")
    if g.adapt_time > 0 and plate.nonlinear:
        mode, depth, seconds = quasi_static_decay(plate, controller, model=model)
        if seconds > ADAPTATION_SHORTFALL * g.adapt_time:
            name = controller.nominal.modes[mode]
            out.append(f"adapt_time = {g.adapt_time:g} s is the integral action's time constant "
                       f"at small deflections; the pulse deflects mode ({name[0]},{name[1]}) "
                       f"to W/h = {depth:.2f}, where the cubic stiffening slows it: the "
                       f"deflection takes about {seconds:.3g} s to fall by a factor e "
                       f"({100 * seconds / g.adapt_time:.0f} % of adapt_time)")
    return out


def pre_run_warnings(plate: PlateParams, controller: ModalController, stop_time: float,
                     step: float, ordering: str = GAUSS_SEIDEL,
                     f_ext: Callable[[float], float] | None = None) -> list[str]:
    """The warnings that apply to this run (each one line)."""
    out = []
    tau = adaptation_time(controller)
    if math.isfinite(tau) and tau > stop_time:
        out.append(f"adaptation inert: its time constant is {tau:.3g} s for a {stop_time:g} s "
                   "run (set adapt_time, or Q_eta)")
    out += damping_shortfall(plate, controller)
    out += adaptation_shortfall(plate, controller)
    loop = LinearLoop(plate, controller, step, ordering)
    growing = loop.fastest_growing()
    if growing is not None and growing.time_constant < stop_time:
        mode = f"mode ({growing.mode[0]},{growing.mode[1]})"
        if growing.mode not in controller.nominal.modes:
            mode += ", which the controller's design model does not have (spillover)"
        out.append(f"unstable against this plate: the linearized closed loop has a pole at "
                   f"{growing.frequency_hz:.4g} Hz, mostly {mode}, growing with time constant "
                   f"{growing.time_constant:.3g} s; lower the gains")
        return out  # a peak voltage of an unstable loop means nothing
    e_max = controller.gains.E_max if controller.gains.E_max > 0 else TYPICAL_FIELD_LIMIT
    limit = e_max * controller.plate.patch_h
    needed = peak_voltage(plate, controller, stop_time, step, ordering, f_ext, loop)
    if needed > limit:
        source = "E_max" if controller.gains.E_max > 0 else "a typical PZT drive limit"
        out.append(f"peak voltage {needed:.0f} V exceeds the field limit {limit:.0f} V "
                   f"({e_max / 1e6:g} kV/mm, {source}, in {controller.plate.patch_h * 1e3:g} "
                   "mm patches); lower the gains or use larger patches")
    return out
