"""The drive path between the controller's ``v_act[k]`` commands and the plate's patches.

A real patch is driven by a voltage amplifier, and ``Amplifier`` models the three limits that
decide whether a controller's command reaches it:

* the small-signal bandwidth: a first-order response with its -3 dB corner at ``bandwidth``
  (Hz), tau = 1 / (2 pi bandwidth);
* the current limit: the patch is a capacitor C_p = eps33 A_p / h_p, so ``current_limit`` (A)
  bounds the slew rate to I_max / C_p (V/s);
* the field limits of the piezo layer: at most ``field_max`` (V/m) along its poling
  (positive ``v_act``, which contracts a PZT layer) and at least ``field_min`` (negative) against
  it, where a larger field would depolarise the layer: the output stays in
  [field_min h_p, field_max h_p].

Within a communication step the command is held (the controller's zero-order hold), and the
amplifier's output follows dv/dt = clip((u - v) / tau, -I_max / C_p, I_max / C_p) exactly (a
ramp while the current limit acts, then the exponential). The plate holds its input over a
step, so it is given the output's mean over the step: the same impulse on the patch as the
continuous output. With every limit off the path is the identity and the master connects the
FMUs directly.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["AMPLIFIER", "Amplifier", "AmplifierChannel"]

AMPLIFIER = "amp"
"""The prefix of the drive's columns in a run's results (``amp.v_act[k]``, ``amp.i[k]``)."""


@dataclass(frozen=True)
class Amplifier:
    """Bandwidth (Hz), current limit (A per channel) and field limits (V/m) of the drive."""

    bandwidth: float = math.inf  # Hz
    current_limit: float = math.inf  # A
    field_max: float = math.inf  # V/m, along the poling (v_act > 0)
    field_min: float = -math.inf  # V/m, against the poling (depolarisation), < 0

    def __post_init__(self) -> None:
        for name, low in (("bandwidth", "0 Hz"), ("current_limit", "0 A"),
                          ("field_max", "0 V/m")):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and value > 0 and not math.isnan(value)):
                raise ValueError(f"amplifier {name} must be > {low} (inf: no limit; got "
                                 f"{value!r})")
        if not (isinstance(self.field_min, int | float) and self.field_min < 0
                and not math.isnan(self.field_min)):
            raise ValueError(f"amplifier field_min must be < 0 V/m, the field against the "
                             f"poling that the layer stands (-inf: no limit; got "
                             f"{self.field_min!r})")

    @property
    def active(self) -> bool:
        return (math.isfinite(self.bandwidth) or math.isfinite(self.current_limit)
                or math.isfinite(self.field_max) or math.isfinite(self.field_min))

    def within(self, peak_v: float, patch_h: float) -> Amplifier:
        """The drive with its output held within +-``peak_v`` (V) too: field limits of
        peak_v / patch_h in patches ``patch_h`` (m) thick, the tighter of those and its own (a
        peak voltage budget on the patches, whatever the controller commands).
        """
        if not (peak_v > 0 and math.isfinite(peak_v)):
            raise ValueError(f"the peak voltage must be > 0 V (got {peak_v!r})")
        if not (patch_h > 0 and math.isfinite(patch_h)):
            raise ValueError(f"the patch thickness must be > 0 m (got {patch_h!r})")
        field = peak_v / patch_h
        return replace(self, field_max=min(self.field_max, field),
                       field_min=max(self.field_min, -field))

    def describe(self) -> dict[str, float]:
        """The settings, for a run's metadata (inf: no limit)."""
        return {"amplifier_bandwidth_Hz": self.bandwidth,
                "amplifier_current_limit_A": self.current_limit,
                "amplifier_field_max_V_per_m": self.field_max,
                "amplifier_field_min_V_per_m": self.field_min}

    def channel(self, n_channels: int, capacitance: float, patch_h: float) -> AmplifierChannel:
        """A fresh drive for one run, into patches of ``capacitance`` (F) and thickness
        ``patch_h`` (m), starting at 0 V.
        """
        if not (capacitance > 0 and math.isfinite(capacitance)):
            raise ValueError(f"the patch capacitance must be > 0 F (got {capacitance!r})")
        if not (patch_h > 0 and math.isfinite(patch_h)):
            raise ValueError(f"the patch thickness must be > 0 m (got {patch_h!r})")
        return AmplifierChannel(self, n_channels, capacitance, patch_h)


class AmplifierChannel:
    """One run's drive: call it once per communication step with the held commands."""

    def __init__(self, amplifier: Amplifier, n_channels: int, capacitance: float,
                 patch_h: float) -> None:
        self.tau = 1.0 / (2.0 * math.pi * amplifier.bandwidth)  # 0 for an infinite bandwidth
        self.slew = amplifier.current_limit / capacitance  # V/s
        self.capacitance = capacitance
        self.v_low, self.v_high = amplifier.field_min * patch_h, amplifier.field_max * patch_h
        self.v = np.zeros(n_channels)  # the output at the start of the next step
        self.current = np.zeros(n_channels)  # the largest |current| of the last step (A)

    def __call__(self, command: np.ndarray, dt: float) -> np.ndarray:
        """The output's mean over a step of ``dt`` s with ``command`` held (V)."""
        target = np.clip(np.asarray(command, dtype=float), self.v_low, self.v_high)
        mean = np.empty_like(target)
        for k, (v0, u) in enumerate(zip(self.v, target, strict=True)):
            mean[k], self.v[k], rate = self._step(float(v0), float(u), dt)
            self.current[k] = self.capacitance * rate
        return mean

    def _step(self, v0: float, u: float, dt: float) -> tuple[float, float, float]:
        """(mean, end value, largest |dv/dt|) of one channel over the step."""
        error = u - v0
        if error == 0.0:
            return v0, v0, 0.0
        direction = math.copysign(1.0, error)
        # the current limit acts while |u - v| / tau > slew, i.e. until |u - v| = slew tau
        ramp_to = abs(error) - self.slew * self.tau if math.isfinite(self.slew) else 0.0
        ramp_time = ramp_to / self.slew if ramp_to > 0.0 else 0.0
        rate = self.slew if ramp_time > 0.0 else (abs(error) / self.tau if self.tau > 0.0
                                                  else math.inf)
        if ramp_time >= dt:  # a ramp all step long
            end = v0 + direction * self.slew * dt
            return 0.5 * (v0 + end), end, rate
        area, start = 0.0, v0  # the ramp's share of the integral; where the exponential begins
        if ramp_time > 0.0:
            area = ramp_time * (v0 + direction * 0.5 * self.slew * ramp_time)
            start = v0 + direction * self.slew * ramp_time
        rest = dt - ramp_time
        if self.tau == 0.0:  # no bandwidth limit: the output is the command from here on
            return (area + u * rest) / dt, u, rate
        decay = math.exp(-rest / self.tau)
        area += u * rest - (u - start) * self.tau * (1.0 - decay)
        return area / dt, u - (u - start) * decay, rate
