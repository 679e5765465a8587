"""The monolithic reference: the same plate and controller code stepped in-process, no FMI.

It builds the value tables the FMUs would hold (their declared variables, start values and the
same ``NAME=VALUE`` assignments), turns them into the pure ``PlateModel`` and controller with
the FMUs' own mapping functions, and steps them in the master's orderings. So it is both a
correctness oracle for the co-simulation (identical results for the same ordering and step) and
the performance anchor of ``benchmarks/bench_cosim.py``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import numpy as np

from fmu_controller.closed_loop import run_closed_loop
from fmu_controller.controller_fmu import controller_from_values, controller_variables
from fmu_controller.registry import law_named
from fmu_plate.model import PlateModel
from fmu_plate.plate_fmu import params_from_values, plate_variables

from .results import Results
from .system import (
    CTRL,
    GAUSS_SEIDEL,
    PLATE,
    Assignment,
    check_ordering,
    resolve_assignments,
    step_count,
    structure_for,
)


def _value_tables(specs: dict[str, list], assignments: Sequence[Assignment]) -> dict[str, dict]:
    """The value table of each FMU after the assignments, by the master's rules."""
    tables = {key: {s.name: s.start for s in sp} for key, sp in specs.items()}
    variables = {key: {s.name: (s.kind, s.causality, {item: k for k, (item, _) in
                                                        enumerate(s.items)})
                       for s in sp} for key, sp in specs.items()}
    for key, name, value in resolve_assignments(assignments, variables):
        tables[key][name] = value
    return tables


def run_reference(law: str | None, parameters: Sequence[str] = (), stop_time: float = 2.0,
                  step: float = 1e-4, ordering: str = GAUSS_SEIDEL,
                  modes: Sequence[tuple[int, int]] | int = ((1, 1), (2, 1)), n_patches: int = 2,
                  f_ext: Callable[[float], float] | None = None,
                  controller_modes: Sequence[tuple[int, int]] | int | None = None) -> Results:
    """The co-simulation of Plate and Controller<law> (or the open loop), without FMI.

    ``modes``: the plate's (the truth: a list, or the N lowest); ``controller_modes``: the
    controller's design model (default: the plate's), as FMUs built with these mode sets.
    """
    assignments = [Assignment.parse(p) for p in parameters]
    structure = structure_for(modes, n_patches)  # the layout the build gives the FMUs
    modes = list(structure.modes)
    defaults = structure.params()
    specs = {PLATE: plate_variables(modes, n_patches, defaults)}
    design = structure_for(controller_modes, n_patches) if controller_modes is not None \
        else structure
    ctrl_modes = list(design.modes)
    if law is not None:
        specs[CTRL] = controller_variables(law_named(law), ctrl_modes, n_patches,
                                           design.params())
    tables = _value_tables(specs, assignments)
    plate_specs, ctrl_specs = specs[PLATE], specs.get(CTRL, [])
    plate_values = tables[PLATE]
    plate = PlateModel(params_from_values(plate_values, modes, n_patches))
    controller = None
    if law is not None:
        controller = controller_from_values(law_named(law), tables[CTRL], ctrl_modes, n_patches)
    check_ordering(ordering)
    step_count(stop_time, step)
    p, n = plate.n_patches, plate.n_modes
    constant_force = float(plate_values["f_ext"])
    start = time.perf_counter()
    loop = run_closed_loop(plate, controller, stop_time, step,
                           f_ext or (lambda _t: constant_force), ordering,
                           np.array([plate_values[f"v_act[{k + 1}]"] for k in range(p)]))
    wall = time.perf_counter() - start

    # The master's columns: plate outputs at t_k; a controller's outputs after its step at
    # t_k are recorded in row k + 1 (row 0 holds their start values, zero).
    columns = {f"{PLATE}.v_sens[{k + 1}]": loop.v_sens[:, k] for k in range(p)}
    columns |= {f"{PLATE}.q[{i + 1}]": loop.q[:, i] for i in range(n)}
    columns |= {f"{PLATE}.qd[{i + 1}]": loop.qd[:, i] for i in range(n)}
    columns[f"{PLATE}.w_probe"] = loop.q @ plate.probe_shape
    specs_by_name = {f"{PLATE}.{s.name}": s for s in plate_specs}
    if controller is not None:
        def after_step(values: np.ndarray) -> np.ndarray:
            return np.concatenate([np.zeros((1, values.shape[1])), values[:-1]])

        for base, data in (("v_act", loop.command), ("q_hat", loop.q_hat),
                           ("qd_hat", loop.qd_hat)):
            shifted = after_step(data)
            columns |= {f"{CTRL}.{base}[{j + 1}]": shifted[:, j] for j in range(data.shape[1])}
        specs_by_name |= {f"{CTRL}.{s.name}": s for s in ctrl_specs}
    all_units = {"time": "s"} | {name: specs_by_name[name].unit or "" for name in columns}
    meta = {"reference": "monolithic", "law": law, "parameters": list(parameters),
            "step": step, "ordering": ordering, "wall_time_s": wall,
            "real_time_factor": stop_time / wall if wall > 0 else float("inf"),
            "plate_h": plate.params.h, "patch_h": plate.params.patch_h,
            "modes": modes, "controller_modes": ctrl_modes if law is not None else None}
    return Results(loop.t, columns, all_units, meta)
