"""The FMI 2.0 state machine: the native front and the Python slave agree call by call.

Every FMI function is called from every reachable state, once through a built FMU in fmpy (the
native front, in a subprocess so that a crash fails the test, not the suite) and once on the
slave class in-process (what pythonfmu's own binary runs on Windows, without the front). A call
counts as refused when it logs "<function> is not allowed in state '<state>'": the front's
message, or the Python slave's, which adds "(Python slave check)" and must never be reached
through the front. Both must refuse exactly what the table of FMI 2.0 section 4.2.4
(transcribed below) refuses.

The Plate reaches every state but 'error' (no input makes its step fail); a small test FMU
whose step fails on request covers 'error' as well.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from collections.abc import Callable
from ctypes import byref, c_size_t
from pathlib import Path
from typing import Any

import pytest

FRONT_REFUSED = re.compile(r"fmi2\w+ is not allowed in state '[^']*'")
PYTHON_REFUSED = re.compile(r"fmi2\w+ is not allowed in state '[^']*' \(Python slave check\)")

STATES = ["instantiated", "initialization mode", "step complete",
          "step failed (after fmi2Discard)", "terminated", "error"]
INST, INIT, DONE, FAILED, TERM, ERR = STATES
EVERY = set(STATES)
GET = {INIT, DONE, FAILED, TERM, ERR}
SET = {INST, INIT, DONE}

# FMI 2.0, section 4.2.4 (Co-Simulation calling sequence), restricted to the states this FMU
# can be in (doStep is synchronous: no stepInProgress or stepCanceled).
STANDARD: dict[str, set[str]] = {
    "fmi2SetDebugLogging": EVERY,
    "fmi2SetupExperiment": {INST},
    "fmi2EnterInitializationMode": {INST},
    "fmi2ExitInitializationMode": {INIT},
    "fmi2Terminate": {DONE, FAILED},
    "fmi2Reset": EVERY,
    "fmi2GetReal": GET, "fmi2GetInteger": GET, "fmi2GetBoolean": GET, "fmi2GetString": GET,
    "fmi2SetReal": SET, "fmi2SetInteger": SET, "fmi2SetBoolean": SET, "fmi2SetString": SET,
    "fmi2GetFMUstate": EVERY, "fmi2SetFMUstate": EVERY, "fmi2FreeFMUstate": EVERY,
    "fmi2SerializedFMUstateSize": EVERY, "fmi2SerializeFMUstate": EVERY,
    "fmi2DeSerializeFMUstate": EVERY,
    "fmi2GetDirectionalDerivative": GET,
    "fmi2SetRealInputDerivatives": SET,
    "fmi2GetRealOutputDerivatives": {DONE, FAILED, TERM, ERR},
    "fmi2DoStep": {DONE},
    "fmi2CancelStep": set(),  # stepInProgress only
    "fmi2GetStatus": {DONE, FAILED, TERM}, "fmi2GetRealStatus": {DONE, FAILED, TERM},
    "fmi2GetIntegerStatus": {DONE, FAILED, TERM}, "fmi2GetBooleanStatus": {DONE, FAILED, TERM},
    "fmi2GetStringStatus": {DONE, FAILED, TERM},
}

# A test FMU whose step discards (u > 0) or fails with an exception (u < 0).
FAULTY_SCRIPT = '''"""Test FMU: a step that discards or fails on request."""
from fmu_runtime.slave import GlueSlave, VarSpec, guard_module_dict

guard_module_dict(globals())


def faulty_variables():
    return [VarSpec("u", "Real", "input", "continuous", 0.0, "> 0 discards, < 0 fails"),
            VarSpec("y", "Real", "output", "continuous", 0.0, "time", "s"),
            VarSpec("k", "Real", "parameter", "fixed", 1.0, "a parameter"),
            VarSpec("n", "Integer", "parameter", "fixed", 1, "an integer parameter"),
            VarSpec("flag", "Boolean", "parameter", "fixed", False, "a Boolean parameter")]


class Faulty(GlueSlave):
    description = "a step that discards or fails on request"

    def declare(self):
        return faulty_variables()

    def build(self):
        pass

    def step(self, t, h):
        if self.values["u"] < 0:
            raise RuntimeError("failing on request")
        if self.values["u"] > 0:
            return "discarding on request"
        self.values["y"] = t + h
        return None
'''

# Per FMU: variables used for each call and the settings that lead to a discard or a failure.
CASES: dict[str, dict[str, Any]] = {
    "Plate": {"real_in": "f_ext", "real_out": "q[1]", "integer": "inplane",
              "boolean": "nonlinear", "discard": {"pulse_F": 1e9}, "fail": None,
              "discard_step": 1e-2},
    "Faulty": {"real_in": "u", "real_out": "y", "integer": "n", "boolean": "flag",
               "discard": {"u": 1.0}, "fail": {"u": -1.0}, "discard_step": 1e-3},
}


def drive_steps(case: dict[str, Any], state: str) -> list[tuple[str, Any]]:
    """The calls that take a new instance to ``state``: (function, argument)."""
    setup = [("setup", None), ("enter", None)]
    done = [*setup, ("exit", None)]
    return {
        INST: [],
        INIT: setup,
        DONE: done,
        FAILED: [*setup, ("set", case["discard"]), ("exit", None),
                 ("step", case["discard_step"])],
        TERM: [*done, ("step", 1e-3), ("terminate", None)],
        ERR: [*done, ("set", case["fail"]), ("step", 1e-3)],
    }[state]


def reachable(case: dict[str, Any]) -> list[str]:
    return [s for s in STATES if s != ERR or case["fail"] is not None]


# ---- through the native front (run in a subprocess) -----------------------------------------
def front_table(fmu: str, model: str) -> dict[str, dict[str, bool]]:
    """{state: {function: refused}} through fmpy and the FMU's native front."""
    from cosim.fmi import FmuInstance

    case = CASES[model]
    table: dict[str, dict[str, bool]] = {}
    for state in reachable(case):
        table[state] = {}
        for function in STANDARD:
            inst = FmuInstance(fmu, f"{model}_{len(table)}_{function}")
            try:
                t = 0.0
                for action, arg in drive_steps(case, state):
                    if action == "setup":
                        inst.slave.setupExperiment(startTime=0.0)
                    elif action == "enter":
                        inst.slave.enterInitializationMode()
                    elif action == "exit":
                        inst.slave.exitInitializationMode()
                    elif action == "set":
                        inst.set_values(arg)
                    elif action == "step":
                        try:
                            inst.slave.doStep(t, arg)
                            t += arg
                        except Exception:
                            pass  # the discard or failure that leads to the state
                    elif action == "terminate":
                        inst.slave.terminate()
                inst.begin_call()
                try:
                    front_call(inst, case, function, t)
                except Exception:
                    pass
                messages = [m.message for m in inst.log[inst._mark:]]
                assert not any(PYTHON_REFUSED.fullmatch(m) for m in messages), messages
                table[state][function] = any(FRONT_REFUSED.fullmatch(m) for m in messages)
            finally:
                inst.free()
    return table


