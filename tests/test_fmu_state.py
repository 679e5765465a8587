"""Serialized FMU states: anything that is not a state of this build is refused with fmi2Error
(never fmi2Fatal, never a crash) and leaves the instance exactly as it was; a good state
restores the values, the state machine and the FMU's time, and logs nothing.

The scenario runs in a subprocess (bad bytes used to crash the host): a crash fails the test,
not the suite. The header layout checked here is the one documented in the native front.
"""

from __future__ import annotations

import json
import math
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

HEADER = struct.Struct("<IIIId64sQQ")  # magic, format, state, reserved, time, GUID, size, FNV
LAST_SUCCESSFUL_TIME = 2  # fmi2StatusKind fmi2LastSuccessfulTime
OUTPUTS = ["q[1]", "q[2]", "qd[1]", "qd[2]", "v_sens[1]", "v_sens[2]", "w_probe"]


def fnv1a(data: bytes, value: int = 0xCBF29CE484222325) -> int:
    for byte in data:
        value = ((value ^ byte) * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return value


GUID_END = 4 * 4 + 8 + 63  # the last byte of the GUID field


def envelope(header: tuple, payload: bytes) -> bytes:
    """A serialized state with a correct length and checksum around ``payload``."""
    fields = list(header)
    fields[6], fields[7] = len(payload), 0
    packed = HEADER.pack(*fields)
    checksum = fnv1a(payload, fnv1a(packed[:HEADER.size - 8]))
    return HEADER.pack(*fields[:7], checksum) + payload


def scenario(plate: str, other_build: str) -> None:
    """Every bad state is refused with the instance unchanged; a good one restores exactly."""
    from cosim.fmi import FmuError, FmuInstance

    h = 1e-3
    with FmuInstance(plate) as inst, FmuInstance(other_build) as other:
        inst.initialize(parameters={"pulse_F": 25.0})
        other.initialize()
        refs = [inst.vr(n) for n in OUTPUTS]
        trajectory = []
        for k in range(10):
            inst.do_step(k * h, h)
            trajectory.append(inst.get_reals(refs))
            if k == 4:
                saved = inst.serialize_state(inst.get_state())
        foreign = other.serialize_state(other.get_state())
        now = inst.get_reals(refs)
        header = HEADER.unpack(saved[:HEADER.size])
        payload = saved[HEADER.size:]
        state = json.loads(payload)
        assert header[0] == 0x53504C54 and header[4] == pytest.approx(5 * h)
        # The GUID field is the GUID and zeros: nothing of the process's memory is serialized.
        guid = inst.model_description.guid.encode()
        assert header[5] == guid.ljust(64, b"\0"), header[5]

        nan_state = json.loads(payload)
        nan_state["model"]["x"][0] = math.nan
        short_state = json.loads(payload)
        short_state["model"]["x"] = short_state["model"]["x"][:-1]
        flipped = bytearray(saved)
        flipped[-10] ^= 0x01
        guid_flipped = bytearray(saved)
        guid_flipped[GUID_END] ^= 0x58
        other_guid = header[5][:-1] + b"X"
        later = envelope((*header[:4], header[4] + h, *header[5:]), payload)
        instantiated = envelope((*header[:2], 1, *header[3:]), payload)
        bad_bytes = {
            "truncated": (saved[: len(saved) // 2], "truncated"),
            "too short": (saved[:20], "too short"),
            "garbage": (bytes((k * 37 + 11) % 256 for k in range(len(saved))),
                        "not a serialized state"),
            "one bit flipped": (bytes(flipped), "checksum"),
            "padded": (saved + b"  ", "length"),
            "another build": (foreign, "another build"),
            "another format": (envelope((header[0], 1, *header[2:]), payload), "format"),
            "the GUID's last byte flipped": (bytes(guid_flipped), "checksum"),
            "another GUID, checksum made to match": (
                envelope((*header[:5], other_guid, *header[6:]), payload), "another build"),
            "a header time that is not the payload's": (later, "not the payload's"),
            "a header state that is not the payload's": (instantiated, "not the payload's"),
        }
        for case, (data, reason) in bad_bytes.items():
            inst.begin_call()
            with pytest.raises(FmuError) as err:
                inst.deserialize_state(data)
            assert err.value.status == 3, (case, err.value)
            assert reason in str(err.value), (case, str(err.value))
            assert inst.get_reals(refs) == now, case
            assert inst.slave.getRealStatus(LAST_SUCCESSFUL_TIME) == pytest.approx(10 * h)

        # Well-formed envelopes around contents that are not a valid state: refused when set.
        bad_contents = {
            "non-finite modal state": (json.dumps(nan_state).encode(), "not finite"),
            "wrong state length": (json.dumps(short_state).encode(), "finite numbers"),
            "not JSON": (payload[:-3], "not a state"),
            "nested a million levels deep": (
                payload[:payload.index(b'"model"')] + b'"model": ' + b"[" * 10**6
                + b"]" * 10**6 + b"}", "nested deeper"),
            "a repeated key": (payload[:-1] + b', "model": {}}', "repeated"),
            "nested 17 levels deep": (
                payload[:payload.index(b'"model"')] + b'"model": {"x": ' + b"[" * 16
                + b"]" * 16 + b"}}", "nested deeper than 16"),
            "foreign variables": (json.dumps({**state, "values": {"x": 1.0}}).encode(),
                                  "not this FMU's"),
        }
        for case, (content, reason) in bad_contents.items():
            restored = inst.deserialize_state(envelope(header, content))
            with pytest.raises(FmuError) as err:
                inst.set_state(restored)
            assert err.value.status == 3 and reason in str(err.value), (case, str(err.value))
            assert "instance is unchanged" in str(err.value)
            assert inst.get_reals(refs) == now, case
            assert inst.slave.getRealStatus(LAST_SUCCESSFUL_TIME) == pytest.approx(10 * h)
            inst.free_state(restored)
        inst.do_step(10 * h, h)  # the instance carries on where it was

        # A good state: values, time and the rest of the run exactly as the first time.
        restored = inst.deserialize_state(saved)
        inst.begin_call()
        inst.set_state(restored)
        assert inst.log[inst._mark:] == [], "a restore logs nothing"
        assert inst.get_reals(refs) == trajectory[4]
        assert inst.slave.getRealStatus(LAST_SUCCESSFUL_TIME) == pytest.approx(5 * h)
        with pytest.raises(FmuError) as err:
            inst.do_step(11 * h, h)  # the old time is gone with the restore
        assert err.value.status == 3 and "differs from this FMU's time" in str(err.value)
        mark = len(inst.log)
        for k in range(5, 10):
            inst.do_step(k * h, h)
            assert inst.get_reals(refs) == trajectory[k]
        assert inst.log[mark:] == [], "the restored run logs nothing"


def test_a_payload_over_64_mib_is_no_state_and_is_not_parsed() -> None:
    from fmu_runtime.slave import MAX_STATE_BYTES, GlueSlave

    big = b'{"phase": "step complete", "time": 0.0, "pad": "' + b"x" * MAX_STATE_BYTES + b'"}'
    state = GlueSlave._fmu_state_from_bytes(big)
    assert state == {"invalid": f"the bytes are not a state (over {MAX_STATE_BYTES} bytes)"}
    small = b'{"phase": "step complete", "time": 0.0, "pad": "xx"}'
    assert GlueSlave._fmu_state_from_bytes(small)["pad"] == "xx"  # the same text, but small


def controller_scenario(controller: str, plate: str) -> None:
    """A controller state whose last voltages have the wrong length or are not finite is
    refused; a state is freed only by the instance that made it."""
    from cosim.fmi import FmuError, FmuInstance

    with FmuInstance(controller, "ctrl") as inst, FmuInstance(controller, "other") as other, \
            FmuInstance(plate, "plate") as plate_inst:
        inst.initialize()
        other.initialize()
        inst.set_reals([inst.vr("v_sens[1]")], [0.5])
        for k in range(3):
            inst.do_step(k * 1e-4, 1e-4)
        saved = inst.serialize_state(inst.get_state())
        header = HEADER.unpack(saved[:HEADER.size])
        state = json.loads(saved[HEADER.size:])
        assert len(state["model"]["last"]["v"]) == 2
        for where in (state["model"]["last"], state["model"]["controller"]):
            key = "v" if where is state["model"]["last"] else "last_v"
            bad = json.loads(json.dumps(state))
            target = bad["model"]["last"] if key == "v" else bad["model"]["controller"]
            target[key] = [*where[key], 1.0]
            restored = inst.deserialize_state(envelope(header, json.dumps(bad).encode()))
            with pytest.raises(FmuError) as err:
                inst.set_state(restored)
            assert err.value.status == 3 and f"'{key}' has 3 entries, not 2" in str(err.value)
            inst.free_state(restored)
        not_finite = json.loads(json.dumps(state))
        not_finite["model"]["last"]["v"] = [math.nan, 1.0]
        restored = inst.deserialize_state(envelope(header, json.dumps(not_finite).encode()))
        with pytest.raises(FmuError) as err:
            inst.set_state(restored)
        assert err.value.status == 3 and "not finite" in str(err.value)
        inst.free_state(restored)

        mine = inst.get_state()
        for stranger in (other, plate_inst):  # another instance, another FMU
            with pytest.raises(FmuError) as err:
                stranger.free_state(mine)
            assert err.value.status == 3 and "not a state of this instance" in str(err.value)
        with pytest.raises(FmuError) as err:  # restored into another instance's state
            other.deserialize_state(other.serialize_state(other.get_state()), reuse=mine)
        assert "*FMUstate is not a state of this instance" in str(err.value)
        inst.set_state(mine)  # still whole: its own instance restores and frees it
        inst.free_state(mine)


def test_controller_states_with_wrong_lengths_or_a_foreign_owner_are_refused(
        fmu_dir: Path) -> None:
    result = subprocess.run([sys.executable, __file__, "controller",
                             str(fmu_dir / "ControllerDVF.fmu"), str(fmu_dir / "Plate.fmu")],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-4000:]
    assert result.stdout.strip().endswith("scenario passed")


def test_bad_states_are_refused_and_good_ones_restore_exactly(plate_fmu: Path,
                                                              tmp_path: Path) -> None:
    from cosim.build import plate_recipe
    from cosim.system import structure_for
    from fmu_runtime.packaging import build_fmu

    three_modes = build_fmu(plate_recipe(structure_for(3, 2)), tmp_path)
    result = subprocess.run([sys.executable, __file__, str(plate_fmu), str(three_modes)],
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-4000:]
    assert result.stdout.strip().endswith("scenario passed")




def locale_scenario(plate: str, name: str, point: str) -> None:
    """With another decimal point in the process's LC_NUMERIC (as a host may set), a state
    saved at t = 0.005 s still restores: the front reads the payload's time whatever the
    locale."""
    import locale

    from cosim.fmi import FmuInstance

    locale.setlocale(locale.LC_NUMERIC, name)
    assert locale.localeconv()["decimal_point"] == point
    with FmuInstance(plate) as inst:
        inst.initialize()
        for k in range(5):
            inst.do_step(k * 1e-3, 1e-3)
        saved = inst.serialize_state(inst.get_state())
        inst.set_state(inst.deserialize_state(saved))
        assert inst.slave.getRealStatus(LAST_SUCCESSFUL_TIME) == pytest.approx(5e-3)


@pytest.mark.parametrize(("language", "point"), [("de_DE", ","), ("ps_AF", "\u066b")],
                         ids=["decimal comma", "multi-byte decimal point"])
def test_a_state_restores_under_another_decimal_point(plate_fmu: Path, tmp_path: Path,
                                                     language: str, point: str) -> None:
    name = f"{language}.UTF-8"
    made = subprocess.run(["localedef", "-i", language, "-f", "UTF-8", str(tmp_path / name)],
                          capture_output=True, text=True)
    if made.returncode not in (0, 1) or not (tmp_path / name).exists():
        pytest.skip(f"no {name} locale could be made here: {made.stderr.strip()[-200:]}")
    env = {**os.environ, "LOCPATH": str(tmp_path)}
    result = subprocess.run([sys.executable, __file__, "locale", str(plate_fmu), name, point],
                            capture_output=True, text=True, timeout=300, env=env)
    assert result.returncode == 0, result.stderr[-4000:]
    assert result.stdout.strip().endswith("scenario passed")


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
    if sys.argv[1] == "controller":
        controller_scenario(sys.argv[2], sys.argv[3])
    elif sys.argv[1] == "locale":
        locale_scenario(sys.argv[2], sys.argv[3], sys.argv[4])
    else:
        scenario(sys.argv[1], sys.argv[2])
    print("scenario passed")
