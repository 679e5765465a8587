"""One declaration per parameter: validation, the FMUs' variables and the listing all follow it."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fmpy import read_model_description

from fmu_controller import CONTROLLERS, make_controller
from fmu_plate import PlateParams
from fmu_runtime.errors import ParameterError
from fmu_runtime.parameters import Parameter, declared, parameter

ALL_DECLARATIONS = [("plate", p) for p in declared(PlateParams)] + [
    (name, p) for name, law in CONTROLLERS.items() for p in declared(law.gains_type)]


def outside(p: Parameter) -> list[float]:
    """Values just outside each finite bound of ``p`` (an open bound: the bound itself)."""
    values = []
    if p.items:
        values.append(len(p.items))
    for closed, open_, step in ((p.ge, p.gt, -1), (p.le, p.lt, +1)):
        if closed is not None:
            past = 1.0 if p.kind == "Integer" else max(abs(closed), 1.0) * 1e-6
            values.append(closed + step * past)
        elif open_ is not None:
            values.append(open_)
    return values


@pytest.mark.parametrize(("owner", "p"), ALL_DECLARATIONS, ids=lambda x: getattr(x, "name", x))
def test_every_declared_bound_is_enforced_and_named(owner: str, p: Parameter) -> None:
    """A value past any declared bound is refused by a ParameterError that names the
    parameter and says what is allowed, for the plate and for every law's gains."""
    for value in outside(p):
        kind_value: float | int = int(value) if p.kind == "Integer" else value
        given = (kind_value,) * (2 if p.per else 1) if p.per else kind_value
        with pytest.raises(ParameterError) as err:
            if owner == "plate":
                PlateParams(**{p.name: given})
            else:
                make_controller(owner, PlateParams(), **{p.name: kind_value})
        named = f"{p.name}[1]" if p.per else p.name  # an element is named by its index
        assert err.value.concerns(named) and f"'{named}'" in str(err.value), str(err.value)
        assert p.allowed() in str(err.value)


@pytest.mark.parametrize(("declaration", "text"), [
    (parameter(0.0, "V", "", ge=0.0, zero_means="no limit"), ">= 0 V (0 means no limit)"),
    (parameter(0.5, "1", "", gt=0.0, lt=1.0), "in (0, 1)"),
    (parameter(0.5, "1", "", gt=0.0, le=1.0), "in (0, 1]"),
    (parameter(1.0, "rad/s", "", gt=0.0), "> 0 rad/s"),
    (parameter(15, None, "", ge=1, le=100), "an integer in [1, 100]"),
    (parameter(0, None, "", items=(("fold", ""), ("restart", ""))), "0 (fold) or 1 (restart)"),
])
def test_the_allowed_range_reads_as_declared(declaration: object, text: str) -> None:
    p = declaration.metadata["parameter"]  # type: ignore[attr-defined]
    assert p.allowed() == text


def test_bounds_are_spelled_once() -> None:
    with pytest.raises(TypeError, match="one lower bound"):
        parameter(1.0, "m", "", ge=0.0, gt=0.0)


def _structure(md: object) -> tuple[list[tuple[int, int]], int]:
    names = {v.name for v in md.modelVariables}  # type: ignore[attr-defined]
    n_modes = sum(1 for n in names if n.startswith("mode_m["))
    n_patches = sum(1 for n in names if n.startswith("v_sens["))
    return [(0, 0)] * n_modes, n_patches


def _assert_matches_declarations(fmu: Path, declarations: list[Parameter]) -> None:
    md = read_model_description(str(fmu))
    modes, n_patches = _structure(md)
    expected = {name: p for p in declarations for name in p.element_names(modes, n_patches)}
    variables = {v.name: v for v in md.modelVariables if v.causality == "parameter"}
    assert set(variables) == set(expected), fmu.name  # every declared parameter, nothing else
    for name, v in variables.items():
        p = expected[name]
        assert v.type == ("Enumeration" if p.items else p.kind), name
        assert v.unit == (p.unit if p.kind == "Real" else None), name
        low, high = (0, len(p.items) - 1) if p.items else (p.low, p.high)
        for declared_bound, written in ((low, v.min), (high, v.max)):
            if p.items:  # the enumeration's items are its range
                continue
            assert (written is None) == (declared_bound is None), (name, written)
            if written is not None:
                assert math.isclose(float(written), declared_bound, rel_tol=1e-15), name


def test_the_fmus_declare_exactly_the_declared_parameters(fmu_dir: Path) -> None:
    """The model descriptions carry every declared parameter (per mode and patch), with its
    type, unit and bounds, and no parameter that is not declared."""
    _assert_matches_declarations(fmu_dir / "Plate.fmu", declared(PlateParams))
    from fmu_controller.controller_fmu import NOMINAL_PLATE

    nominal = [p for p in declared(PlateParams) if p.name in NOMINAL_PLATE]
    for law in CONTROLLERS.values():
        _assert_matches_declarations(fmu_dir / f"{law.model_identifier}.fmu",
                                     [*declared(law.gains_type), *nominal])