def front_call(inst: Any, case: dict[str, Any], function: str, t: float) -> None:
    s = inst.slave
    real_in, real_out = inst.vr(case["real_in"]), inst.vr(case["real_out"])
    integer, boolean = inst.vr(case["integer"]), inst.vr(case["boolean"])
    calls: dict[str, Callable[[], Any]] = {
        "fmi2SetDebugLogging": lambda: s.setDebugLogging(False, []),
        "fmi2SetupExperiment": lambda: s.setupExperiment(startTime=0.0),
        "fmi2EnterInitializationMode": s.enterInitializationMode,
        "fmi2ExitInitializationMode": s.exitInitializationMode,
        "fmi2Terminate": s.terminate,
        "fmi2Reset": s.reset,
        "fmi2GetReal": lambda: s.getReal([real_out]),
        "fmi2GetInteger": lambda: s.getInteger([integer]),
        "fmi2GetBoolean": lambda: s.getBoolean([boolean]),
        "fmi2GetString": lambda: s.getString([real_out]),
        "fmi2SetReal": lambda: s.setReal([real_in], [0.0]),
        "fmi2SetInteger": lambda: s.setInteger([integer], [1]),  # the start value
        "fmi2SetBoolean": lambda: s.setBoolean([boolean], [False]),
        "fmi2SetString": lambda: s.setString([real_out], [""]),
        "fmi2DoStep": lambda: s.doStep(t, 1e-3),
        "fmi2CancelStep": s.cancelStep,
        "fmi2GetDirectionalDerivative": lambda: s.getDirectionalDerivative([real_out],
                                                                            [real_in], [1.0]),
        "fmi2SetRealInputDerivatives": lambda: s.setRealInputDerivatives([real_in], [1], [0.0]),
        "fmi2GetRealOutputDerivatives": lambda: s.getRealOutputDerivatives([real_out], [1]),
        "fmi2GetStatus": lambda: s.getStatus(0),
        "fmi2GetRealStatus": lambda: s.getRealStatus(2),
        "fmi2GetIntegerStatus": lambda: s.getIntegerStatus(0),
        "fmi2GetBooleanStatus": lambda: s.getBooleanStatus(3),
        "fmi2GetStringStatus": lambda: s.getStringStatus(1),
    }
    if function in calls:
        calls[function]()
        return
    # The FMU-state functions act on a state taken just before, in the same state.
    state = s.getFMUstate()
    inst.begin_call()
    if function == "fmi2GetFMUstate":
        s.getFMUstate()
    elif function == "fmi2SetFMUstate":
        s.setFMUstate(state)
    elif function == "fmi2FreeFMUstate":
        s.freeFMUstate(state)
    elif function == "fmi2SerializedFMUstateSize":
        size = c_size_t()
        s.fmi2SerializedFMUstateSize(s.component, state, byref(size))
    elif function == "fmi2SerializeFMUstate":
        s.serializeFMUstate(state)
    elif function == "fmi2DeSerializeFMUstate":
        data = s.serializeFMUstate(state)
        inst.begin_call()
        s.deSerializeFMUstate(data)


