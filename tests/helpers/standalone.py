"""What the standalone FMUs' tests share: reading an FMU's outputs, comparing two runs, and
randomised plates inside every rule."""

from __future__ import annotations

from pathlib import Path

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


class Fmi3Instance:
    """An FMI 3.0 FMU through fmpy's FMU3Slave, by variable name, with its log."""

    def __init__(self, path: Path, folder: Path) -> None:
        self.md = read_model_description(str(path))
        self.variables = {v.name: v for v in self.md.modelVariables}
        self.log: list[str] = []
        self.slave = FMU3Slave(guid=self.md.guid, unzipDirectory=extract(str(path), str(folder)),
                               modelIdentifier=self.md.coSimulation.modelIdentifier,
                               instanceName=path.stem)
        self.slave.instantiate(logMessage=self._log)
        self.outputs = [v.valueReference for v in self.md.modelVariables
                        if v.causality == "output"]

    def _log(self, env, status, category, message) -> None:  # type: ignore[no-untyped-def]
        self.log.append(message.decode())

    def set(self, values: dict) -> None:
        for name, value in values.items():
            v = self.variables[name]
            method = {"Float64": self.slave.setFloat64, "Int32": self.slave.setInt32,
                      "Enumeration": self.slave.setInt64, "Boolean": self.slave.setBoolean}
            method[v.type]([v.valueReference], [value])

    def initialize(self, parameters: dict | None = None) -> None:
        self.slave.enterInitializationMode(startTime=0.0)
        self.set(parameters or {})
        self.slave.exitInitializationMode()

    def read(self) -> np.ndarray:
        return np.array(self.slave.getFloat64(self.outputs))

    def free(self) -> None:
        self.slave.freeInstance()
        self.slave.freeLibrary()
