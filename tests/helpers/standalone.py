"""What the standalone FMUs' tests share: reading an FMU's outputs, comparing two runs, and
randomised plates inside every rule."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi3 import FMU3Slave

from cosim.fmi import FmuInstance

RTOL = 1e-12


def outputs_of(fmu: FmuInstance) -> np.ndarray:
    names = [v.name for v in fmu.model_description.modelVariables if v.causality == "output"]
    return np.array(fmu.get_reals([fmu.vr(n) for n in names]))


def assert_equal(python: np.ndarray, standalone: np.ndarray) -> None:
    scale = np.abs(python).max(axis=0)
    scale[scale == 0] = 1.0
    assert np.all(np.isfinite(standalone))
    worst = (np.abs(standalone - python) / scale).max()
    assert worst <= RTOL, f"largest difference {worst:.3g} of the output's range"


def random_parameters(rng: np.random.Generator) -> dict:
    """A plate well away from the defaults, inside every rule."""
    a = rng.uniform(0.25, 0.8)
    b = rng.uniform(0.25, 0.8)
    return {
        "a": a, "b": b, "h": rng.uniform(1e-3, 5e-3), "E": rng.uniform(60e9, 220e9),
        "rho": rng.uniform(2500.0, 8000.0), "nu": rng.uniform(0.25, 0.35),
        "zeta[1]": rng.uniform(0.001, 0.05), "zeta[2]": rng.uniform(0.001, 0.05),
        "nonlinear": bool(rng.integers(2)), "inplane": int(rng.integers(2)),
        "patch_model": int(rng.integers(2)),
        "patch_x[1]": rng.uniform(0.1, 0.4) * a, "patch_x[2]": rng.uniform(0.6, 0.9) * a,
        "patch_y[1]": rng.uniform(0.3, 0.7) * b, "patch_y[2]": rng.uniform(0.3, 0.7) * b,
        "patch_a": rng.uniform(0.015, 0.05), "patch_b": rng.uniform(0.015, 0.05),
        "patch_h": rng.uniform(1e-4, 5e-4), "E_p": rng.uniform(40e9, 80e9),
        "rho_p": rng.uniform(7000.0, 8000.0), "nu_p": rng.uniform(0.25, 0.35),
        "d31": -rng.uniform(100e-12, 300e-12), "eps33": rng.uniform(1e-8, 3e-8),
        "pulse_F": rng.uniform(-300.0, 300.0), "pulse_t0": rng.uniform(0.0, 0.01),
        "pulse_T": rng.uniform(0.005, 0.02), "load_x": rng.uniform(0.2, 0.8) * a,
        "load_y": rng.uniform(0.2, 0.8) * b, "probe_x": rng.uniform(0.1, 0.9) * a,
        "probe_y": rng.uniform(0.1, 0.9) * b,
        "q0[1]": rng.uniform(-1.0, 1.0) * 1e-3, "qd0[2]": rng.uniform(-0.1, 0.1),
        "max_phase_step": rng.uniform(0.05, 0.3),
    }


def group_of(column: str) -> str:
    """The quantity a result column is (modal amplitudes of every mode share one scale)."""
    name = column.split(".", 1)[1].split("[")[0]
    return {"q_hat": "q", "w_probe": "q", "qd_hat": "qd"}.get(name, name)


def assert_runs_equal(python: dict[str, np.ndarray], standalone: dict[str, np.ndarray],
                      rtol: float = RTOL) -> None:
    scales: dict[str, float] = {}
    for column, values in python.items():
        scales[group_of(column)] = max(scales.get(group_of(column), 0.0),
                                       float(np.abs(values).max()))
    for column, values in python.items():
        scale = scales[group_of(column)] or 1.0
        worst = float(np.abs(standalone[column] - values).max()) / scale
        assert worst <= rtol, f"{column}: largest difference {worst:.3g} of its range"


def assert_declares_the_fmi2_variables(md3: Any, md2: Any) -> None:
    """The FMI 3.0 description has the FMI 2.0 one's variables (a per-mode or per-patch one
    as an element of its array, named by its first element's value reference) with their
    causality, variability, unit, bounds and start."""
    by_name = {v.name: v for v in md3.modelVariables}
    references = {v.name: v.valueReference for v in md2.modelVariables}
    for v in md2.modelVariables:
        base, _, index = v.name.partition("[")
        w = by_name[base if index else v.name]
        element = int(index.rstrip("]")) - 1 if index else 0
        assert (w.causality, w.variability, w.unit, w.min, w.max) == \
            (v.causality, v.variability, v.unit, v.min, v.max), v.name
        assert w.valueReference == references[f"{base}[1]" if index else v.name], v.name
        assert (str(w.start).split()[element] if w.start is not None else None) == \
            (str(v.start) if v.start is not None else None), v.name


class Fmi3Instance:
    """An FMI 3.0 FMU through fmpy's FMU3Slave, by variable name, with its log. Arrays (the
    per-mode and per-patch variables) are read and written whole, as FMI 3.0 wants; their
    elements are named as the FMI 2.0 FMUs name their scalars, ``base[k]``."""

    SETTERS = {"Float64": "setFloat64", "Int32": "setInt32", "Enumeration": "setInt64",
               "Boolean": "setBoolean"}
    GETTERS = {"Float64": "getFloat64", "Int32": "getInt32", "Enumeration": "getInt64",
               "Boolean": "getBoolean"}

    def __init__(self, path: Path, folder: Path) -> None:
        self.md = read_model_description(str(path))
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.log: list[str] = []
        self.slave = FMU3Slave(guid=self.md.guid, unzipDirectory=extract(str(path), str(folder)),
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=path.stem)
        self.slave.instantiate(logMessage=self._log)
        outputs = [v for v in self.md.modelVariables if v.causality == "output"]
        self.outputs = [v.valueReference for v in outputs]
        self.output_names = [name for v in outputs for name in self.element_names(v)]

    @staticmethod
    def size(variable: Any) -> int:
        return int(np.prod(variable.shape)) if variable.shape else 1

    @classmethod
    def element_names(cls, variable: Any) -> list[str]:
        """An array's elements as base[k], a scalar's own name."""
        if not variable.shape:
            return [variable.name]
        return [f"{variable.name}[{k + 1}]" for k in range(cls.size(variable))]

    def _log(self, env, status, category, message) -> None:  # type: ignore[no-untyped-def]
        self.log.append(message.decode())

    def _variable_of(self, name: str) -> tuple[Any, int | None]:
        """The variable an element name belongs to, and the element's index (None: a scalar)."""
        if name in self.variables:
            return self.variables[name], None
        base, _, index = name.partition("[")
        return self.variables[base], int(index.rstrip("]")) - 1

    def get(self, variable: Any) -> list:
        getter = getattr(self.slave, self.GETTERS[variable.type])
        return getter([variable.valueReference], self.size(variable))

    def set(self, values: dict) -> None:
        """Set variables and array elements by name (an element: its array set whole)."""
        whole: dict[str, tuple[Any, list]] = {}
        for name, value in values.items():
            variable, index = self._variable_of(name)
            if index is None:
                whole[variable.name] = (variable, [value])
                continue
            current = whole.get(variable.name, (variable, self.get(variable)))[1]
            current[index] = value
            whole[variable.name] = (variable, current)
        for variable, array in whole.values():
            setter = getattr(self.slave, self.SETTERS[variable.type])
            setter([variable.valueReference], array)

    def initialize(self, parameters: dict | None = None) -> None:
        self.slave.enterInitializationMode(startTime=0.0)
        self.set(parameters or {})
        self.slave.exitInitializationMode()

    def read(self) -> np.ndarray:
        """Every output element, in the order of ``output_names``."""
        return np.array(self.slave.getFloat64(self.outputs, len(self.output_names)))

    def free(self) -> None:
        self.slave.freeInstance()
        self.slave.freeLibrary()
