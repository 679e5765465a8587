"""One declaration per parameter, for the plate's parameters and the laws' gains alike.

A parameter is a dataclass field declared with ``parameter(...)``: its default, SI unit,
description, bounds, whether an FMU may change it while running (``tunable``), whether it is
one value or one per mode or patch (``per``), and, for an option, its named values. Everything
else is derived from that one declaration:

* validation (``check_declared``): the bounds and the options, each failure a ``ParameterError``
  that names the parameter and the allowed range;
* the FMU's parameter variables (``Parameter.variables``): name (``zeta[2]`` per mode), type,
  variability, start, unit, min/max (FMI's inclusive bounds; an open bound is declared at its
  limit and enforced strictly), enumeration items;
* the parameters back from an FMU's value table (``values_to_fields``);
* the listing a user reads (``Parameter.summary``: ``cosim parameters``).

Bounds follow pydantic's spelling: ``ge``/``gt`` below, ``le``/``lt`` above. ``zero_means`` marks
a 0 that switches a feature off ("no limit"), said in the error so a user knows 0 is allowed.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .errors import ParameterError
from .variables import VarSpec

PER_MODE = "mode"
PER_PATCH = "patch"
_METADATA_KEY = "parameter"


@dataclass(frozen=True)
class Parameter:
    """The declaration of one parameter (see the module docstring)."""

    name: str
    kind: str  # Real, Integer, Boolean
    unit: str | None
    description: str  # per mode or patch: "{mode}" / "{patch}" stand for the element
    ge: float | None = None
    gt: float | None = None
    le: float | None = None
    lt: float | None = None
    tunable: bool = False
    per: str | None = None  # None (one value), PER_MODE or PER_PATCH
    items: tuple[tuple[str, str], ...] = ()  # an option's (name, description) of 0, 1, ...
    zero_means: str = ""
    enumeration: str = ""  # an option's FMI type name (default: the name in CamelCase)

    @property
    def low(self) -> float | None:
        """The lower bound as FMI declares it (inclusive), or None."""
        return self.ge if self.ge is not None else self.gt

    @property
    def high(self) -> float | None:
        """The upper bound as FMI declares it (inclusive), or None."""
        return self.le if self.le is not None else self.lt

    def allowed(self) -> str:
        """The allowed values in words, completing "must be ..."."""
        if self.items:
            return " or ".join(f"{k} ({name})" for k, (name, _) in enumerate(self.items))
        if self.kind == "Boolean":
            return "true or false"
        unit = f" {self.unit}" if self.unit not in (None, "1") else ""
        low, high = self.low, self.high
        if low is not None and high is not None:
            text = (f"in {'[' if self.ge is not None else '('}{low:g}, {high:g}"
                    f"{']' if self.le is not None else ')'}{unit}")
        elif low is not None:
            text = f"{'>=' if self.ge is not None else '>'} {low:g}{unit}"
        elif high is not None:
            text = f"{'<=' if self.le is not None else '<'} {high:g}{unit}"
        else:
            text = "a finite number"
        if self.kind == "Integer":
            text = f"an integer {text}" if low is not None or high is not None else "an integer"
        return f"{text} (0 means {self.zero_means})" if self.zero_means else text

    def check(self, value: Any, name: str | None = None) -> None:
        """Raise ``ParameterError`` if ``value`` (one element) is outside the declaration."""
        if self.kind == "Boolean":
            if not isinstance(value, (bool, np.bool_)):
                self.refuse(value, "a Boolean (true or false)", name)
            return
        number = isinstance(value, (int, float, np.integer, np.floating)) \
            and not isinstance(value, bool)
        if self.kind == "Integer" and not (number and float(value).is_integer()):
            self.refuse(value, self.allowed(), name)
        if not (number and math.isfinite(value)):
            self.refuse(value, self.allowed() if self.kind != "Real" else "a finite number",
                        name)
        inside = ((self.ge is None or value >= self.ge) and (self.gt is None or value > self.gt)
                  and (self.le is None or value <= self.le)
                  and (self.lt is None or value < self.lt)
                  and (not self.items or 0 <= value < len(self.items)))
        if not inside:
            self.refuse(value, self.allowed(), name)

    def refuse(self, value: Any, allowed: str, name: str | None = None) -> None:
        raise ParameterError(name or self.name, f"must be {allowed} (got {value!r})")

    def element_names(self, modes: Sequence[tuple[int, int]], n_patches: int) -> list[str]:
        """The FMU variable names: ``name``, or ``name[1]`` ... per mode or patch."""
        count = {None: 0, PER_MODE: len(modes), PER_PATCH: n_patches}[self.per]
        return [f"{self.name}[{k + 1}]" for k in range(count)] if self.per else [self.name]

    def describe(self, index: int | None = None,
                 modes: Sequence[tuple[int, int]] = ()) -> str:
        """The description, of element ``index`` (0-based) or of every element."""
        if index is None:
            element = {"mode": "each mode", "patch": "each patch"}
        else:
            mode = modes[index] if index < len(modes) else None
            element = {"mode": f"mode ({mode[0]},{mode[1]})" if mode else f"mode {index + 1}",
                       "patch": f"patch {index + 1}"}
        return self.description.format(**element)

    def variables(self, value: Any, modes: Sequence[tuple[int, int]], n_patches: int,
                  prefix: str = "", suffix: str = "",
                  tunable: bool | None = None) -> list[VarSpec]:
        """The FMU parameter variables of this parameter with start value(s) ``value``;
        ``prefix``/``suffix`` frame the description (a controller's "nominal ... (design
        model)"), ``tunable`` overrides the declaration (a design parameter is fixed).
        """
        names = self.element_names(modes, n_patches)
        starts = (list(value) if isinstance(value, (tuple, list)) else [value] * len(names))
        if len(starts) != len(names):
            raise ValueError(f"{self.name}: {len(starts)} start values for {len(names)} "
                             "variables")
        variability = "tunable" if (self.tunable if tunable is None else tunable) else "fixed"
        py_type = {"Real": float, "Integer": int, "Boolean": bool}[self.kind]
        options: dict[str, Any] = {}
        if self.items:
            options = {"enumeration": self.enumeration
                       or "".join(w.capitalize() for w in self.name.split("_")),
                       "items": self.items}
        low, high = (0, len(self.items) - 1) if self.items else (self.low, self.high)
        return [VarSpec(name, self.kind, "parameter", variability, py_type(start),
                        prefix + self.describe(k if self.per else None, modes) + suffix,
                        self.unit if self.kind == "Real" else None,
                        low if self.kind != "Boolean" else None,
                        high if self.kind != "Boolean" else None, **options)
                for k, (name, start) in enumerate(zip(names, starts, strict=True))]

    def summary(self) -> str:
        """One line for a listing: name, unit, allowed values, tunable, description."""
        shape = {None: "", PER_MODE: "[mode]", PER_PATCH: "[patch]"}[self.per]
        unit = f" ({self.unit})" if self.unit not in (None, "1") else ""
        tunable = ", tunable" if self.tunable else ""
        return f"{self.name}{shape}{unit}: {self.describe()}; {self.allowed()}{tunable}"


def parameter(default: Any, unit: str | None, description: str, *, ge: float | None = None,
              gt: float | None = None, le: float | None = None, lt: float | None = None,
              tunable: bool = False, per: str | None = None,
              items: tuple[tuple[str, str], ...] = (), zero_means: str = "",
              enumeration: str = "", kind: str | None = None) -> Any:
    """A dataclass field declared as a parameter (see the module docstring). The type is
    Boolean for a bool default, Integer for an int default or an option, else Real.
    """
    if kind is None:
        kind = ("Boolean" if isinstance(default, bool) else
                "Integer" if isinstance(default, int) or items else "Real")
    if (ge is not None and gt is not None) or (le is not None and lt is not None):
        raise TypeError("give one lower bound (ge or gt) and one upper bound (le or lt)")
    declaration = Parameter("", kind, unit, description, ge, gt, le, lt, tunable, per,
                            tuple(items), zero_means, enumeration)
    return dataclasses.field(default=default, metadata={_METADATA_KEY: declaration})


def declared(cls: Any) -> list[Parameter]:
    """The declared parameters of a dataclass (or an instance), in field order."""
    return [dataclasses.replace(f.metadata[_METADATA_KEY], name=f.name)
            for f in dataclasses.fields(cls) if _METADATA_KEY in f.metadata]


def declaration(cls: Any, name: str) -> Parameter:
    """The declaration of the parameter ``name`` of ``cls``."""
    for p in declared(cls):
        if p.name == name:
            return p
    raise KeyError(f"{type(cls).__name__ if not isinstance(cls, type) else cls.__name__} "
                   f"declares no parameter {name!r}")


def check_declared(obj: Any, names: Sequence[str] | None = None) -> None:
    """Check the declared parameters of ``obj`` (those in ``names``, or all) against their
    declarations; a field left at None (a position derived later) is skipped.
    """
    for p in declared(obj):
        if names is not None and p.name not in names:
            continue
        value = getattr(obj, p.name)
        if value is None:
            continue
        if isinstance(value, tuple):
            for k, element in enumerate(value):
                p.check(element, f"{p.name}[{k + 1}]" if p.per else p.name)
        else:
            p.check(value)


def values_to_fields(cls: Any, values: Mapping[str, Any], modes: Sequence[tuple[int, int]],
                     n_patches: int, names: Sequence[str] | None = None) -> dict[str, Any]:
    """The declared fields of ``cls`` (those in ``names``, or all) from an FMU's value table:
    a tuple per mode or patch, a bool or int as declared.
    """
    out: dict[str, Any] = {}
    convert = {"Real": float, "Integer": int, "Boolean": bool}
    for p in declared(cls):
        if names is not None and p.name not in names:
            continue
        elements = [convert[p.kind](values[name]) for name in p.element_names(modes, n_patches)]
        out[p.name] = tuple(elements) if p.per else elements[0]
    return out
