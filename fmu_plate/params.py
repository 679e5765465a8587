"""Parameters of the smart plate, with validation.

Names are those of the FMUs' parameters; all values are SI. The defaults are
the plate of Al-Shuka et al. (2022): a 0.40 m x 0.35 m x 3 mm steel plate, two 25 x 25 x 0.25 mm
PZT-5A-like patch pairs at (a/4, b/2) and (3a/4, b/2), and a 10 N pulse for 1 s at the centre.

Every parameter is declared once, with ``fmu_runtime.parameters.parameter``: its unit,
description, bounds, whether it is tunable and whether it is one value per mode or patch. The
plate FMU's variables, the controllers' nominal-plate parameters, the validation and the
``cosim parameters`` listing are derived from these declarations.

Positions left at ``None`` are derived from the plate size (patches at a/4 and 3a/4 on the
mid-line, load and probe at the centre), so a user who changes ``a`` or ``b`` keeps a sensible
layout.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from fmu_runtime.errors import InconsistentParameters, ParameterError
from fmu_runtime.parameters import PER_MODE, PER_PATCH, check_declared, parameter

EPS0 = 8.8541878128e-12
"""Vacuum permittivity (F/m)."""

Mode = tuple[int, int]


def _as_tuple(value: float | Sequence[float]) -> tuple[float, ...]:
    if np.isscalar(value):
        return (float(value),)  # type: ignore[arg-type]
    return tuple(float(v) for v in value)  # type: ignore[union-attr]


# Initial amplitudes up to this many plate thicknesses: von Karman theory covers moderately
# large deflections of a few thicknesses; ten is already far outside the paper's range.
Q0_OVER_H = 10.0
# Initial modal velocities up to this (m/s), three times the speed of sound in air.
QD0_MAX = 1e3


INPLANE_ITEMS = (
    ("movable", "edges stay straight with zero mean normal stress"),
    ("immovable", "zero mean in-plane edge displacement (uniform membrane stresses)"),
)

PATCH_IDEAL, PATCH_LAMINATE = 0, 1
PATCH_MODEL_ITEMS = (
    ("ideal", "massless patches without stiffness, blocked-force coupling (the paper's model)"),
    ("laminate", "the patches' mass and bending stiffness in M and K (Kirchhoff laminate)"),
)


@dataclass(frozen=True)
class PlateParams:
    """Every parameter of the plate model (SI units).

    ``modes`` is an explicit list of (m, n) half-wave numbers; when it is ``None`` the
    ``n_modes`` lowest modes of the simply supported plate are used (both structural: an FMU's
    mode set is fixed when it is built). ``zeta``, ``q0`` and ``qd0`` are either one value for
    every mode or one value per mode; ``patch_x`` and ``patch_y`` one value per patch.
    """

    # Bounds (declared in the FMUs as min/max, checked by ``validate``) are physical, not
    # numerical comfort: beyond them the model describes no real plate, and the numbers it
    # would produce (SVD failures, overflow, endless substeps) mislead more than they help.
    # Lengths: 0.1 mm (a MEMS membrane) to 100 m (beyond any plate built as one piece).
    a: float = parameter(0.40, "m", "plate length in x", ge=1e-4, le=100.0)
    b: float = parameter(0.35, "m", "plate width in y", ge=1e-4, le=100.0)
    # Thickness: 1 um (a thin film) to 10 m (a/10 of the largest plate; see the thin-plate rule).
    h: float = parameter(3e-3, "m", "plate thickness", ge=1e-6, le=10.0)
    # Moduli: 1 MPa (soft rubber) to 10 TPa (beyond diamond's 1.2 TPa).
    E: float = parameter(210e9, "Pa", "Young's modulus of the plate", ge=1e6, le=1e13)
    # Density: 1 kg/m3 (aerogels) to 1e5 kg/m3 (beyond osmium's 22.6e3).
    rho: float = parameter(7800.0, "kg/m3", "density of the plate", ge=1.0, le=1e5)
    nu: float = parameter(0.3, "1", "Poisson's ratio of the plate", gt=0.0, lt=0.5)
    # modes (structural) and damping
    n_modes: int = 2
    modes: tuple[Mode, ...] | None = None
    zeta: float | tuple[float, ...] = parameter(0.005, "1", "modal damping ratio of {mode}",
                                                ge=0.0, lt=1.0, tunable=True, per=PER_MODE)
    nonlinear: bool = parameter(True, None, "include the von Karman cubic coupling")
    inplane: int = parameter(1, None, "in-plane edge condition: 0 movable, 1 immovable",
                             items=INPLANE_ITEMS, enumeration="InplaneEdges")
    # piezo patch pairs (actuator on the top face, sensor below it on the bottom face)
    patch_x: tuple[float, ...] | None = parameter(None, "m", "x of the centre of {patch}",
                                                  ge=0.0, per=PER_PATCH)
    patch_y: tuple[float, ...] | None = parameter(None, "m", "y of the centre of {patch}",
                                                  ge=0.0, per=PER_PATCH)
    # Patch sizes: as the plate's lengths (each patch must also lie on the plate).
    patch_a: float = parameter(25e-3, "m", "patch length in x (actuator and sensor)",
                               ge=1e-4, le=100.0)
    patch_b: float = parameter(25e-3, "m", "patch width in y (actuator and sensor)",
                               ge=1e-4, le=100.0)
    patch_h: float = parameter(0.25e-3, "m", "patch thickness", ge=1e-6, le=10.0)
    E_p: float = parameter(63e9, "Pa", "Young's modulus of the piezo layers", ge=1e6, le=1e13)
    # PZT-5A: 7750 kg/m3; bounds as the plate's density.
    rho_p: float = parameter(7750.0, "kg/m3", "density of the piezo layers (laminate patches)",
                             ge=1.0, le=1e5)
    nu_p: float = parameter(0.3, "1", "Poisson's ratio of the piezo layers", gt=0.0, lt=0.5)
    # |d31| up to 1e-8 m/V: five times the strongest known piezoelectrics (PMN-PT crystals).
    d31: float = parameter(-171e-12, "m/V", "piezoelectric strain constant d31 (negative for "
                           "PZT)", ge=-1e-8, le=1e-8)
    # Relative permittivity 1 (vacuum) to 1e5 (beyond relaxor ferroelectrics' ~3e4).
    eps33: float = parameter(1700 * EPS0, "F/m", "permittivity of the piezo layers", ge=EPS0,
                             le=1e5 * EPS0)
    patch_model: int = parameter(PATCH_IDEAL, None, "patch model: 0 ideal (massless, blocked "
                                 "force), 1 laminate (patch mass and stiffness in M and K)",
                                 items=PATCH_MODEL_ITEMS, enumeration="PatchModel")
    # built-in rectangular force pulse at (load_x, load_y); f_ext acts at the same point
    # |F| up to 1 GN (the weight of 100 000 t); a force that drives the plate beyond its
    # validity ends in a discarded step, not in a hang.
    pulse_F: float = parameter(10.0, "N", "amplitude of the built-in force pulse at (load_x, "
                               "load_y)", ge=-1e9, le=1e9, tunable=True)
    # Times up to 1e9 s (32 years), beyond any simulation of a vibrating plate.
    pulse_t0: float = parameter(0.0, "s", "start time of the built-in pulse", ge=0.0, le=1e9,
                                tunable=True)
    pulse_T: float = parameter(1.0, "s", "duration of the built-in pulse", ge=0.0, le=1e9,
                               tunable=True)
    load_x: float | None = parameter(None, "m", "x of the point force (pulse and f_ext)",
                                     ge=0.0, tunable=True)
    load_y: float | None = parameter(None, "m", "y of the point force (pulse and f_ext)",
                                     ge=0.0, tunable=True)
    # initial state
    q0: float | tuple[float, ...] = parameter(0.0, "m", "initial modal amplitude of {mode}",
                                              per=PER_MODE)
    qd0: float | tuple[float, ...] = parameter(0.0, "m/s", "initial modal velocity of {mode}",
                                               ge=-QD0_MAX, le=QD0_MAX, per=PER_MODE)
    # deflection probe
    probe_x: float | None = parameter(None, "m", "x of the deflection probe w_probe", ge=0.0,
                                      tunable=True)
    probe_y: float | None = parameter(None, "m", "y of the deflection probe w_probe", ge=0.0,
                                      tunable=True)
    # integrator: largest phase advance omega_max * dt per internal RK4 substep (rad). Below
    # 1e-3 rad RK4's error (~phase^5) is at the rounding level, so smaller values only cost
    # time; above 1 rad RK4 loses accuracy (it is unstable beyond 2.8 rad).
    max_phase_step: float = parameter(
        0.16, "rad", "largest phase advance per internal RK4 substep (accuracy)", ge=1e-3,
        le=1.0)

    def __post_init__(self) -> None:
        def put(name: str, value: object) -> None:
            object.__setattr__(self, name, value)

        # Geometry has to be valid before positions can be derived from it.
        check_declared(self, ("a", "b"))
        if self.patch_x is None:
            put("patch_x", (self.a / 4, 3 * self.a / 4))
        if self.patch_y is None:
            put("patch_y", tuple(self.b / 2 for _ in self.patch_x))  # type: ignore[union-attr]
        for name in ("load_x", "probe_x"):
            if getattr(self, name) is None:
                put(name, self.a / 2)
        for name in ("load_y", "probe_y"):
            if getattr(self, name) is None:
                put(name, self.b / 2)
        put("patch_x", _as_tuple(self.patch_x))  # type: ignore[arg-type]
        put("patch_y", _as_tuple(self.patch_y))  # type: ignore[arg-type]
        for name in ("zeta", "q0", "qd0"):
            value = getattr(self, name)
            if not np.isscalar(value):
                put(name, _as_tuple(value))
        if self.modes is not None:
            put("modes", tuple((int(m), int(n)) for m, n in self.modes))
            put("n_modes", len(self.modes))
        validate(self)

    def with_(self, **changes: object) -> PlateParams:
        """A copy with some parameters changed (and validated)."""
        return replace(self, **changes)  # type: ignore[arg-type]

    @property
    def D(self) -> float:
        """Bending stiffness E h^3 / (12 (1 - nu^2)) (N m)."""
        return self.E * self.h**3 / (12.0 * (1.0 - self.nu**2))

    @property
    def n_patches(self) -> int:
        return len(self.patch_x)  # type: ignore[arg-type]


def _fail(name: str, allowed: str, value: object, several: bool = False) -> None:
    error = InconsistentParameters if several else ParameterError
    raise error(name, f"must be {allowed} (got {value!r})")


def _check_inside(p: PlateParams, xname: str, yname: str) -> None:
    x, y = getattr(p, xname), getattr(p, yname)
    if not 0.0 <= x <= p.a:
        _fail(xname, f"within the plate, 0 <= {xname} <= a = {p.a}", x, several=True)
    if not 0.0 <= y <= p.b:
        _fail(yname, f"within the plate, 0 <= {yname} <= b = {p.b}", y, several=True)


def _check_per_mode(p: PlateParams, name: str, n: int) -> None:
    value = getattr(p, name)
    if isinstance(value, tuple) and len(value) != n:
        _fail(name, f"one value or {n} values (one per mode)", value)


def validate(p: PlateParams) -> None:
    """Raise ``ParameterError`` naming the parameter and its allowed range if ``p`` is
    impossible (``InconsistentParameters`` for a rule between several).
    """
    check_declared(p)
    if p.h >= min(p.a, p.b) / 10:
        _fail("h", f"< min(a, b)/10 = {min(p.a, p.b) / 10:g} m for thin-plate theory", p.h,
              several=True)
    if p.modes is None:
        if not (isinstance(p.n_modes, int) and p.n_modes >= 1):
            _fail("n_modes", "an integer >= 1", p.n_modes)
    else:
        if len(p.modes) < 1:
            _fail("modes", "a list of at least one (m, n) pair", p.modes)
        for m, n in p.modes:
            if m < 1 or n < 1:
                _fail("modes", "pairs of half-wave numbers m >= 1, n >= 1", p.modes)
        if len(set(p.modes)) != len(p.modes):
            _fail("modes", "a list without repeated modes", p.modes)
    for name in ("zeta", "q0", "qd0"):
        _check_per_mode(p, name, p.n_modes)
    for q in (p.q0 if isinstance(p.q0, tuple) else (p.q0,)):
        if abs(q) > Q0_OVER_H * p.h:
            _fail("q0", f"within +-{Q0_OVER_H:g} plate thicknesses, |q0| <= "
                  f"{Q0_OVER_H * p.h:g} m (von Karman theory)", p.q0, several=True)
    _check_inside(p, "load_x", "load_y")
    _check_inside(p, "probe_x", "probe_y")
    _check_patches(p)


def _check_patches(p: PlateParams) -> None:
    px, py = p.patch_x, p.patch_y
    assert px is not None and py is not None
    # Sizes before positions: a patch larger than the plate has no position range at all.
    if p.patch_a > p.a:
        _fail("patch_a", f"<= a = {p.a:g} m (the patch must fit on the plate)", p.patch_a,
              several=True)
    if p.patch_b > p.b:
        _fail("patch_b", f"<= b = {p.b:g} m (the patch must fit on the plate)", p.patch_b,
              several=True)
    if len(px) < 1:
        _fail("patch_x", "at least one patch centre", px)
    if len(px) != len(py):
        _fail("patch_y", f"as many values as patch_x ({len(px)})", py)
    ha, hb = p.patch_a / 2, p.patch_b / 2
    for k, (x, y) in enumerate(zip(px, py, strict=True)):
        if not ha <= x <= p.a - ha:
            _fail(f"patch_x[{k + 1}]", f"in [{ha:g}, {p.a - ha:g}] so the patch lies on the plate",
                  x, several=True)
        if not hb <= y <= p.b - hb:
            _fail(f"patch_y[{k + 1}]", f"in [{hb:g}, {p.b - hb:g}] so the patch lies on the plate",
                  y, several=True)
    for k in range(len(px)):
        for j in range(k):
            # Touching patches are fine: compare with a relative tolerance for rounding.
            if (abs(px[k] - px[j]) < p.patch_a * (1 - 1e-9)
                    and abs(py[k] - py[j]) < p.patch_b * (1 - 1e-9)):
                _fail(f"patch_x[{k + 1}]",
                      f"at least patch_a = {p.patch_a:g} m (in x) or patch_b = {p.patch_b:g} m "
                      f"(in y) away from patch {j + 1} (patches must not overlap)", px[k],
                      several=True)
