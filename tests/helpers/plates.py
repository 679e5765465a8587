"""Plates of published comparisons."""

from __future__ import annotations

from fmu_plate import PlateParams


def square_params(**changes: object) -> PlateParams:
    """A 0.5 m square steel plate, h = 2 mm (the patch layout follows a and b)."""
    return PlateParams(a=0.5, b=0.5, h=2e-3, **changes)  # type: ignore[arg-type]
