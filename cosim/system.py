"""The coupled system of a plate and a controller, in one place.

Everything that defines the system independently of who runs it, shared by the fmpy master
(``master.py``), the monolithic reference (``reference.py``) and the SSP/OSP exports
(``export.py``):

* the structure both FMUs are built for (modes and patch layout, ``structure_for``);
* the connection rule: plate ``v_sens[k]`` -> controller ``v_sens[k]`` and controller
  ``v_act[k]`` -> plate ``v_act[k]`` (``connections``);
* parameter assignments ``NAME=VALUE`` (every FMU that has NAME), ``plate.NAME=VALUE`` or
  ``ctrl.NAME=VALUE`` and their typed values (``Assignment``, ``resolve_assignments``);
* the orderings (Gauss-Seidel: controller then plate; Jacobi: both from the previous outputs)
  and the fixed-step grid (``check_ordering``, ``step_count``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmu_controller.closed_loop import GAUSS_SEIDEL, JACOBI
from fmu_controller.registry import CONTROLLERS
from fmu_plate.modes import lowest_modes
from fmu_plate.params import PlateParams
from fmu_plate.simulate import communication_steps
from fmu_runtime.slave import BuildStructure

from .fmi import model_description

PLATE, CTRL = "plate", "ctrl"
ORDERINGS = (GAUSS_SEIDEL, JACOBI)

__all__ = ["CTRL", "GAUSS_SEIDEL", "JACOBI", "ORDERINGS", "PLATE", "Assignment",
           "ConfigurationError", "Structure", "check_ordering", "connections", "convert",
           "declared_modes", "index_names", "registered_law", "resolve_assignments", "step_count",
           "structure_for", "variable_kinds"]


class ConfigurationError(ValueError):
    """The FMUs, connections or parameters do not fit; nothing was simulated."""


# ---- structure ------------------------------------------------------------------------------
@dataclass(frozen=True)
class Structure(BuildStructure):
    """The structural choices fixed at build time (modes and patch layout), as the FMUs read
    them, with the default plate they give.
    """

    def params(self) -> PlateParams:
        """The default plate of this structure."""
        return PlateParams(modes=self.modes, patch_x=self.patch_x, patch_y=self.patch_y)


def structure_for(modes: Sequence[tuple[int, int]] | int = 2, n_patches: int = 2) -> Structure:
    """N lowest modes (or an explicit list) and P patches spread evenly along y = b/2."""
    defaults = PlateParams()
    if isinstance(modes, int):
        if modes < 1:
            raise ConfigurationError(f"--modes must be >= 1 (got {modes})")
        mode_list = lowest_modes(modes, defaults.a, defaults.b)
    else:
        mode_list = tuple((int(m), int(n)) for m, n in modes)
    if n_patches < 1:
        raise ConfigurationError(f"--patches must be >= 1 (got {n_patches})")
    structure = Structure(mode_list,
                          tuple((2 * k + 1) * defaults.a / (2 * n_patches)
                                for k in range(n_patches)),
                          tuple(defaults.b / 2 for _ in range(n_patches)))
    try:
        structure.params()
    except ValueError as exc:
        raise ConfigurationError(f"the default layout of {n_patches} patches and modes "
                                 f"{mode_list} is invalid: {exc}") from exc
    return structure


# ---- connections -----------------------------------------------------------------------------
def index_names(names: Sequence[str], base: str) -> list[str]:
    """The structured names base[1], base[2], ... among ``names``, sorted by index."""
    found = [n for n in names if n.startswith(base + "[") and n.endswith("]")
             and n[len(base) + 1: -1].isdigit()]
    return sorted(found, key=lambda n: int(n[len(base) + 1: -1]))


def connections(plate: Mapping[str, str],
                ctrl: Mapping[str, str]) -> list[tuple[str, str, str, str]]:
    """(source FMU, source variable, target FMU, target variable) of every connection.

    ``plate`` and ``ctrl`` map variable names to causalities. The caller checks that the counts
    match (``CoSimulation.check`` says what does not fit).
    """
    def of(variables: Mapping[str, str], causality: str, base: str) -> list[str]:
        return index_names([n for n, c in variables.items() if c == causality], base)

    sens = of(plate, "output", "v_sens")
    act = of(ctrl, "output", "v_act")
    sens_in = set(of(ctrl, "input", "v_sens"))
    act_in = set(of(plate, "input", "v_act"))
    return ([(PLATE, n, CTRL, n) for n in sens if n in sens_in]
            + [(CTRL, n, PLATE, n) for n in act if n in act_in])


def declared_modes(variables: Mapping[str, Any]) -> list[tuple[int, int]]:
    """The (m, n) mode list an FMU publishes as mode_m[i], mode_n[i] constants (or [])."""
    modes, i = [], 1
    while f"mode_m[{i}]" in variables and f"mode_n[{i}]" in variables:
        modes.append((int(variables[f"mode_m[{i}]"].start),
                      int(variables[f"mode_n[{i}]"].start)))
        i += 1
    return modes


def registered_law(controller_fmu: str | Path) -> str | None:
    """The short name of the built-in law a controller FMU was built from, by its model
    identifier (None for any other FMU, or a file that is no readable FMU).
    """
    try:
        identifier = model_description(controller_fmu).coSimulation.modelIdentifier
    except Exception:  # noqa: BLE001 - not a readable FMU: the master says why when it loads it
        return None
    return next((name for name, law in CONTROLLERS.items()
                 if law.model_identifier == identifier), None)


# ---- orderings and the step grid --------------------------------------------------------------
def check_ordering(ordering: str) -> None:
    if ordering not in ORDERINGS:
        raise ConfigurationError(f"ordering must be {GAUSS_SEIDEL!r} or {JACOBI!r} "
                                 f"(got {ordering!r})")


def step_count(stop_time: float, step: float, start_time: float = 0.0) -> int:
    """The number of communication steps from start to stop (a whole, positive multiple)."""
    try:
        return communication_steps(stop_time, step, start_time)
    except ValueError as exc:
        raise ConfigurationError(str(exc)) from None


def variable_kinds(model_variables: Sequence[Any]) -> dict[str, tuple[str, str, dict[str, int]]]:
    """{name: (type, causality, items)} of fmpy model variables, items of an Enumeration."""
    out = {}
    for v in model_variables:
        items = {}
        if v.type == "Enumeration" and v.declaredType is not None:
            items = {item.name: int(item.value) for item in v.declaredType.items}
        out[v.name] = (v.type, v.causality, items)
    return out


# ---- parameter assignments ---------------------------------------------------------------------
@dataclass
class Assignment:
    """``NAME=VALUE``, ``plate.NAME=VALUE`` or ``ctrl.NAME=VALUE`` as given by the user."""

    target: str | None  # 'plate', 'ctrl' or None (every FMU that has the name)
    name: str
    text: str

    @staticmethod
    def parse(text: str) -> Assignment:
        if "=" not in text:
            raise ConfigurationError(f"parameter assignment {text!r} must look like NAME=VALUE, "
                                     "plate.NAME=VALUE or ctrl.NAME=VALUE")
        name, value = (s.strip() for s in text.split("=", 1))
        target = None
        for prefix in (PLATE, CTRL):
            if name.startswith(prefix + "."):
                target, name = prefix, name[len(prefix) + 1:]
        if not name or not value:
            raise ConfigurationError(f"parameter assignment {text!r} has an empty name or value")
        return Assignment(target, name, value)

    def __str__(self) -> str:
        return f"{self.target + '.' if self.target else ''}{self.name}={self.text}"


def convert(value: str | float | bool, kind: str, name: str,
            items: Mapping[str, int] | None = None) -> Any:
    """A value for an FMI variable of type ``kind`` (Real, Integer, Boolean, Enumeration);
    an option (an Enumeration, or an Integer with named ``items``) takes an item name too.
    """
    text = str(value).strip()
    if items and text in items:
        return items[text]
    try:
        if kind == "Real":
            return float(text)
        if kind in ("Integer", "Enumeration"):
            number = float(text)
            if not number.is_integer():
                raise ValueError
            if items and int(number) not in items.values():
                raise ValueError  # not an option: the message below lists them
            return int(number)
        if kind == "Boolean":
            lowered = text.lower()
            if lowered in ("1", "true", "yes", "on"):
                return True
            if lowered in ("0", "false", "no", "off"):
                return False
            raise ValueError
    except ValueError:
        pass
    else:
        raise ConfigurationError(f"{name}: variables of type {kind} are not supported here")
    allowed = {"Real": "a number", "Integer": "an integer", "Enumeration": "an integer",
               "Boolean": "true/false or 1/0"}.get(kind, kind)
    if items:
        allowed = "one of " + ", ".join(f"{k} ({v})" for k, v in items.items())
    raise ConfigurationError(f"{name} is {kind}: {text!r} is not {allowed}")


def resolve_assignments(assignments: Sequence[Assignment],
                        variables: Mapping[str, Mapping[str, tuple[str, str, Mapping[str, int]]]],
                        skip_foreign: bool = False) -> list[tuple[str, str, Any]]:
    """(FMU key, variable, typed value) for every assignment, by the master's rules.

    ``variables`` maps each FMU key ('plate', 'ctrl') to {name: (type, causality, items)}
    (items: option names -> values, as ``variable_kinds`` gives them). NAME goes
    to every FMU with a parameter or input of that name, plate.NAME / ctrl.NAME to one; an
    unknown name or an FMU not in the run is an error unless ``skip_foreign``.
    """
    out = []
    for a in assignments:
        if a.target and a.target not in variables:
            if skip_foreign:
                continue
            raise ConfigurationError(f"{a.target}.{a.name}: there is no {a.target} FMU in "
                                     "this run")
        hits = [key for key in ([a.target] if a.target else list(variables))
                if variables[key].get(a.name, ("", ""))[1] in ("parameter", "input")]
        if not hits:
            if skip_foreign:
                continue
            where = a.target or " or ".join(variables)
            raise ConfigurationError(f"unknown parameter {a.name!r}: {where} has no parameter "
                                     "or input of that name")
        out += [(key, a.name, convert(a.text, variables[key][a.name][0], f"{key}.{a.name}",
                                      variables[key][a.name][2])) for key in hits]
    return out