# ---- the Python slave in-process ----------------------------------------------------------
PYTHON_CALLS: dict[str, Callable[[Any, dict[str, int], float], Any]] = {
    "fmi2SetupExperiment": lambda s, vr, t: s.setup_experiment(0.0, None, None),
    "fmi2EnterInitializationMode": lambda s, vr, t: s.enter_initialization_mode(),
    "fmi2ExitInitializationMode": lambda s, vr, t: s.exit_initialization_mode(),
    "fmi2Terminate": lambda s, vr, t: s.terminate(),
    "fmi2GetReal": lambda s, vr, t: s.get_real([vr["real_out"]]),
    "fmi2GetInteger": lambda s, vr, t: s.get_integer([vr["integer"]]),
    "fmi2GetBoolean": lambda s, vr, t: s.get_boolean([vr["boolean"]]),
    "fmi2GetString": lambda s, vr, t: s.get_string([vr["real_out"]]),
    "fmi2SetReal": lambda s, vr, t: s.set_real([vr["real_in"]], [0.0]),
    "fmi2SetInteger": lambda s, vr, t: s.set_integer([vr["integer"]], [1]),
    "fmi2SetBoolean": lambda s, vr, t: s.set_boolean([vr["boolean"]], [False]),
    "fmi2SetString": lambda s, vr, t: s.set_string([vr["real_out"]], [""]),
    "fmi2GetFMUstate": lambda s, vr, t: s._get_fmu_state(),
    "fmi2SetFMUstate": lambda s, vr, t: s._set_fmu_state(s._get_fmu_state()),
    "fmi2DoStep": lambda s, vr, t: s.do_step(t, 1e-3),
}


