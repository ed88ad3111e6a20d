"""``orthosis hardware``: the read-only check, zeroing and the profile, on the emulated motor and an empty bus."""

from __future__ import annotations

import contextlib
import io
import uuid
from pathlib import Path

import pytest

from control_core.actuators.calibration import hardware_check
from control_core.actuators.can.codec import T_BITS, quantum
from control_core.actuators.can.emulated import CanEmulatedActuator
from control_core.actuators.registry import create_actuator
from control_core.subject import subject_preset
from orthosis import cli
from sessions import SessionStore


def _run(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = cli.main(list(argv))
    return code, out.getvalue(), err.getvalue()


# The emulated motor answers on the wall clock: a reply late beside other work reads stale
# (a quiet fresh-clone run once saw one), so the freshness check may retry once.
@pytest.mark.realtime
@pytest.mark.flaky(reruns=1)
def test_the_check_never_applies_torque_and_leaves_motor_mode() -> None:
    actuator = create_actuator("can-emulated", plant=subject_preset("A").plant(), initial_angle_rad=-1.2)
    assert isinstance(actuator, CanEmulatedActuator)
    emulator = actuator.emulator
    applied: list[float] = []
    modes: list[bool] = []

    def watch(_: object) -> None:
        applied.append(emulator.applied_torque_nm)
        modes.append(emulator.motor_mode)

    readings = hardware_check(actuator, 0.5, on_reading=watch)
    assert len(readings) >= 20
    assert all(r.fresh for r in readings[1:])
    assert any(modes), "the motor was never enabled"
    # Zero on the wire is the torque field's code nearest 0: within one of its steps.
    step_nm = quantum(actuator.ranges.t_min_nm, actuator.ranges.t_max_nm, T_BITS)
    assert applied and all(abs(t) <= step_nm for t in applied)
    assert not emulator.motor_mode and not actuator.active
    # The leg hangs where gravity takes it, unpowered: the check showed it moving freely.
    assert readings[-1].angle_rad < readings[0].angle_rad


def test_check_on_the_emulated_motor_prints_its_readings(tmp_path: Path) -> None:
    db = tmp_path / "o.sqlite3"
    code, out, err = _run("hardware", "check", "--backend", "can-emulated", "--db", str(db), "--seconds", "0.3")
    assert code == 0, err
    assert "angle (rad)" in out and "temp (C)" in out and "error" in out
    assert "motor disabled" in out


def test_check_with_no_motor_on_the_bus_says_so(tmp_path: Path) -> None:
    db = tmp_path / "o.sqlite3"
    channel = f"empty-{uuid.uuid4().hex[:8]}"
    code, _, err = _run(
        "hardware", "check", "--db", str(db), "--can-interface", "virtual", "--can-channel", channel, "--seconds", "0.3"
    )
    assert code == 1
    assert "did not answer" in err
    assert "Traceback" not in err


def test_zero_stores_the_offset_and_profile_shows_it(tmp_path: Path) -> None:
    db = tmp_path / "o.sqlite3"
    code, out, err = _run("hardware", "zero", "--backend", "can-emulated", "--db", str(db), "--pose", "-1.1")
    assert code == 0, err
    store = SessionStore(db)
    try:
        assert store.device_profile().angle_offset_rad == pytest.approx(-1.1)
    finally:
        store.close()
    code, out, _ = _run("hardware", "profile", "--db", str(db))
    assert code == 0 and "-1.1" in out


def test_profile_set_changes_fields_and_refuses_bad_ones(tmp_path: Path) -> None:
    db = tmp_path / "o.sqlite3"
    code, out, err = _run("hardware", "profile", "--db", str(db), "--set", "direction=-1", "--set", "firmware=V2.0")
    assert code == 0, err
    assert "V2.0" in out
    for bad, field in (("direction=2", "direction"), ("colour=red", "colour"), ("torque_scale=x", "torque_scale")):
        code, _, err = _run("hardware", "profile", "--db", str(db), "--set", bad)
        assert code == 2, (bad, err)
        assert field in err and "Traceback" not in err
    store = SessionStore(db)
    try:
        profile = store.device_profile()
        assert (profile.direction, profile.firmware) == (-1, "V2.0")
    finally:
        store.close()
