"""What laminate patches change (``patch_model = 1`` against the ideal patches): the modal mass
the patch pairs add to (1,1) and (2,1), the frequency shifts, and the static collocated sensor
voltage per actuator volt, for square patches of 25, 100 and 150 mm at the paper's centres, on
the paper's 3 mm steel plate and on a 2 mm aluminium one. The plate's modes are Rayleigh-Ritz
modes on the N lowest sine modes; the table gives N = 24 and, for the static coupling, how it
moves with N (a small patch stiffens the plate locally, which only short waves resolve).

    .venv/bin/python benchmarks/patch_shifts.py
"""

from __future__ import annotations

import numpy as np

from fmu_plate import PlateModel, PlateParams
from fmu_plate.params import PATCH_IDEAL, PATCH_LAMINATE
from fmu_plate.piezo import patch_matrices

PLATES = {"steel, 3 mm": {}, "aluminium, 2 mm": {"E": 70e9, "rho": 2700.0, "nu": 0.33,
                                                 "h": 2e-3}}
SIZES = (0.025, 0.1, 0.15)  # m
MODES = 24
CONVERGENCE = (6, 24, 96)


def static_coupling(p: PlateParams) -> float:
    """Open-circuit voltage of sensor 1 per volt held on actuator 1, at rest (V/V)."""
    m = PlateModel(p.with_(nonlinear=False), native=False)
    return float((m.sensor @ (m.actuator / m.stiffness[:, None]))[0, 0])


def main() -> None:
    print("| plate | patch | added mass (1,1), (2,1) | frequency shift (1,1), (2,1) | "
          "static sensor V/V, laminate / ideal, N = " + ", ".join(map(str, CONVERGENCE)) + " |")
    print("|---|---|---|---|---|")
    for plate, material in PLATES.items():
        for size in SIZES:
            p = PlateParams(n_modes=MODES, patch_a=size, patch_b=size, nonlinear=False,
                            **material)
            ideal = PlateModel(p.with_(patch_model=PATCH_IDEAL), native=False)
            laminate = PlateModel(p.with_(patch_model=PATCH_LAMINATE), native=False)
            added, _ = patch_matrices(p, ideal.modes)
            mass = np.diag(added)[:2] / ideal.mass[:2]
            shift = laminate.omega[:2] / ideal.omega[:2] - 1
            ratios = [static_coupling(p.with_(n_modes=n, patch_model=PATCH_LAMINATE))
                      / static_coupling(p.with_(n_modes=n, patch_model=PATCH_IDEAL))
                      for n in CONVERGENCE]
            print(f"| {plate} | {size * 1e3:g} mm | +{mass[0]:.1%}, +{mass[1]:.1%} | "
                  f"{shift[0]:+.2%}, {shift[1]:+.2%} | "
                  + ", ".join(f"{r:.3f}" for r in ratios) + " |")


if __name__ == "__main__":
    main()
