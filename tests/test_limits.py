"""No hangs and no silently absurd results: physical parameter ranges at set time, a cap on
one step's work (fmi2Discard saying what to change), outputs checked after initialization."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pytest

from cosim.fmi import FmuError, FmuInstance
from fmu_runtime.slave import INITIALIZATION, GlueSlave, VarSpec


@pytest.mark.parametrize(("name", "value", "allowed"), [
    ("max_phase_step", 1e-300, "[0.001, 1] rad"),
    ("E", 1e300, "[1e+06, 1e+13] Pa"),
    ("rho", 1e-300, "[1, 100000] kg/m3"),
    ("patch_h", 1e300, "[1e-06, 10] m"),
    ("d31", 1e300, "[-1e-08, 1e-08] m/V"),
    ("a", 1e300, "[0.0001, 100] m"),
    ("patch_a", 1e300, "[0.0001, 100] m"),
])
def test_absurd_values_are_refused_at_set_time_naming_the_parameter(
        plate_fmu: Path, name: str, value: float, allowed: str) -> None:
    with FmuInstance(plate_fmu) as inst:
        before = inst.variables[name].start
        with pytest.raises(FmuError) as err:
            inst.set_values({name: value})
        assert err.value.status == 3
        assert f"parameter '{name}' must be in {allowed}" in str(err.value)
        inst.initialize()
        assert inst.get(name) == [float(before)], "the value was not applied"


def test_an_initial_amplitude_beyond_the_theory_is_refused_at_initialization(
        plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        with pytest.raises(FmuError) as err:
            inst.initialize(parameters={"q0[1]": 1.0})  # 333 plate thicknesses
        assert err.value.function == "fmi2ExitInitializationMode"
        assert "parameter 'q0'" in str(err.value) and "0.03 m" in str(err.value)


def test_a_step_beyond_the_work_cap_is_discarded_saying_what_to_change(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        inst.initialize(parameters={"pulse_F": 0.0, "q0[1]": 1e-4})
        before = inst.get("q[1]", "qd[1]")
        with pytest.raises(FmuError) as err:
            inst.do_step(0.0, 5.0)  # ~10^5 substeps at the default max_phase_step
        assert err.value.discard
        text = str(err.value)
        assert "RK4 substeps" in text and "communication step of at most" in text
        assert "max_phase_step" in text
        assert inst.get("q[1]", "qd[1]") == before, "the state is kept"


@pytest.mark.parametrize("identifier", ["ControllerPPF", "ControllerVVEC", "ControllerDOB"])
def test_a_controller_step_longer_than_a_second_is_discarded_in_one_line(
        fmu_dir: Path, identifier: str) -> None:
    """A sampled-data law's step of 1e300 s used to give NaN estimates with status OK (PPF)
    or a traceback: now a one-line fmi2Discard naming the limit, the outputs unchanged."""
    names = ("v_act[1]", "q_hat[1]", "qd_hat[1]")
    for step in (1e300, 2.0):
        with FmuInstance(fmu_dir / f"{identifier}.fmu") as inst:
            inst.initialize()
            inst.set_reals([inst.vr("v_sens[1]")], [0.3])
            before = inst.get(*names)
            with pytest.raises(FmuError) as err:
                inst.do_step(0.0, step)
            assert err.value.discard
            text = str(err.value)
            assert "longer than this FMU's limit of 1 s" in text and "Traceback" not in text
            assert inst.get(*names) == before
    with FmuInstance(fmu_dir / f"{identifier}.fmu") as inst:  # a second is still a step
        inst.initialize()
        inst.set_reals([inst.vr("v_sens[1]")], [0.3])
        inst.do_step(0.0, 1.0)
        assert all(math.isfinite(x) for x in inst.get(*names))


class NonFiniteOutput(GlueSlave):
    """A slave whose output is not finite when its gain is large."""

    def declare(self) -> list[VarSpec]:
        return [VarSpec("gain", "Real", "parameter", "fixed", 1.0, "gain"),
                VarSpec("y", "Real", "output", "continuous", 0.0, "gain * 1e308")]

    def build(self) -> None:
        self.values["y"] = self.values["gain"] * 1e308  # inf for gain >= 2

    def step(self, t: float, h: float) -> str | None:
        return None


def test_non_finite_outputs_after_initialization_name_the_parameters_set() -> None:
    slave: Any = NonFiniteOutput(instance_name="outputs", resources=None)
    slave.setup_experiment(0.0, None, None)
    slave.enter_initialization_mode()
    slave.set_real([0], [10.0])
    slave.exit_initialization_mode()
    messages = [m.msg for m in slave.log_queue]
    assert slave.phase == INITIALIZATION, "initialization did not end"
    assert any("outputs y are not finite" in m and "gain = 10.0" in m for m in messages)
    slave.set_real([0], [1.5])
    slave.exit_initialization_mode()
    assert slave.values["y"] == 1.5e308
