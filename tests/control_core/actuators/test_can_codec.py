"""The MIT-mode codec: round trips, the published byte layout, clamping, malformed frames."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from control_core.actuators.can.codec import (
    ENTER_MOTOR_MODE,
    ERROR_CODE_NAMES,
    EXIT_MOTOR_MODE,
    KD_BITS,
    KP_BITS,
    MOTOR_MODELS,
    P_BITS,
    SET_ZERO,
    T_BITS,
    V_BITS,
    MalformedFrameError,
    MotorRanges,
    error_name,
    float_to_uint,
    motor_ranges,
    pack_command,
    pack_reply,
    quantum,
    uint_to_float,
    unpack_command,
    unpack_reply,
)

MODELS = sorted(MOTOR_MODELS)
AK80 = MOTOR_MODELS["AK80-9"]


def _in(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(min_value=lo, max_value=hi, allow_nan=False, allow_infinity=False)


# -- round trips over the whole range of every field -----------------------------------


@pytest.mark.parametrize("model", MODELS)
@given(data=st.data())
def test_command_round_trip_within_one_step(model: str, data: st.DataObject) -> None:
    r = MOTOR_MODELS[model]
    p = data.draw(_in(r.p_min_rad, r.p_max_rad))
    v = data.draw(_in(r.v_min_rad_s, r.v_max_rad_s))
    kp = data.draw(_in(r.kp_min_nm_rad, r.kp_max_nm_rad))
    kd = data.draw(_in(r.kd_min_nm_s_rad, r.kd_max_nm_s_rad))
    t = data.draw(_in(r.t_min_nm, r.t_max_nm))
    frame = pack_command(r, p, v, kp, kd, t)
    assert isinstance(frame, bytes) and len(frame) == 8
    back = unpack_command(r, frame)
    tol = 1e-9
    assert abs(back.position_rad - p) <= quantum(r.p_min_rad, r.p_max_rad, P_BITS) + tol
    assert abs(back.velocity_rad_s - v) <= quantum(r.v_min_rad_s, r.v_max_rad_s, V_BITS) + tol
    assert abs(back.kp_nm_rad - kp) <= quantum(r.kp_min_nm_rad, r.kp_max_nm_rad, KP_BITS) + tol
    assert abs(back.kd_nm_s_rad - kd) <= quantum(r.kd_min_nm_s_rad, r.kd_max_nm_s_rad, KD_BITS) + tol
    assert abs(back.torque_nm - t) <= quantum(r.t_min_nm, r.t_max_nm, T_BITS) + tol
    # Truncation: the decoded value never exceeds the original.
    assert back.torque_nm <= t + tol


@pytest.mark.parametrize("model", MODELS)
@given(data=st.data())
def test_reply_round_trip_within_one_step(model: str, data: st.DataObject) -> None:
    r = MOTOR_MODELS[model]
    motor_id = data.draw(st.integers(0, 255))
    p = data.draw(_in(r.p_min_rad, r.p_max_rad))
    v = data.draw(_in(r.v_min_rad_s, r.v_max_rad_s))
    t = data.draw(_in(r.t_min_nm, r.t_max_nm))
    temperature = data.draw(st.integers(0, 255))
    code = data.draw(st.integers(0, 255))
    long_form = data.draw(st.booleans())
    if long_form:
        frame = pack_reply(r, motor_id, p, v, t, float(temperature), code)
    else:
        frame = pack_reply(r, motor_id, p, v, t)
    assert len(frame) == (8 if long_form else 6)
    back = unpack_reply(r, frame)
    tol = 1e-9
    assert back.motor_id == motor_id
    assert abs(back.position_rad - p) <= quantum(r.p_min_rad, r.p_max_rad, P_BITS) + tol
    assert abs(back.velocity_rad_s - v) <= quantum(r.v_min_rad_s, r.v_max_rad_s, V_BITS) + tol
    assert abs(back.torque_nm - t) <= quantum(r.t_min_nm, r.t_max_nm, T_BITS) + tol
    if long_form:
        assert back.temperature_c == temperature
        assert back.error_code == code
    else:
        assert math.isnan(back.temperature_c)
        assert back.error_code == 0


@pytest.mark.parametrize("bits", [12, 16])
@given(data=st.data())
def test_uint_round_trip_is_exact(bits: int, data: st.DataObject) -> None:
    u = data.draw(st.integers(0, (1 << bits) - 1))
    lo, hi = -12.5, 12.5
    # Decoding then encoding again gives the code back, or one less when the decoded
    # float lands a rounding error below it (the firmware's formula truncates).
    assert float_to_uint(uint_to_float(u, lo, hi, bits), lo, hi, bits) in (u, u - 1)


# -- the published byte layout on known vectors ------------------------------------------


def test_centre_codes_by_hand() -> None:
    # p = 0 in +-12.5 on 16 bits: int(12.5 * 65535 / 25) = int(32767.5) = 0x7FFF.
    assert float_to_uint(0.0, -12.5, 12.5, 16) == 0x7FFF
    # t = 0 in +-18 on 12 bits: int(18 * 4095 / 36) = int(2047.5) = 0x7FF.
    assert float_to_uint(0.0, -18.0, 18.0, 12) == 0x7FF
    assert float_to_uint(0.0, 0.0, 500.0, 12) == 0


def test_zero_torque_command_bytes() -> None:
    # p 0x7FFF | v 0x7FF | kp 0 | kd 0 | t 0x7FF
    assert pack_command(AK80, 0.0, 0.0, 0.0, 0.0, 0.0) == bytes.fromhex("7F FF 7F F0 00 00 07 FF")


def test_mixed_command_bytes_by_hand() -> None:
    # p = 1.0:  int(13.5 * 65535 / 25)  = int(35388.9) = 35388 = 0x8A3C
    # v = -10:  int(40 * 4095 / 100)    = 1638         = 0x666
    # kp = 100: int(100 * 4095 / 500)   = 819          = 0x333
    # kd = 1.0: int(1 * 4095 / 5)       = 819          = 0x333
    # t = 5.0:  int(23 * 4095 / 36)     = int(2616.25) = 0xA38
    # p[15:8] p[7:0] v[11:4] v[3:0]|kp[11:8] kp[7:0] kd[11:4] kd[3:0]|t[11:8] t[7:0]
    expected = bytes((0x8A, 0x3C, 0x66, 0x63, 0x33, 0x33, 0x3A, 0x38))
    assert pack_command(AK80, 1.0, -10.0, 100.0, 1.0, 5.0) == expected
    back = unpack_command(AK80, expected)
    assert back.velocity_rad_s == pytest.approx(-10.0)
    assert back.kp_nm_rad == pytest.approx(100.0)
    assert back.kd_nm_s_rad == pytest.approx(1.0)


def test_torque_scale_follows_the_model() -> None:
    # The same 5 N m is a different code on the AK70-10 (+-25): int(30 * 4095 / 50) = 2457.
    frame = pack_command(MOTOR_MODELS["AK70-10"], 0.0, 0.0, 0.0, 0.0, 5.0)
    assert ((frame[6] & 0xF) << 8) | frame[7] == 2457


def test_reply_bytes_by_hand() -> None:
    # id 1, p 0x7FFF, v 0x7FF, i 0x7FF, 30 degC, no error.
    assert pack_reply(AK80, 1, 0.0, 0.0, 0.0, 30.0, 0) == bytes.fromhex("01 7F FF 7F F7 FF 1E 00")
    assert pack_reply(AK80, 1, 0.0, 0.0, 0.0) == bytes.fromhex("01 7F FF 7F F7 FF")
    # p 0x8000, v 0x800, i 0x800 decode just above zero: one half step.
    reply = unpack_reply(AK80, bytes.fromhex("02 80 00 80 08 00"))
    assert reply.motor_id == 2
    assert reply.position_rad == pytest.approx(25.0 / 65535 / 2, rel=1e-9)
    assert reply.velocity_rad_s == pytest.approx(100.0 / 4095 / 2, rel=1e-9)
    assert reply.torque_nm == pytest.approx(36.0 / 4095 / 2, rel=1e-9)
    assert math.isnan(reply.temperature_c)
    assert reply.error_code == 0


def test_long_reply_fields() -> None:
    reply = unpack_reply(AK80, bytes.fromhex("05 FF FF 00 0F FF 5A 03"))
    assert reply.motor_id == 5
    assert reply.position_rad == pytest.approx(12.5)
    assert reply.velocity_rad_s == pytest.approx(-50.0)
    assert reply.torque_nm == pytest.approx(18.0)
    assert reply.temperature_c == 0x5A
    assert reply.error_code == 3
    assert ERROR_CODE_NAMES[reply.error_code] == "over-voltage"


def test_special_frames_exact_bytes() -> None:
    assert bytes.fromhex("FF FF FF FF FF FF FF FC") == ENTER_MOTOR_MODE
    assert bytes.fromhex("FF FF FF FF FF FF FF FD") == EXIT_MOTOR_MODE
    assert bytes.fromhex("FF FF FF FF FF FF FF FE") == SET_ZERO


def test_torque_commands_never_look_like_special_frames() -> None:
    specials = {ENTER_MOTOR_MODE, EXIT_MOTOR_MODE, SET_ZERO}
    for code in range(1 << T_BITS):
        t = uint_to_float(code, AK80.t_min_nm, AK80.t_max_nm, T_BITS)
        assert pack_command(AK80, 0.0, 0.0, 0.0, 0.0, t) not in specials


def test_error_names() -> None:
    assert [ERROR_CODE_NAMES[c] for c in range(7)] == [
        "none",
        "over-temperature",
        "over-current",
        "over-voltage",
        "under-voltage",
        "encoder",
        "phase imbalance",
    ]
    assert error_name(2) == "over-current"
    assert error_name(42) == "unknown error 42"


def test_unknown_error_code_passes_through() -> None:
    assert unpack_reply(AK80, bytes.fromhex("01 7F FF 7F F7 FF 1E 2A")).error_code == 42


# -- clamping at and beyond the range ends ----------------------------------------------


@pytest.mark.parametrize("model", MODELS)
def test_range_ends_and_beyond(model: str) -> None:
    r = MOTOR_MODELS[model]
    assert float_to_uint(r.t_max_nm, r.t_min_nm, r.t_max_nm, T_BITS) == 0xFFF
    assert float_to_uint(r.t_min_nm, r.t_min_nm, r.t_max_nm, T_BITS) == 0
    assert float_to_uint(r.p_max_rad, r.p_min_rad, r.p_max_rad, P_BITS) == 0xFFFF
    top = pack_command(r, r.p_max_rad, r.v_max_rad_s, r.kp_max_nm_rad, r.kd_max_nm_s_rad, r.t_max_nm)
    assert top == b"\xff" * 8
    bottom = pack_command(r, r.p_min_rad, r.v_min_rad_s, r.kp_min_nm_rad, r.kd_min_nm_s_rad, r.t_min_nm)
    assert bottom == b"\x00" * 8
    assert pack_command(r, 1e3, 1e3, 1e4, 1e2, 1e3) == top
    assert pack_command(r, -1e3, -1e3, -1.0, -1.0, -1e3) == bottom
    for bad in (math.inf, -math.inf, math.nan):
        with pytest.raises(ValueError):
            pack_command(r, 0.0, 0.0, 0.0, 0.0, bad)
        with pytest.raises(ValueError):
            pack_command(r, bad, 0.0, 0.0, 0.0, 0.0)
    back = unpack_command(r, pack_command(r, 0.0, 0.0, 0.0, 0.0, 2 * r.t_max_nm))
    assert back.torque_nm == pytest.approx(r.t_max_nm)
    reply = unpack_reply(r, pack_reply(r, 1, -99.0, 99.0, -99.0, 30.0, 0))
    assert reply.position_rad == pytest.approx(r.p_min_rad)
    assert reply.velocity_rad_s == pytest.approx(r.v_max_rad_s)
    assert reply.torque_nm == pytest.approx(r.t_min_nm)


def test_temperature_byte_rounds_and_clamps() -> None:
    assert pack_reply(AK80, 1, 0.0, 0.0, 0.0, 30.6, 0)[6] == 31
    assert pack_reply(AK80, 1, 0.0, 0.0, 0.0, -12.0, 0)[6] == 0
    assert pack_reply(AK80, 1, 0.0, 0.0, 0.0, 400.0, 0)[6] == 255


def test_nan_is_refused() -> None:
    with pytest.raises(ValueError):
        float_to_uint(math.nan, -1.0, 1.0, 12)
    with pytest.raises(ValueError):
        pack_command(AK80, 0.0, 0.0, 0.0, 0.0, math.nan)
    with pytest.raises(ValueError):
        pack_reply(AK80, 1, 0.0, 0.0, 0.0, math.nan, 0)


def test_pack_reply_argument_checks() -> None:
    with pytest.raises(ValueError):
        pack_reply(AK80, 1, 0.0, 0.0, 0.0, 30.0, None)
    with pytest.raises(ValueError):
        pack_reply(AK80, 1, 0.0, 0.0, 0.0, None, 0)
    with pytest.raises(ValueError):
        pack_reply(AK80, 256, 0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        pack_reply(AK80, 1, 0.0, 0.0, 0.0, 30.0, 256)


# -- malformed frames rejected ----------------------------------------------------------


@pytest.mark.parametrize("length", [0, 1, 2, 3, 4, 5, 7, 9, 12, 64])
def test_reply_of_wrong_length_is_malformed(length: int) -> None:
    with pytest.raises(MalformedFrameError):
        unpack_reply(AK80, bytes(length))


@pytest.mark.parametrize("length", [0, 6, 7, 9])
def test_command_of_wrong_length_is_malformed(length: int) -> None:
    with pytest.raises(MalformedFrameError):
        unpack_command(AK80, bytes(length))


@pytest.mark.parametrize("data", [[1, 2, 3, 4, 5, 6], "01234567", None, 12345678, memoryview(bytes(8))])
def test_non_bytes_is_malformed(data: object) -> None:
    with pytest.raises(MalformedFrameError):
        unpack_reply(AK80, data)  # type: ignore[arg-type]
    with pytest.raises(MalformedFrameError):
        unpack_command(AK80, data)  # type: ignore[arg-type]


def test_malformed_is_a_value_error_and_bytearray_is_fine() -> None:
    assert issubclass(MalformedFrameError, ValueError)
    frame = bytearray(pack_reply(AK80, 1, 0.5, 0.0, 0.0, 30.0, 0))
    assert unpack_reply(AK80, frame).position_rad == pytest.approx(0.5, abs=1e-3)


# -- model table ------------------------------------------------------------------------


def test_model_table() -> None:
    assert AK80.torque_max_nm == 18.0
    assert MOTOR_MODELS["AK70-10"].torque_max_nm == 25.0
    assert MOTOR_MODELS["AK60-6"].torque_max_nm == 15.0
    speeds = {"AK80-9": 50.0, "AK70-10": 50.0, "AK60-6": 45.0}  # the AK manual's MIT-mode table
    for model, r in MOTOR_MODELS.items():
        assert (r.p_min_rad, r.p_max_rad, r.v_min_rad_s, r.v_max_rad_s) == (-12.5, 12.5, -speeds[model], speeds[model])
        assert (r.kp_min_nm_rad, r.kp_max_nm_rad, r.kd_min_nm_s_rad, r.kd_max_nm_s_rad) == (0, 500, 0, 5)
    with pytest.raises(TypeError):
        MOTOR_MODELS["X"] = AK80  # type: ignore[index]
    with pytest.raises(ValueError, match="unknown motor model"):
        motor_ranges("AK10-9")
    with pytest.raises(ValueError):
        MotorRanges(1.0, -1.0, -50.0, 50.0, -18.0, 18.0)


@pytest.mark.parametrize(("firmware", "speed"), [("current", 50.0), ("V2.0", 25.64), ("V1.1", 22.5)])
def test_each_ak80_9_firmware_table_has_its_speed_range(firmware: str, speed: float) -> None:
    r = motor_ranges("AK80-9", firmware)
    assert (r.v_min_rad_s, r.v_max_rad_s) == (-speed, speed)
    assert r.torque_max_nm == 18.0 and (r.p_min_rad, r.p_max_rad) == (-12.5, 12.5)
    # A reply packed by a motor on this table reads back right only with this table.
    frame = pack_reply(r, 1, 0.0, 10.0, 0.0, 30.0, 0)
    assert unpack_reply(r, frame).velocity_rad_s == pytest.approx(10.0, abs=2 * quantum(-speed, speed, V_BITS))
    if firmware != "current":
        assert abs(unpack_reply(MOTOR_MODELS["AK80-9"], frame).velocity_rad_s - 10.0) > 5.0
    with pytest.raises(ValueError, match="no firmware table"):
        motor_ranges("AK60-6", "V1.1")


@pytest.mark.parametrize("model", MODELS)
@pytest.mark.parametrize("special", [ENTER_MOTOR_MODE, EXIT_MOTOR_MODE, SET_ZERO])
def test_no_command_packs_to_a_special_frame(model: str, special: bytes) -> None:
    r = MOTOR_MODELS[model]
    step = quantum(r.t_min_nm, r.t_max_nm, T_BITS)
    for k in range(8):  # every field at its maximum, the torque within a few steps of it
        t = r.t_max_nm - k * step + 1e-9
        frame = pack_command(r, r.p_max_rad, r.v_max_rad_s, r.kp_max_nm_rad, r.kd_max_nm_s_rad, t)
        assert frame != special
        assert frame[:7] != b"\xff" * 7 or frame[7] not in (0xFC, 0xFD, 0xFE)
        assert unpack_command(r, frame).torque_nm == pytest.approx(t, abs=4 * step)