def python_table(slave_class: type, resources: Path, model: str) -> dict[str, dict[str, bool]]:
    """{state: {function: refused}} for the calls that reach the Python slave."""
    case = CASES[model]
    table: dict[str, dict[str, bool]] = {}
    for state in reachable(case):
        table[state] = {}
        for function, call in PYTHON_CALLS.items():
            slave = slave_class(instance_name="py", resources=str(resources))
            names = {v.name: vr for vr, v in slave.vars.items()}
            vr = {key: names[case[key]] for key in ("real_in", "real_out", "integer", "boolean")}
            t = 0.0
            for action, arg in drive_steps(case, state):
                if action == "setup":
                    slave.setup_experiment(0.0, None, None)
                elif action == "enter":
                    slave.enter_initialization_mode()
                elif action == "exit":
                    slave.exit_initialization_mode()
                elif action == "set":
                    slave.set_real([names[n] for n in arg], list(arg.values()))
                elif action == "step":
                    if slave.do_step(t, arg):
                        t += arg
                elif action == "terminate":
                    slave.terminate()
            assert slave.phase == state, (state, [m.msg for m in slave.log_queue])
            mark = len(slave.log_queue)
            call(slave, vr, t)
            table[state][function] = any(PYTHON_REFUSED.fullmatch(m.msg)
                                         for m in slave.log_queue[mark:])
    return table


# ---- the tests ------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def faulty_fmu(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from fmu_runtime.packaging import FmuRecipe, build_fmu

    namespace: dict[str, Any] = {}
    exec(compile(FAULTY_SCRIPT, "faulty_fmu.py", "exec"), namespace)
    root = Path(__file__).resolve().parent.parent
    recipe = FmuRecipe(model_identifier="Faulty", script_name="faulty_fmu",
                       script_source=FAULTY_SCRIPT, packages=[root / "fmu_runtime"],
                       structure_file="faulty.json", structure={},
                       variables=namespace["faulty_variables"],
                       summary="test FMU: a step that discards or fails on request")
    return build_fmu(recipe, tmp_path_factory.mktemp("faulty"))


def run_front_table(fmu: Path, model: str) -> dict[str, dict[str, bool]]:
    result = subprocess.run([sys.executable, __file__, str(fmu), model], capture_output=True,
                            text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    return json.loads(result.stdout.splitlines()[-1])


def disagreements(got: dict[str, dict[str, bool]], want: dict[str, dict[str, bool]]
                  ) -> list[str]:
    """'state: function refused=...' for every call where the tables differ."""
    assert got.keys() == want.keys()
    return [f"{state}: {f} refused={got[state][f]}" for state in want for f in want[state]
            if got[state][f] != want[state][f]]


def expected(model: str, functions: list[str]) -> dict[str, dict[str, bool]]:
    return {state: {f: state not in STANDARD[f] for f in functions}
            for state in reachable(CASES[model])}


def unzipped_resources(fmu: Path, target: Path) -> Path:
    import zipfile

    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(target)
    return target / "resources"


def test_plate_front_and_python_slave_agree_with_the_standard(plate_fmu: Path,
                                                             tmp_path: Path) -> None:
    from fmu_plate.plate_fmu import Plate

    front = run_front_table(plate_fmu, "Plate")
    assert disagreements(front, expected("Plate", list(STANDARD))) == []
    python = python_table(Plate, unzipped_resources(plate_fmu, tmp_path), "Plate")
    assert disagreements(python, {state: {f: front[state][f] for f in PYTHON_CALLS}
                                  for state in front}) == []


def test_faulty_front_and_python_slave_agree_including_the_error_state(
        faulty_fmu: Path, tmp_path: Path) -> None:
    resources = unzipped_resources(faulty_fmu, tmp_path)
    front = run_front_table(faulty_fmu, "Faulty")
    assert disagreements(front, expected("Faulty", list(STANDARD))) == []
    assert ERR in front
    import importlib

    sys.path.insert(0, str(resources))
    try:  # the script the FMU ships, under its per-build name
        module = importlib.import_module((resources / "slavemodule.txt").read_text().strip())
    finally:
        sys.path.remove(str(resources))
    python = python_table(module.Faulty, resources, "Faulty")
    assert disagreements(python, {state: {f: front[state][f] for f in PYTHON_CALLS}
                                  for state in front}) == []


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    print(json.dumps(front_table(sys.argv[1], sys.argv[2])))
