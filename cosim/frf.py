"""Frequency responses, stability margins and closed-loop damping of the smart plate.

Analytic: the plate linearized at rest (the cubic force has no tangent stiffness there) as the
exact zero-order-hold discretization of its modal model at the communication step h, so the
sample-and-hold of the co-simulation is in the model; with a controller, the controller's
discrete linear model (estimator + ``ModalController.linear_law``) closes the loop in the
master's ordering: Gauss-Seidel applies the voltage computed from v_sens(t_k) over
[t_k, t_k + h], Jacobi one step later (one more state per actuator). Transfer functions are
evaluated at z = exp(j omega h): ratios of the sampled output to the sampled input, which is what
a stepped sine through the master measures.

Measured: a stepped sine through the master (``CoSimulation``) for any controller FMU: for each
frequency a run of ``settle`` s and then a whole number of periods of a small sine on the input,
and a least-squares fit of a cosine, a sine and a constant to the sampled output over the
measured periods.

Channels: inputs ``f_ext`` (N, the point force) and ``v_act[k]`` (V, an actuator; open loop
only, with a controller it drives them); outputs ``v_sens[k]`` (V), ``q[i]`` (m), ``qd[i]``
(m/s), ``w_probe`` (m). Phases are degrees of the complex ratio output / input in (-180, 180].

Margins are loop-at-a-time at the actuators: the loop is broken at actuator k with the other
actuators' loops closed, L_k = -(return ratio), negative-feedback convention; the gain margin is
1 / abs(L_k) where the phase of L_k crosses -180 degrees (the smallest in magnitude, in dB), the
phase margin abs(arg(-L_k)) where abs(L_k) = 1 (the smallest phase change, lag or lead, that puts
L_k on -1), both on a dense grid from 1e-4 Hz to the Nyquist frequency with the crossings
interpolated, and 0 Hz, where L is real, counted as a crossing when L(0) < 0 (position
feedback that softens the plate statically, as PPF does, goes unstable there). Closed-loop
damping per mode: the eigenvalue of the closed loop with the largest participation of the
mode's plate states, s = log(z) / h.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.linalg import expm

from fmu_controller.closed_loop import GAUSS_SEIDEL, JACOBI
from fmu_controller.controller_fmu import controller_from_values
from fmu_controller.laws import LinearLaw, ModalController, SensorLinearController
from fmu_controller.registry import CONTROLLERS
from fmu_plate import PlateModel, PlateParams
from fmu_plate.plate_fmu import params_from_values

from .fmi import model_description
from .master import CoSimulation
from .plotting import pyplot
from .system import (
    Assignment,
    ConfigurationError,
    convert,
    declared_modes,
    index_names,
    resolve_assignments,
    variable_kinds,
)

DEFAULT_AMPLITUDE = {"f_ext": 0.01, "v_act": 1.0}
"""Stepped-sine amplitudes (N, V): small enough that the cubic terms are negligible."""

UNITS = {"f_ext": "N", "v_act": "V", "v_sens": "V", "q": "m", "qd": "m/s", "w_probe": "m"}

SINGLE_CHANNEL_COLUMNS = ("frequency_hz", "magnitude_analytic", "phase_deg_analytic",
                          "magnitude_measured", "phase_deg_measured")


def base_name(name: str) -> str:
    """'v_act[2]' -> 'v_act'."""
    return name.split("[", 1)[0]


def _index(name: str, count: int, what: str) -> int:
    """The zero-based index of 'base[k]', checked against ``count``."""
    try:
        k = int(name[name.index("[") + 1: name.index("]")])
    except ValueError:
        raise ConfigurationError(f"{what} {name!r}: write it as {base_name(name)}[k], "
                                 f"k = 1..{count}") from None
    if not 1 <= k <= count:
        raise ConfigurationError(f"{what} {name!r}: the index must be in 1..{count}")
    return k - 1


def phase_deg(values: np.ndarray) -> np.ndarray:
    """Phase in degrees in (-180, 180]."""
    deg = np.degrees(np.angle(values))
    return np.where(deg <= -180.0, deg + 360.0, deg)


# The lowest frequency a stepped sine measures: its periods are simulated one by one, and a
# plate whose lowest modes lie at tens of Hz has nothing to show below it.
LOWEST_FREQUENCY = 0.1  # Hz
LONGEST_SETTLE = 60.0  # s of each stepped-sine run before the measured periods


def check_frequencies(frequencies_hz: Sequence[float], step: float,
                      lowest: float = 0.0) -> None:
    """Every frequency in (0, Nyquist) Hz, or [lowest, Nyquist) for a stepped sine."""
    nyquist = 0.5 / step
    for f in frequencies_hz:
        if not (lowest <= f < nyquist and f > 0):
            low = f"[{lowest:g}" if lowest > 0 else "(0"
            raise ConfigurationError(f"frequency {f:g} Hz must be in {low}, {nyquist:g}) Hz "
                                     "(the Nyquist frequency of the communication step"
                                     + ("; a stepped sine simulates every period"
                                        if lowest > 0 else "") + ")")


def check_settle(settle: float) -> None:
    if not (math.isfinite(settle) and 0 <= settle <= LONGEST_SETTLE):
        raise ConfigurationError(f"--settle {settle!r}: must be in [0, {LONGEST_SETTLE:g}] s")


# ---- the linear plate ---------------------------------------------------------------------
class LinearPlate:
    """The plate's modal model at rest as discrete state space at step h."""

    def __init__(self, params: PlateParams, step: float) -> None:
        self.model = PlateModel(params.with_(nonlinear=False))
        m = self.model
        n, p = m.n_modes, m.n_patches
        self.n_modes, self.n_patches, self.step = n, p, step
        a = np.zeros((2 * n, 2 * n))
        a[:n, n:] = np.eye(n)
        a[n:, :n] = -np.diag(m.stiffness / m.mass)
        a[n:, n:] = -np.diag(m.damping / m.mass)
        b = np.zeros((2 * n, p + 1))
        b[n:, :p] = m.actuator / m.mass[:, None]
        b[n:, p] = m.load_shape / m.mass
        aug = np.zeros((2 * n + p + 1, 2 * n + p + 1))
        aug[:2 * n, :2 * n], aug[:2 * n, 2 * n:] = a * step, b * step
        e = expm(aug)
        self.A, self.Gamma = e[:2 * n, :2 * n], e[:2 * n, 2 * n:]  # ZOH: exact for held inputs
        self.Gamma_act, self.Gamma_force = self.Gamma[:, :p], self.Gamma[:, p]
        self.C_sens = np.hstack([m.sensor, np.zeros((p, n))])

    def input_column(self, name: str) -> np.ndarray:
        if name == "f_ext":
            return self.Gamma_force
        if base_name(name) == "v_act":
            return self.Gamma_act[:, _index(name, self.n_patches, "input")]
        raise ConfigurationError(f"unknown input {name!r}: choose f_ext or v_act[k], "
                                 f"k = 1..{self.n_patches}")

    def output_row(self, name: str) -> np.ndarray:
        n, base = self.n_modes, base_name(name)
        row = np.zeros(2 * n)
        if name == "w_probe":
            row[:n] = self.model.probe_shape
        elif base == "v_sens":
            row = self.C_sens[_index(name, self.n_patches, "output")].copy()
        elif base == "q":
            row[_index(name, n, "output")] = 1.0
        elif base == "qd":
            row[n + _index(name, n, "output")] = 1.0
        else:
            raise ConfigurationError(f"unknown output {name!r}: choose w_probe, v_sens[k], q[i] "
                                     f"or qd[i] (k = 1..{self.n_patches}, i = 1..{n})")
        return row


