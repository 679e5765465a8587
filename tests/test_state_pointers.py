"""Saved FMU states are found by their address in their instance's list, never read first. A
host that passes a state where the address of a state is due (fmusim 0.0.39 does so when it
saves the final state to a file), frees a state twice or restores a freed one gets fmi2Error or
fmi3Error with a message, and the instance and its other states carry on. States still alive
at fmi2FreeInstance / fmi3FreeInstance go with the instance. Each case runs in a subprocess:
a crash there fails the test instead of the run."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from cosim.build import FMI3_FOLDER

# One xdist worker runs the standalone tests (--dist loadgroup): it builds the FMUs once.
pytestmark = pytest.mark.xdist_group("standalone")

ERROR = 3
STATES = 3
LEAK_CYCLES, LEAK_STATES, LEAK_LIMIT = 300, 20, 1024 * 1024


def misuse_fmi2(path: str) -> None:
    """The Python front and the standalone FMI 2.0 face, through the raw C functions."""
    from ctypes import POINTER, byref, cast, create_string_buffer

    from fmpy.fmi2 import fmi2FMUstate

    from cosim.fmi import FmuError, FmuInstance

    with FmuInstance(path) as fmu:
        free = fmu.c_function("fmi2FreeFMUstate")

        def refused(status: int) -> str:
            assert status == ERROR, status
            return fmu.call_failed("fmi2FreeFMUstate", status).messages[-1].message

        fmu.initialize()
        fmu.do_step(0.0, 1e-4)
        states = [fmu.get_state() for _ in range(STATES)]
        for state in states:  # the state itself where its address is due
            fmu.begin_call()
            message = refused(free(fmu.component, cast(state, POINTER(fmi2FMUstate))))
            assert "given a state where the address of a state" in message, message
        for state in states:  # every one still whole
            fmu.set_state(state)
            assert fmu.serialize_state(state)
        fmu.do_step(1e-4, 1e-4)

        stale = fmi2FMUstate(states[0].value)
        fmu.free_state(states[0])
        fmu.begin_call()
        message = refused(free(fmu.component, byref(stale)))  # freed twice
        assert "not a state of this instance" in message, message
        stray = create_string_buffer(64)
        for pointer in (stale, fmi2FMUstate(cast(stray, fmi2FMUstate).value)):
            try:
                fmu.set_state(pointer)
            except FmuError as exc:
                assert exc.status == ERROR and "not a state of this instance" in str(exc)
            else:
                raise AssertionError("a freed or stray state was restored")
        fmu.set_state(states[1])  # the others are unaffected
        fmu.do_step(1e-4, 1e-4)
        with FmuInstance(path) as other:  # another live instance's state: its own only
            other.initialize()
            theirs = other.get_state()
            for use in (fmu.set_state, fmu.serialize_state, fmu.free_state):
                try:
                    use(theirs)
                except FmuError as exc:
                    assert exc.status == ERROR and "not a state of this instance" in str(exc)
                else:
                    raise AssertionError(f"{use.__name__} took another instance's state")
            other.set_state(theirs)
    # (states[1:] were alive at fmi2FreeInstance)


def misuse_fmi3(path: str) -> None:
    """The standalone FMI 3.0 face."""
    import tempfile
    from ctypes import POINTER, byref, c_void_p, cast

    from fmpy.fmi1 import FMICallException

    from helpers.standalone import Fmi3Instance

    with tempfile.TemporaryDirectory() as folder:
        fmu = Fmi3Instance(Path(path), Path(folder))
        free = fmu.slave.dll.fmi3FreeFMUState
        fmu.initialize()
        fmu.slave.doStep(0.0, 1e-4)
        states = [fmu.slave.getFMUState() for _ in range(STATES)]
        for state in states:  # the state itself where its address is due
            assert free(fmu.slave.component, cast(state, POINTER(c_void_p))) == ERROR
            assert "given a state where the address of a state" in fmu.log[-1], fmu.log[-1]
        for state in states:
            fmu.slave.setFMUState(state)
            assert fmu.slave.serializeFMUState(state)
        stale = c_void_p(states[0].value)
        fmu.slave.freeFMUState(states[0])
        assert free(fmu.slave.component, byref(stale)) == ERROR  # freed twice
        assert "not a state of this instance" in fmu.log[-1], fmu.log[-1]
        try:
            fmu.slave.setFMUState(stale)
        except FMICallException as exc:
            assert exc.status == ERROR and "not a state of this instance" in fmu.log[-1]
        else:
            raise AssertionError("a freed state was restored")
        fmu.slave.setFMUState(states[1])
        fmu.slave.doStep(1e-4, 1e-4)
        fmu.free()  # (states[1:] alive)


def leak_of_states_left_to_free_instance(path: str) -> int:
    """Bytes of resident memory gained by instances freed with LEAK_STATES states alive (one
    loaded library, the raw C functions: nothing on the Python side grows)."""
    from ctypes import byref

    from fmpy.fmi2 import fmi2FMUstate

    from helpers.raw_fmi2 import RawFmi2, resident_bytes

    raw = RawFmi2(path)
    state = fmi2FMUstate()

    def cycle(n: int) -> None:
        for _ in range(n):
            component = raw.instantiate()
            for _ in range(LEAK_STATES):
                state.value = None  # (a new state each time)
                raw.slave.fmi2GetFMUstate(component, byref(state))
            raw.slave.fmi2FreeInstance(component)

    cycle(30)  # warm-up: allocator pools
    before = resident_bytes()
    cycle(LEAK_CYCLES)
    return resident_bytes() - before


def in_subprocess(*arguments: str) -> str:
    result = subprocess.run([sys.executable, __file__, *arguments], capture_output=True,
                            text=True, timeout=600, check=False)
    assert result.returncode == 0, (result.returncode, result.stderr[-3000:])
    return result.stdout


@pytest.mark.parametrize("kind", ["python", "standalone"])
def test_fmi2_states_misused_by_the_host_are_refused_not_read(
        plate_fmu: Path, standalone_plate: Path, kind: str) -> None:
    fmu = plate_fmu if kind == "python" else standalone_plate
    assert in_subprocess("fmi2", str(fmu)).strip().endswith("passed")


def test_fmi3_states_misused_by_the_host_are_refused_not_read(standalone_dir: Path) -> None:
    fmu = standalone_dir.parent / FMI3_FOLDER / "Plate.fmu"
    assert in_subprocess("fmi3", str(fmu)).strip().endswith("passed")


@pytest.mark.parametrize("kind", ["python", "standalone"])
def test_states_left_alive_are_freed_with_their_instance(
        plate_fmu: Path, standalone_plate: Path, kind: str) -> None:
    fmu = plate_fmu if kind == "python" else standalone_plate
    growth = int(in_subprocess("leak", str(fmu)).split()[-1])
    assert growth < LEAK_LIMIT, (f"{LEAK_CYCLES} instances with {LEAK_STATES} states each "
                                 f"grew the resident memory by {growth / 1024:.0f} KiB")


if __name__ == "__main__":
    kind, fmu_path = sys.argv[1:3]
    if kind == "leak":
        print(leak_of_states_left_to_free_instance(fmu_path))
    else:
        (misuse_fmi2 if kind == "fmi2" else misuse_fmi3)(fmu_path)
        print("passed")
