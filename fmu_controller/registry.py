"""The one registry of control laws: everything else about a law is derived from its class.

A law is a ``ModalController`` subclass decorated with ``@register_law``. Its class attributes
say what the rest of the project needs:

* ``name``: the short name of the CLI (``--controller NAME``) and of ``make_controller``;
* ``model_identifier``: the FMU's model identifier (``build_fmus.py`` builds one per law);
* ``title``: one line for the FMU's description and the documentation;
* ``gains_type``: a frozen dataclass of gains, each declared with
  ``fmu_runtime.parameters.parameter`` (unit, description, bounds); they become the FMU's
  parameters, with those units and bounds.

Registering a law is all it takes to get an FMU, a CLI name and a place in ``cosim compare``.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, TypeVar

from fmu_runtime.parameters import declared

if TYPE_CHECKING:
    from .laws import ModalController

CONTROLLERS: dict[str, type[ModalController]] = {}
"""Registered laws by short name, in registration order."""

LawClass = TypeVar("LawClass", bound="type[ModalController]")


def register_law(cls: LawClass) -> LawClass:
    """Class decorator: add a law to ``CONTROLLERS`` after checking its metadata."""
    problems = []
    if not cls.name or not cls.name.isidentifier() or cls.name != cls.name.lower():
        problems.append(f"name {cls.name!r} must be a lower-case identifier")
    if not cls.model_identifier.isidentifier():
        problems.append(f"model_identifier {cls.model_identifier!r} must be an identifier")
    if not cls.title:
        problems.append("title is empty")
    declared_names = {p.name for p in declared(cls.gains_type)}
    for f in dataclasses.fields(cls.gains_type):
        if f.name not in declared_names:
            problems.append(f"gain {f.name!r} is not declared (declare it with "
                            "fmu_runtime.parameters.parameter)")
    for other in CONTROLLERS.values():
        if other is cls or other.__qualname__ == cls.__qualname__ \
                and other.__module__ == cls.__module__:
            continue  # the same class registered again (a module imported twice)
        if other.name == cls.name:
            problems.append(f"name {cls.name!r} is taken by {other.__qualname__}")
        if other.model_identifier == cls.model_identifier:
            problems.append(f"model_identifier {cls.model_identifier!r} is taken by "
                            f"{other.__qualname__}")
    if problems:
        raise ValueError(f"cannot register {cls.__qualname__}: " + "; ".join(problems))
    CONTROLLERS[cls.name] = cls
    return cls


def law_named(name: str) -> type[ModalController]:
    """The registered law of this short name (case-insensitive)."""
    try:
        return CONTROLLERS[name.lower()]
    except KeyError:
        raise ValueError(f"unknown controller {name!r}; choose from {list(CONTROLLERS)}") \
            from None


def model_identifiers() -> dict[str, str]:
    """Short name -> FMU model identifier of every registered law."""
    return {name: cls.model_identifier for name, cls in CONTROLLERS.items()}