@dataclass
class DiscreteController:
    """v_k = C xi_k + D y_k, xi_{k+1} = A xi_k + B y_k, with y = v_sens and v = v_act."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    exact: bool


def controller_model(controller: ModalController, step: float) -> DiscreteController | None:
    """Estimator + law of a pure controller as one discrete linear system (None: no model);
    a law in sensor space is its own model (the estimator does not reach its voltages).
    """
    if isinstance(controller, SensorLinearController):
        sensor = controller.sensor_law(step)
        return DiscreteController(sensor.A, sensor.B, sensor.C, sensor.D, sensor.exact)
    law = controller.linear_law(step)
    if law is None:
        return None
    obs = controller.estimator.observer_model(step, controller.actuator)
    # a part in sensor space besides (FxLMS's feedforward): v += Cs zs + Ds y, zs+ = As zs + Bs y
    extra = controller.sensor_linear_law(step)
    p = controller.n_patches
    if extra is None:
        extra = LinearLaw(np.zeros((0, 0)), np.zeros((0, p)), np.zeros((p, 0)),
                          np.zeros((p, p)))
    # corrected c = M p + N y; e = pick c; u = Cz z + Dz e; v = F u + Cs zs + Ds y;
    # p+ = Phi c + Gamma v; z+ = A z + B e
    to_volts = controller.force_to_voltage
    cc = np.hstack([to_volts @ law.D @ obs.pick @ obs.M, to_volts @ law.C, extra.C])
    dc = to_volts @ law.D @ obs.pick @ obs.N + extra.D
    ne, nz, ns = obs.Phi.shape[0], law.A.shape[0], extra.A.shape[0]
    a = np.zeros((ne + nz + ns, ne + nz + ns))
    a[:ne, :ne] = obs.Phi @ obs.M
    a[:ne] += obs.Gamma @ cc
    a[ne:ne + nz, :ne] = law.B @ obs.pick @ obs.M
    a[ne:ne + nz, ne:ne + nz] = law.A
    a[ne + nz:, ne + nz:] = extra.A
    b = np.vstack([obs.Phi @ obs.N + obs.Gamma @ dc, law.B @ obs.pick @ obs.N, extra.B])
    exact = law.exact and extra.exact
    return DiscreteController(a, b, cc, dc, exact)


# ---- the loop ------------------------------------------------------------------------------
@dataclass
class ModeDamping:
    mode: tuple[int, int]
    frequency_open_hz: float
    damping_open: float
    frequency_closed_hz: float
    damping_closed: float


@dataclass
class GrowingPole:
    """An unstable closed-loop pole: its growth time constant (s), frequency (Hz) and the plate
    mode most involved in it.
    """

    time_constant: float
    frequency_hz: float
    mode: tuple[int, int]


@dataclass
class Margin:
    """Loop-at-a-time margins at one actuator (inf: no crossing on the grid)."""

    channel: str
    gain_margin_db: float  # -20 log10 |L| where arg L = -180 deg (the smallest in magnitude)
    gain_margin_hz: float  # that phase crossover (nan: none)
    phase_margin_deg: float  # |arg(-L)| where |L| = 1: the phase change, lag or lead, to -1
    phase_margin_hz: float  # that gain crossover (nan: none)


class LinearLoop:
    """The plate alone or with a controller's linear model, sampled at the communication step."""

    def __init__(self, plate: PlateParams,
                 controller: ModalController | DiscreteController | None, step: float,
                 ordering: str = GAUSS_SEIDEL,
                 actuator_gain: Sequence[float] | None = None) -> None:
        """``actuator_gain``: factors on what each actuator of the plate delivers (a plant
        error the controller does not know; default 1).
        """
        if ordering not in (GAUSS_SEIDEL, JACOBI):
            raise ConfigurationError(f"ordering must be {GAUSS_SEIDEL!r} or {JACOBI!r}")
        self.plant = LinearPlate(plate, step)
        if actuator_gain is not None:
            self.plant.Gamma_act = self.plant.Gamma_act * np.asarray(actuator_gain)[None, :]
        self.step, self.ordering = step, ordering
        if isinstance(controller, DiscreteController) or controller is None:
            self.controller = controller
        else:
            self.controller = controller_model(controller, step)
            if self.controller is None:
                raise ConfigurationError(f"{type(controller).__name__} has no linear model")
        self.closed = self.controller is not None
        pl = self.plant
        nx, p = pl.A.shape[0], pl.n_patches
        if self.controller is None:
            self.A = pl.A
            self.n_states = nx
            return
        c = self.controller
        nc = c.A.shape[0]
        y = pl.C_sens
        if ordering == GAUSS_SEIDEL:
            a = np.zeros((nx + nc, nx + nc))
            a[:nx, :nx] = pl.A + pl.Gamma_act @ c.D @ y
            a[:nx, nx:] = pl.Gamma_act @ c.C
            a[nx:, :nx] = c.B @ y
            a[nx:, nx:] = c.A
        else:  # the plate applies the previous step's command: a delay state per actuator
            a = np.zeros((nx + nc + p, nx + nc + p))
            a[:nx, :nx] = pl.A
            a[:nx, nx + nc:] = pl.Gamma_act
            a[nx:nx + nc, :nx] = c.B @ y
            a[nx:nx + nc, nx:nx + nc] = c.A
            a[nx + nc:, :nx] = c.D @ y
            a[nx + nc:, nx:nx + nc] = c.C
        self.A = a
        self.n_states = a.shape[0]

    @property
    def exact(self) -> bool:
        """False when the controller's model is the linear equivalent of an adaptive law."""
        return self.controller is None or self.controller.exact

    def _embed(self, vector: np.ndarray) -> np.ndarray:
        out = np.zeros(self.n_states)
        out[: len(vector)] = vector
        return out

    def response(self, input_name: str, output_name: str,
                 frequencies_hz: Sequence[float]) -> np.ndarray:
        """Complex ratio of the sampled output to the sampled input at each frequency."""
        pl = self.plant
        if self.closed and base_name(input_name) == "v_act":
            raise ConfigurationError(f"input {input_name!r}: with a controller the actuators "
                                     "are driven by it; use --input f_ext (or no controller)")
        b = self._embed(pl.input_column(input_name))
        c = self._embed(pl.output_row(output_name))
        check_frequencies(frequencies_hz, self.step)
        eye = np.eye(self.n_states)
        out = np.empty(len(frequencies_hz), dtype=complex)
        for j, f in enumerate(frequencies_hz):
            z = np.exp(2j * math.pi * f * self.step)
            out[j] = c @ np.linalg.solve(z * eye - self.A, b)
        return out

    def simulate(self, force: np.ndarray, plate_state: np.ndarray | None = None) -> np.ndarray:
        """Actuator voltages (K, P) the linear loop applies for the point force force[k] held
        over each step, from the plate state [q, q'] (default rest).
        """
        c, pl = self.controller, self.plant
        if c is None:
            raise ConfigurationError("a voltage needs a controller")
        nx = pl.A.shape[0]
        x = np.zeros(self.n_states)
        if plate_state is not None:
            x[:nx] = plate_state
        b = self._embed(pl.Gamma_force)
        if self.ordering == GAUSS_SEIDEL:
            rows = np.hstack([c.D @ pl.C_sens, c.C])
        else:
            rows = np.zeros((pl.n_patches, self.n_states))
            rows[:, nx + c.A.shape[0]:] = np.eye(pl.n_patches)
        rows = np.pad(rows, ((0, 0), (0, self.n_states - rows.shape[1])))
        out = np.empty((len(force), pl.n_patches))
        a = self.A
        for k, f in enumerate(force):
            out[k] = rows @ x
            x = a @ x + b * f
        return out

    def poles(self) -> np.ndarray:
        return np.linalg.eigvals(self.A)

    @property
    def stable(self) -> bool:
        return bool(np.all(np.abs(self.poles()) < 1.0))

    def fastest_growing(self) -> GrowingPole | None:
        """The fastest-growing pole of an unstable loop and the plate mode that takes the most
        part in it (by left/right eigenvector participation); None when the loop is stable.
        """
        values, right = np.linalg.eig(self.A)
        j = int(np.argmax(np.abs(values)))
        radius = float(abs(values[j]))
        if radius <= 1.0:
            return None
        left = np.linalg.inv(right)[j]
        n = self.plant.n_modes
        share = np.abs(right[:n, j] * left[:n]) + np.abs(right[n:2 * n, j] * left[n:2 * n])
        s = np.log(values[j]) / self.step
        return GrowingPole(self.step / math.log(radius), float(abs(s.imag) / (2 * math.pi)),
                           tuple(self.plant.model.modes[int(np.argmax(share))]))

    def mode_damping(self) -> list[ModeDamping]:
        """Open- and closed-loop frequency and damping ratio of each plate mode."""
        model = self.plant.model
        n = self.plant.n_modes
        values, right = np.linalg.eig(self.A)
        left = np.linalg.inv(right)  # rows: left eigenvectors
        rows = []
        for i, mode in enumerate(model.modes):
            participation = np.abs(right[i] * left[:, i]) + np.abs(right[n + i] * left[:, n + i])
            participation[values.imag < 0] = 0.0  # one of each conjugate pair
            z = values[int(np.argmax(participation))]
            s = np.log(z) / self.step
            rows.append(ModeDamping(tuple(mode), float(model.omega[i] / (2 * math.pi)),
                                    float(model.zeta[i]), float(abs(s) / (2 * math.pi)),
                                    float(-s.real / abs(s))))
        return rows

    def return_ratio(self, frequencies_hz: np.ndarray) -> np.ndarray:
        """(F, P, P): actuator voltage injected -> voltage the controller returns, loop open."""
        c = self.controller
        if c is None:
            raise ConfigurationError("margins need a controller")
        pl = self.plant
        nx, p, nc = pl.A.shape[0], pl.n_patches, c.A.shape[0]
        out = np.empty((len(frequencies_hz), p, p), dtype=complex)
        for j, f in enumerate(frequencies_hz):
            z = np.exp(2j * math.pi * f * self.step)
            plant = pl.C_sens @ np.linalg.solve(z * np.eye(nx) - pl.A, pl.Gamma_act)
            ctrl = c.C @ np.linalg.solve(z * np.eye(nc) - c.A, c.B) + c.D
            if self.ordering == JACOBI:
                ctrl = ctrl / z
            out[j] = ctrl @ plant
        return out

    def margins(self, points: int = 6000) -> list[Margin]:
        """Loop-at-a-time gain and phase margins at each actuator (see the module docstring)."""
        nyquist = 0.5 / self.step
        model = self.plant.model
        grid = [np.array([1e-9]), np.geomspace(1e-4, nyquist * 0.999, points)]
        for w in model.omega:  # resolve the lightly damped resonances
            f0 = w / (2 * math.pi)
            grid.append(np.linspace(0.8 * f0, min(1.2 * f0, nyquist * 0.999), points // 4))
        freqs = np.unique(np.concatenate(grid))
        ratio = self.return_ratio(freqs)
        p = ratio.shape[1]
        margins = []
        for k in range(p):
            others = [j for j in range(p) if j != k]
            loop = np.empty(len(freqs), dtype=complex)
            for j in range(len(freqs)):
                t = ratio[j]
                value = t[k, k]
                if others:
                    t_oo = t[np.ix_(others, others)]
                    value += t[k, others] @ np.linalg.solve(np.eye(len(others)) - t_oo,
                                                             t[others, k])
                loop[j] = -value
            margins.append(_margins(f"v_act[{k + 1}]", freqs, loop))
        return margins


def _margins(channel: str, freqs: np.ndarray, loop: np.ndarray) -> Margin:
    """Margins from L on an increasing grid whose first point stands for 0 Hz."""
    mag = np.abs(loop)
    gm, f_gm = math.inf, math.nan
    # At 0 Hz L is real: if negative (positive feedback at DC, e.g. PPF), that is a crossing.
    if math.isfinite(mag[0]) and abs(loop[0].imag) < 1e-6 * mag[0] and loop[0].real < 0:
        gm, f_gm = -20 * math.log10(-loop[0].real), 0.0
    # Phase crossings of -180 deg: L real and negative, i.e. Im L changes sign with Re L < 0.
    im = loop.imag
    for j in np.nonzero(np.sign(im[:-1]) * np.sign(im[1:]) < 0)[0]:
        frac = im[j] / (im[j] - im[j + 1])
        re = loop[j].real + frac * (loop[j + 1].real - loop[j].real)
        if re < 0:
            value = -20 * math.log10(-re)
            if abs(value) < abs(gm):
                gm, f_gm = value, freqs[j] + frac * (freqs[j + 1] - freqs[j])
    pm, f_pm = math.inf, math.nan
    above = mag >= 1.0
    for j in np.nonzero(above[:-1] != above[1:])[0]:
        frac = (1.0 - mag[j]) / (mag[j + 1] - mag[j])
        value = loop[j] + frac * (loop[j + 1] - loop[j])
        margin = abs(float(phase_deg(np.array([-value]))[0]))
        if margin < pm:
            pm, f_pm = margin, freqs[j] + frac * (freqs[j + 1] - freqs[j])
    return Margin(channel, gm, f_gm, pm, f_pm)


# ---- the measurement -----------------------------------------------------------------------
def largest_stable_gain(plate: PlateParams, controller: Callable[[float], ModalController],
                        low: float, high: float, step: float, ordering: str = GAUSS_SEIDEL,
                        rtol: float = 1e-3) -> float | None:
    """The largest gain in [low, high] for which the linear closed loop of ``controller(gain)``
    and ``plate`` (the truth, any mode set) is stable, by bisection in log scale to ``rtol``;
    ``high`` when stable there, None when not even ``low`` is. It assumes one stability
    boundary in the range (as for a loop gain): a margin against spillover, not a proof.
    """
    if not 0 < low < high:
        raise ValueError(f"need 0 < low < high (got {low!r}, {high!r})")

    def stable(gain: float) -> bool:
        return LinearLoop(plate, controller(gain), step, ordering).stable

    if not stable(low):
        return None
    if stable(high):
        return high
    while high / low > 1 + rtol:
        middle = math.sqrt(low * high)
        low, high = (middle, high) if stable(middle) else (low, middle)
    return low


def fit_ratio(t: np.ndarray, y: np.ndarray, frequency_hz: float, amplitude: float) -> complex:
    """Complex ratio Y/U of a sampled response y(t) to the input amplitude sin(omega t)."""
    w = 2 * math.pi * frequency_hz
    basis = np.column_stack([np.cos(w * t), np.sin(w * t), np.ones_like(t)])
    (alpha, beta, _), *_ = np.linalg.lstsq(basis, y, rcond=None)
    # y = Re(Y e^{jwt}) = alpha cos - beta sin... with Y = alpha - j beta; U = -j amplitude.
    return complex(alpha, -beta) / complex(0.0, -amplitude)


@dataclass
class StepPlan:
    """How long each stepped-sine run is."""

    settle: float  # s before the measured periods
    min_window: float = 0.05  # s of measured periods at least
    min_periods: int = 5


def measure(plate_fmu: str | Path, controller_fmu: str | Path | None, input_name: str,
            outputs: Sequence[str], frequencies_hz: Sequence[float], plan: StepPlan,
            parameters: Sequence[str] = (), step: float = 1e-4,
            ordering: str = GAUSS_SEIDEL, amplitude: float | None = None,
            progress: Callable[[str], None] | None = None) -> dict[str, np.ndarray]:
    """Stepped sine through the master: complex output/input ratio per output and frequency."""
    if amplitude is None:
        amplitude = DEFAULT_AMPLITUDE.get(base_name(input_name), 1.0)
    if not (math.isfinite(amplitude) and amplitude > 0):
        raise ConfigurationError(f"amplitude must be > 0 (got {amplitude!r})")
    if controller_fmu is not None and base_name(input_name) == "v_act":
        raise ConfigurationError(f"input {input_name!r}: with a controller the actuators are "
                                 "driven by it; use --input f_ext (or no controller)")
    out = {name: np.empty(len(frequencies_hz), dtype=complex) for name in outputs}
    settings = ["plate.pulse_F=0", *parameters]
    check_frequencies(frequencies_hz, step, LOWEST_FREQUENCY)
    for j, f in enumerate(frequencies_hz):
        periods = max(plan.min_periods, math.ceil(plan.min_window * f))
        window = periods / f
        n_steps = math.ceil((plan.settle + window) / step)
        omega = 2 * math.pi * f

        def signal(t: float, omega: float = omega) -> float:
            return amplitude * math.sin(omega * t)

        if progress is not None:
            progress(f"stepped sine {j + 1}/{len(frequencies_hz)}: {f:g} Hz, "
                     f"{n_steps * step:.3g} s")
        drive = {} if input_name == "f_ext" else {input_name: signal}
        sim = CoSimulation(plate_fmu, controller_fmu, settings,
                           f_ext=signal if input_name == "f_ext" else None,
                           leave_unconnected=[] if input_name == "f_ext" else ["f_ext"],
                           input_signals=drive,
                           skip_foreign_parameters=controller_fmu is None)
        results = sim.run(n_steps * step, step, ordering)
        t = results.time
        keep = t >= t[-1] - window + 0.5 * step
        for name in outputs:
            column = f"plate.{name}"
            if column not in results.columns:
                raise ConfigurationError(f"output {name!r}: the plate FMU has no output of "
                                         f"that name ({', '.join(_plate_outputs(results))})")
            out[name][j] = fit_ratio(t[keep], results[column][keep], f, amplitude)
    return out


def _plate_outputs(results: object) -> list[str]:
    columns = getattr(results, "columns", {})
    return [c.split(".", 1)[1] for c in columns if c.startswith("plate.")]


def default_settle(loop: LinearLoop | None, plate: PlateParams, cap: float = 4.0) -> float:
    """Seven time constants of the slowest decaying pole of the loop's model (of the plate's
    modes without one), at most ``cap`` s (transients then decay to about 1e-3).
    """
    if loop is not None:
        radius = np.abs(loop.poles())
        decaying = radius[(radius < 1.0) & (radius > 0.0)]
        rates = list(-np.log(decaying) / loop.step)
    else:
        model = PlateModel(plate.with_(nonlinear=False))
        rates = list(model.zeta * model.omega)
    slowest = min(rates) if rates else 0.0
    return min(cap, 7.0 / slowest) if slowest > 0 else cap


# ---- parameters of the FMUs, for the analytic side -----------------------------------------
def _start_values(md: Any) -> dict[str, object]:
    """{name: start value} of the variables of an fmpy model description, typed."""
    table: dict[str, object] = {}
    for v in md.modelVariables:
        if v.start is not None and v.type in ("Real", "Integer", "Enumeration", "Boolean"):
            table[v.name] = convert(v.start, v.type, v.name)
    return table


def pure_models(plate_fmu: str | Path, controller_fmu: str | Path | None,
                parameters: Sequence[str], quiet_plate: bool = True,
                skip_foreign: bool = True) -> tuple[PlateParams, ModalController | None]:
    """The pure plate parameters and controller the FMUs hold after the assignments, read from
    their model descriptions (a controller not built from a registered law gives None);
    ``quiet_plate``: the built-in pulse off first, as in a frequency response;
    ``skip_foreign``: ignore a name no FMU has (else ConfigurationError, as the master).
    """
    paths = {"plate": plate_fmu} | ({"ctrl": controller_fmu} if controller_fmu else {})
    descriptions = {key: model_description(p) for key, p in paths.items()}
    tables = {key: _start_values(md) for key, md in descriptions.items()}
    variables = {key: variable_kinds(md.modelVariables) for key, md in descriptions.items()}
    assignments = [Assignment.parse(a) for a in
                   [*(["plate.pulse_F=0"] if quiet_plate else []), *parameters]]
    for key, name, value in resolve_assignments(assignments, variables,
                                                skip_foreign=skip_foreign):
        tables[key][name] = value
    plate_vars = {v.name: v for v in descriptions["plate"].modelVariables}
    modes = declared_modes(plate_vars)
    n_patches = len(index_names(list(plate_vars), "v_act"))
    try:
        plate = params_from_values(tables["plate"], modes, n_patches)
    except ValueError as exc:
        raise ConfigurationError(str(exc)) from exc
    if controller_fmu is None:
        return plate, None
    identifier = descriptions["ctrl"].coSimulation.modelIdentifier
    law = next((cls for cls in CONTROLLERS.values() if cls.model_identifier == identifier), None)
    if law is None:
        return plate, None
    # The controller's own design modes: the plate (the truth) may have others.
    ctrl_modes = declared_modes({v.name: v for v in descriptions["ctrl"].modelVariables})
    try:
        return plate, controller_from_values(law, tables["ctrl"], ctrl_modes, n_patches)
    except KeyError as exc:
        raise ConfigurationError(f"{Path(controller_fmu).name} has no parameter {exc} of the "
                                 f"current {law.name} law: it was built from another version; "
                                 "rebuild it (cosim build)") from exc
    except ValueError as exc:
        raise ConfigurationError(f"controller parameters: {exc}") from exc


# ---- output files --------------------------------------------------------------------------
def write_single_channel_csv(path: Path, frequencies_hz: Sequence[float],
                             analytic: np.ndarray | None, measured: np.ndarray | None) -> Path:
    """frf.csv of one channel with exactly ``SINGLE_CHANNEL_COLUMNS`` (nan where not computed)."""
    f = np.asarray(frequencies_hz, dtype=float)
    nan = np.full(len(f), np.nan)
    a = analytic if analytic is not None else nan.astype(complex) * np.nan
    m = measured if measured is not None else nan.astype(complex) * np.nan
    table = np.column_stack([f, np.abs(a), phase_deg(a), np.abs(m), phase_deg(m)])
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, table, delimiter=",", header=",".join(SINGLE_CHANNEL_COLUMNS),
               comments="", fmt="%.10g")
    return path


def write_channels_csv(path: Path, frequencies_hz: Sequence[float],
                       channels: dict[str, tuple[np.ndarray | None, np.ndarray | None]]) -> Path:
    """frf.csv of several channels: per channel 'IN->OUT magnitude_analytic' ... side by side."""
    f = np.asarray(frequencies_hz, dtype=float)
    nan = np.full(len(f), np.nan, dtype=complex)
    header, cols = ["frequency_hz"], [f]
    for label, (analytic, measured) in channels.items():
        a = analytic if analytic is not None else nan
        m = measured if measured is not None else nan
        header += [f"{label} {c}" for c in SINGLE_CHANNEL_COLUMNS[1:]]
        cols += [np.abs(a), phase_deg(a), np.abs(m), phase_deg(m)]
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=",".join(header),
               comments="", fmt="%.10g")
    return path


