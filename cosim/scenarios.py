"""Load cases for comparing controllers on the same plate.

A scenario fixes the plate's parameters (load, initial state, nonlinearity), an optional
external force f_ext(t), the run length and the window in which vibration is measured. A
periodic load knows its period (``period``, s): ``cosim compare`` sets the FAT laws' restarted
window to it unless the user sets the window.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fmu_plate import PlateModel, PlateParams


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    stop_time: float
    window_start: float  # vibration metrics over [window_start, stop_time]
    plate_changes: dict[str, Any] = field(default_factory=dict)
    sine_amplitude: float = 0.0  # N, f_ext = F sin(2 pi f t)
    sine_frequency: float = 0.0  # Hz
    settles: bool = True  # a free decay: settling time is meaningful
    noise_rms: float = 0.0  # N, f_ext = seeded Gaussian white noise held over noise_hold
    noise_hold: float = 1e-3  # s, the noise's sample time (flat spectrum to ~0.44 / noise_hold)
    noise_seed: int = 0
    harmonics: tuple[tuple[int, float], ...] = ()  # (k, N): F_k sin(2 pi k f0 t), f0 = 1/period
    period: float = 0.0  # s, of a periodic f_ext (0: not periodic)

    def plate_params(self, base: PlateParams | None = None) -> PlateParams:
        return (base or PlateParams()).with_(**self.plate_changes)

    def f_ext(self) -> Callable[[float], float] | None:
        if self.noise_rms > 0.0:
            return HeldNoise(self.noise_rms, self.noise_hold, self.noise_seed)
        if self.harmonics:
            base = 2 * math.pi / self.period
            terms = [(amplitude, k * base) for k, amplitude in self.harmonics]
            return lambda t: sum(a * math.sin(w * t) for a, w in terms)
        if self.sine_amplitude == 0.0:
            return None
        amplitude, omega = self.sine_amplitude, 2 * math.pi * self.sine_frequency
        return lambda t: amplitude * math.sin(omega * t)


class HeldNoise:
    """Seeded Gaussian white noise of a given RMS, held constant over each ``hold`` interval.

    Sample n is a pure function of (seed, n), drawn in blocks, so the force does not depend on
    the communication step or on how long a run lasts."""

    BLOCK = 4096

    def __init__(self, rms: float, hold: float, seed: int) -> None:
        if not (math.isfinite(rms) and rms > 0):
            raise ValueError(f"noise RMS must be > 0 N (got {rms})")
        if not (math.isfinite(hold) and hold > 0):
            raise ValueError(f"noise hold must be > 0 s (got {hold})")
        self.rms, self.hold, self.seed = rms, hold, seed
        self._blocks: dict[int, np.ndarray] = {}

    def __call__(self, t: float) -> float:
        n = max(0, int(math.floor(t / self.hold + 1e-9)))
        block, i = divmod(n, self.BLOCK)
        if block not in self._blocks:
            rng = np.random.default_rng([self.seed, block])
            self._blocks[block] = self.rms * rng.standard_normal(self.BLOCK)
        return float(self._blocks[block][i])


def _first_frequency(changes: dict[str, Any] | None = None) -> float:
    model = PlateModel(PlateParams(**(changes or {})).with_(nonlinear=False))
    return float(model.omega[0] / (2 * math.pi))


def _amplitude(w_over_h: float, nonlinear: bool = True) -> Scenario:
    h = PlateParams().h
    return Scenario(
        name=f"amplitude-{w_over_h:g}" + ("" if nonlinear else "-linear"),
        description=(f"free vibration from q0 = ({w_over_h:g} h, {w_over_h / 2:g} h), no load"
                     + ("" if nonlinear else ", linear plate")),
        stop_time=0.5, window_start=0.0,
        plate_changes={"pulse_F": 0.0, "q0": (w_over_h * h, 0.5 * w_over_h * h),
                       "nonlinear": nonlinear})


SCENARIOS: dict[str, Scenario] = {s.name: s for s in [
    Scenario("paper", "10 N pulse for 1 s at the centre (Al-Shuka et al.); metrics on the "
             "ring-down after the release at 1 s", stop_time=2.0, window_start=1.0),
    _amplitude(0.5),
    _amplitude(1.0),
    _amplitude(1.0, nonlinear=False),
    Scenario("sine", "1 N sinusoidal force at 0.98 x the first natural frequency, at the centre; "
             "metrics on the steady state", stop_time=1.0, window_start=0.5,
             plate_changes={"pulse_F": 0.0}, sine_amplitude=1.0,
             sine_frequency=0.98 * _first_frequency(), settles=False,
             period=1.0 / (0.98 * _first_frequency())),
    Scenario("periodic", "periodic force at the centre, harmonics 1, 3, 5 of f1/3 (1, 0.1, "
             "0.5 N; the third at the first resonance f1); metrics on the steady state",
             stop_time=1.0, window_start=0.5, plate_changes={"pulse_F": 0.0},
             harmonics=((1, 1.0), (3, 0.1), (5, 0.5)), period=3.0 / _first_frequency(),
             settles=False),
    # The disturbance library of controller studies (cosim sweep / cosim score).
    Scenario("static-load", "10 N step load at the centre from t = 0, held (a vibration "
             "controller should leave the static deflection alone); metrics over 0.5-1 s",
             stop_time=1.0, window_start=0.5,
             plate_changes={"pulse_F": 10.0, "pulse_t0": 0.0, "pulse_T": 1e6}, settles=False),
    Scenario("slow-load", "10 N sinusoidal force at 5 Hz (quasi-static, 1/21 of the first "
             "natural frequency) at the centre; metrics over 0.2-1 s", stop_time=1.0,
             window_start=0.2, plate_changes={"pulse_F": 0.0}, sine_amplitude=10.0,
             sine_frequency=5.0, settles=False),
    Scenario("noise", "broadband force at the centre: seeded Gaussian white noise, 1 N RMS, held "
             "over 1 ms (flat to ~440 Hz, both modes excited); metrics over 0.2-1 s",
             stop_time=1.0, window_start=0.2, plate_changes={"pulse_F": 0.0}, noise_rms=1.0,
             noise_hold=1e-3, noise_seed=12, settles=False),
    Scenario("impulse", "10 N for 1 ms at the centre (0.01 N s impulse), then free decay; "
             "metrics from the end of the impulse", stop_time=0.5, window_start=1e-3,
             plate_changes={"pulse_F": 10.0, "pulse_t0": 0.0, "pulse_T": 1e-3}),
]}
