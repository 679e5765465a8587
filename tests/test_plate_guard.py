"""The pure plate refuses a diverging or absurd step, saying when, on both integrator paths.

A destabilising gain or an absurd amplitude makes the cubic stiffening shrink the RK4
substeps; the runs that could hang run in a subprocess with a timeout, so a hang fails the test
instead of blocking the suite.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from cosim.master import CoSimulation, CoSimulationError
from fmu_plate import PlateModel, PlateParams, PlateStepError
from fmu_plate.model import (
    BLOW_UP_W_OVER_H,
    MAX_SUBSTEPS,
    AmplitudeBlowUp,
    StateNotFinite,
    StepTooCostly,
)

PATHS = ["native", "numpy"]
UNSTABLE = 1e5  # N s/m: DVF far beyond its stable range at a 0.1 ms step

RUNNER = """
import json, sys
from fmu_plate import PlateModel, PlateParams, PlateStepError
what, path = sys.argv[1:3]
try:
    if what == "closed-loop":
        from fmu_controller.closed_loop import run_closed_loop
        from fmu_controller.laws import make_controller
        params = PlateParams(nonlinear=True)
        run_closed_loop(PlateModel(params, native=path == "native"),
                        make_controller("dvf", params, G_v=float(sys.argv[3])), 0.5, 1e-4)
    else:
        from cosim.reference import run_reference
        run_reference("dvf", [f"G_v={sys.argv[3]}", "nonlinear=true"], 0.5, 1e-4)
except PlateStepError as exc:
    print(json.dumps({"type": type(exc).__name__, "message": str(exc), "time": exc.time}))
else:
    print(json.dumps({"type": None}))
"""


def run_isolated(what: str, path: str, gain: float) -> dict:
    env = {**os.environ, "SMARTPLATE_KERNEL": path}
    result = subprocess.run([sys.executable, "-c", RUNNER, what, path, repr(gain)],
                            capture_output=True, text=True, timeout=120, env=env,
                            cwd=Path(__file__).parent.parent)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("path", PATHS)
def test_a_destabilising_gain_raises_quickly_saying_when(path: str) -> None:
    outcome = run_isolated("closed-loop", path, UNSTABLE)
    assert outcome["type"] in ("AmplitudeBlowUp", "StepTooCostly")
    assert 0.0 < outcome["time"] < 0.5
    assert outcome["message"].startswith(f"at t = {outcome['time']:g} s: ")


@pytest.mark.parametrize("path", PATHS)
def test_the_monolithic_reference_reports_the_plate_error(path: str) -> None:
    outcome = run_isolated("reference", path, UNSTABLE)
    assert outcome["type"] in ("AmplitudeBlowUp", "StepTooCostly")
    assert "blow-up" in outcome["message"] or "RK4 substeps" in outcome["message"]
    # and a stable gain runs through
    assert run_isolated("reference", path, 300.0) == {"type": None}


def test_the_reference_and_the_fmus_stop_at_the_same_step(fmu_dir: Path) -> None:
    """The plate FMU discards the step the pure plate refuses (the same bound)."""
    from cosim.reference import run_reference

    settings = [f"G_v={UNSTABLE!r}", "nonlinear=true"]
    with pytest.raises(PlateStepError) as pure:
        run_reference("dvf", settings, 0.05, 1e-4)
    sim = CoSimulation(fmu_dir / "Plate.fmu", fmu_dir / "ControllerDVF.fmu", settings,
                       leave_unconnected=["f_ext"])
    with pytest.raises(CoSimulationError) as fmu:
        sim.run(0.05, 1e-4)
    assert pure.value.time is not None
    assert f"failed at t = {pure.value.time:g}" in str(fmu.value)


def models() -> dict[str, PlateModel]:
    params = PlateParams(nonlinear=True)
    return {"native": PlateModel(params), "numpy": PlateModel(params, native=False)}


def refusal(model: PlateModel, x: np.ndarray, t: float, dt: float, v_act: np.ndarray | None,
            f_ext: float, kind: type[PlateStepError]) -> str:
    with np.errstate(all="ignore"), pytest.raises(kind) as err:
        model.step(x, t, dt, v_act, f_ext)
    assert err.value.time == t
    assert str(err.value).startswith(f"at t = {t:g} s: ")
    return str(err.value)


def test_an_absurd_amplitude_is_refused_by_both_paths_alike() -> None:
    both = models()
    h = PlateParams().h
    assert both["native"].native and not both["numpy"].native
    # 333 plate thicknesses: a few hundred substeps, then refused as a blow-up
    x = np.array([1.0, 0.0, 0.0, 0.0])
    texts = {k: refusal(m, x, 0.25, 1e-4, None, 0.0, AmplitudeBlowUp) for k, m in both.items()}
    assert texts["native"] == texts["numpy"]
    assert f"beyond {BLOW_UP_W_OVER_H:g} plate thicknesses" in texts["native"]
    assert "the step to t = 0.2501 s" in texts["native"]
    # 33 000 thicknesses: more substeps than allowed, and the message says why
    x = np.array([100.0, 0.0, 0.0, 0.0])
    texts = {k: refusal(m, x, 0.5, 1e-4, None, 0.0, StepTooCostly) for k, m in both.items()}
    assert texts["native"] == texts["numpy"]
    assert f"more than the {MAX_SUBSTEPS} allowed" in texts["native"]
    assert f"{100.0 / h:.3g} plate thicknesses: a diverging loop?" in texts["native"]
    # a plate state just inside the bound steps normally
    inside = np.array([0.9 * BLOW_UP_W_OVER_H * h, 0.0, 0.0, 0.0])
    for model in both.values():
        assert np.all(np.isfinite(model.step(inside, 0.0, 1e-4)))


def test_a_non_finite_state_or_input_is_refused_naming_the_input() -> None:
    for model in models().values():
        start = np.array([np.nan, 0.0, 0.0, 0.0])
        assert "the plate state is not finite" in refusal(model, start, 0.1, 1e-4, None, 0.0,
                                                          StateNotFinite)
        zero = np.zeros(4)
        text = refusal(model, zero, 0.1, 1e-4, None, float("nan"), StateNotFinite)
        assert "became not finite in the step to t = 0.1001 s" in text
        assert "the input f_ext is not finite" in text
        text = refusal(model, zero, 0.1, 1e-4, np.array([np.inf, 0.0]), 0.0, StateNotFinite)
        assert "the input v_act is not finite" in text


def test_the_refusals_are_floating_point_errors_and_keep_the_state() -> None:
    """Callers that catch FloatingPointError keep working; the state passed in is unchanged."""
    assert issubclass(PlateStepError, FloatingPointError)
    for model in models().values():
        x = np.array([1.0, 0.0, 0.0, 0.0])
        with pytest.raises(FloatingPointError):
            model.step(x, 0.0, 1e-4)
        assert x.tolist() == [1.0, 0.0, 0.0, 0.0]