AROUND_A_MODE = (0.8, 0.9, 0.95, 1.0, 1.05, 1.1, 1.25)  # of its frequency


def overview_frequencies(f_modes: Sequence[float], step: float, modelled: bool) -> list[float]:
    """Where ``cosim frf`` measures the overview (Hz, below Nyquist): a few points and the
    modes when a linear model draws the curves, else a denser grid and seven points around
    each mode, so that the measured points alone show the peaks.
    """
    low, high = 0.3 * min(f_modes), 3 * max(f_modes)
    if modelled:
        grid = [np.geomspace(low, high, 6), np.asarray(f_modes)]
    else:
        grid = [np.geomspace(low, high, 12), *(f * np.array(AROUND_A_MODE) for f in f_modes)]
    return sorted({round(float(f), 3) for f in np.concatenate(grid) if f < 0.5 / step})


def phase_line(f: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Frequencies and phases (deg, in (-180, 180]) to draw as a line: a NaN where the phase
    wraps, so the line breaks there instead of crossing the plot.
    """
    f, phase = np.asarray(f, dtype=float), phase_deg(np.asarray(h))
    wraps = np.flatnonzero(np.abs(np.diff(phase)) > 180.0) + 1
    return np.insert(f, wraps, np.nan), np.insert(phase, wraps, np.nan)


def plot_bode(path: Path, curves: dict[str, tuple[np.ndarray, np.ndarray, str]],
              points: dict[str, tuple[np.ndarray, np.ndarray]] | None = None,
              title: str = "") -> Path:
    """Bode plot: curves {label: (f, H, unit)} as lines, measured points {label: (f, H)}."""
    plt = pyplot()

    fig, (ax_m, ax_p) = plt.subplots(2, 1, sharex=True, figsize=(8, 6), constrained_layout=True)
    for label, (f, h, _unit) in curves.items():
        (line,) = ax_m.loglog(f, np.abs(h), lw=1.2, label=label)
        ax_p.semilogx(*phase_line(f, h), lw=1.2, color=line.get_color())
        if points and label in points:
            fm, hm = points[label]
            ax_m.loglog(fm, np.abs(hm), "o", ms=4, mfc="none", color=line.get_color(),
                        label=f"{label}, measured")
            ax_p.semilogx(fm, phase_deg(hm), "o", ms=4, mfc="none", color=line.get_color())
    units = {u for *_, u in curves.values()}
    ax_m.set_ylabel("magnitude" + (f" [{units.pop()}]" if len(units) == 1 else ""))
    ax_p.set_ylabel("phase [deg]")
    ax_p.set_xlabel("frequency [Hz]")
    ax_p.set_yticks([-180, -90, 0, 90, 180])
    for ax in (ax_m, ax_p):
        ax.grid(True, which="both", alpha=0.3)
    ax_m.legend(fontsize=8)
    if title:
        ax_m.set_title(title, fontsize=10)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def channel_unit(input_name: str, output_name: str) -> str:
    return f"{UNITS.get(base_name(output_name), '')}/{UNITS.get(base_name(input_name), '')}"
