"""fmi2SetReal is all or nothing, a doStep from another communication point is an error, and
the fmi2Get*Status functions answer as FMI 2.0 section 4.2.3 defines them."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from fmpy.fmi1 import FMICallException

from cosim.fmi import FmuError, FmuInstance

DO_STEP_STATUS, PENDING_STATUS, LAST_SUCCESSFUL_TIME, TERMINATED = 0, 1, 2, 3


def test_set_real_applies_all_values_or_none(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        inst.initialize()
        with pytest.raises(FmuError) as err:
            inst.set_reals([inst.vr("v_act[1]"), inst.vr("v_act[2]")], [math.nan, 5.0])
        assert "v_act[1]" in str(err.value) and "nor any other value" in str(err.value)
        assert inst.get("v_act[1]", "v_act[2]") == [0.0, 0.0]
        # Parameters too: a tunable one is not applied when another value of the call is bad.
        with pytest.raises(FmuError):
            inst.set_reals([inst.vr("pulse_F"), inst.vr("zeta[1]")], [20.0, 2.0])
        assert inst.get("pulse_F", "zeta[1]") == [10.0, 0.005]
        inst.set_reals([inst.vr("pulse_F"), inst.vr("zeta[1]")], [20.0, 0.01])
        assert inst.get("pulse_F", "zeta[1]") == [20.0, 0.01]


@pytest.mark.parametrize("t", [-1e-3, 0.0, 2e-3, 1.5e-3])
def test_a_step_from_another_communication_point_is_an_error(plate_fmu: Path, t: float) -> None:
    with FmuInstance(plate_fmu) as inst:
        inst.initialize()
        inst.do_step(0.0, 1e-3)
        before = inst.get("q[1]", "qd[1]")
        with pytest.raises(FmuError) as err:
            inst.do_step(t, 1e-3)
        assert err.value.status == 3 and "differs from this FMU's time" in str(err.value)
        assert inst.get("q[1]", "qd[1]") == before, "nothing was done"
        inst.do_step(1e-3 * (1 + 1e-12), 1e-3)  # rounding of k * h is not a different point
        assert inst.slave.getRealStatus(LAST_SUCCESSFUL_TIME) == pytest.approx(2e-3)


def test_status_functions_follow_the_standard(plate_fmu: Path) -> None:
    with FmuInstance(plate_fmu) as inst:
        inst.initialize(start_time=0.25)
        assert inst.slave.getRealStatus(LAST_SUCCESSFUL_TIME) == 0.25
        inst.do_step(0.25, 1e-3)
        assert inst.slave.getRealStatus(LAST_SUCCESSFUL_TIME) == pytest.approx(0.251)
        assert not inst.slave.getBooleanStatus(TERMINATED)
        for call, kind in [(inst.slave.getStatus, DO_STEP_STATUS),
                           (inst.slave.getStatus, PENDING_STATUS),
                           (inst.slave.getIntegerStatus, DO_STEP_STATUS),
                           (inst.slave.getStringStatus, PENDING_STATUS)]:
            with pytest.raises(FMICallException) as err:  # nothing pending: fmi2Discard
                call(kind)
            assert err.value.status == 2
        inst.do_step(0.251, 1e-3)  # the instance carries on


def test_set_integer_applies_all_values_or_none(fmu_dir: Path) -> None:
    """As fmi2SetReal: a call with one bad value applies none of its values."""
    with FmuInstance(fmu_dir / "ControllerVVEC.fmu") as inst:
        inst.enter_initialization(0.0, None)
        before = inst.get("fat_n", "drift")
        with pytest.raises(FmuError) as err:
            inst.set_values({"fat_n": before[0] + 1, "drift": 7})  # one fmi2SetInteger call
        assert err.value.status == 3 and "drift" in str(err.value)
        assert inst.get("fat_n", "drift") == before
        inst.set_values({"fat_n": before[0] + 1, "drift": 1})
        assert inst.get("fat_n", "drift") == [before[0] + 1, 1]
