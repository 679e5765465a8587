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
    harmonics: tuple[tuple[int, float], ...] = ()  # (k, N): F_k sin(2 pi k f0 t), f0 = 1/period
    period: float = 0.0  # s, of a periodic f_ext (0: not periodic)

    def plate_params(self, base: PlateParams | None = None) -> PlateParams:
        return (base or PlateParams()).with_(**self.plate_changes)

    def f_ext(self) -> Callable[[float], float] | None:
        if self.harmonics:
            base = 2 * math.pi / self.period
            terms = [(amplitude, k * base) for k, amplitude in self.harmonics]
            return lambda t: sum(a * math.sin(w * t) for a, w in terms)
        if self.sine_amplitude == 0.0:
            return None
        amplitude, omega = self.sine_amplitude, 2 * math.pi * self.sine_frequency
        return lambda t: amplitude * math.sin(omega * t)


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
]}
