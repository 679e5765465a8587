"""The description of one FMI variable (``VarSpec``), and the variables every FMU shares.

Pure data: the FMI layer (``slave``) registers these rows, the packaging writes them into the
model description, and ``parameters`` derives the parameter rows from their declarations.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class VarSpec:
    """One FMI variable: its name, type, causality, variability, start value and metadata."""

    name: str
    kind: str  # Real, Integer, Boolean
    causality: str  # parameter, input, output, local
    variability: str  # fixed, tunable, continuous, discrete, constant
    start: float | int | bool
    description: str
    unit: str | None = None
    min: float | None = None
    max: float | None = None
    # An Integer option with named values 0, 1, ...: declared as an FMI Enumeration of this
    # type name, with (item name, description) per value.
    enumeration: str | None = None
    items: tuple[tuple[str, str], ...] = ()


def mode_constants(modes: list[tuple[int, int]]) -> list[VarSpec]:
    """mode_m[i], mode_n[i]: the mode set, published so a master can compare FMUs."""
    specs = []
    for i, (m, n) in enumerate(modes):
        specs.append(VarSpec(f"mode_m[{i + 1}]", "Integer", "local", "constant", m,
                             f"half-waves in x of mode {i + 1}"))
        specs.append(VarSpec(f"mode_n[{i + 1}]", "Integer", "local", "constant", n,
                             f"half-waves in y of mode {i + 1}"))
    return specs


def indexed(name: str, count: int) -> list[str]:
    """FMI structured names with 1-based indices: name[1] ... name[count]."""
    return [f"{name}[{k + 1}]" for k in range(count)]
