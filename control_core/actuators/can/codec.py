"""The T-Motor AK-series "MIT mode" CAN frames, as pure functions.

Facts from the public firmware and drivers (design notes, "CAN: T-Motor AK-series MIT
mode"):

- A command is 8 bytes of unsigned fixed point over the motor model's ranges: position
  16 bit, velocity 12 bit, kp 12 bit, kd 12 bit, feed-forward torque 12 bit, packed
  ``p[15:8] p[7:0] v[11:4] v[3:0]|kp[11:8] kp[7:0] kd[11:4] kd[3:0]|t[11:8] t[7:0]``.
  The motor's current loop applies ``tau = kp (p_des - p) + kd (v_des - v) + t_ff``.
- A reply is ``id, p[15:8], p[7:0], v[11:4], v[3:0]|i[11:8], i[7:0]`` (6 bytes), and on
  firmwares that send 8 bytes, a temperature byte and an error code byte follow. ``i`` is
  the motor's torque estimate, scaled with the model's torque range.
- Special frames: seven ``0xFF`` bytes then ``0xFC`` (enter motor mode), ``0xFD`` (exit
  motor mode) or ``0xFE`` (set the current position as zero). A command whose bytes
  happen to equal one of these is taken by the firmware as the special frame; torque
  commands (p = v = kp = kd = 0) never are.

Conversions: ``float_to_uint(x) = int((clamp(x) - lo) * (2^bits - 1) / (hi - lo))``
(truncation, as the firmware's C code does) and
``uint_to_float(u) = u * (hi - lo) / (2^bits - 1) + lo``. A round trip therefore loses
less than one quantisation step ``(hi - lo) / (2^bits - 1)``.

Encoding choices made here (the notes leave them open):

- Temperature byte: an unsigned integer in whole degrees Celsius, 0..255, no offset (as
  the neurobionics TMotorCANControl driver reads it). Packing rounds and clamps to that
  range; the emulator and the driver both use these functions, so they agree.
- Error codes: 0..6 have names (:data:`ERROR_CODE_NAMES`). Any other byte value is
  accepted and passed through unchanged (a newer firmware may define more codes; the
  frame's position and velocity are still good, and any non-zero code is a fault for the
  safety supervisor). :func:`error_name` names unknown codes ``"unknown error N"``.
- Malformed frames raise :class:`MalformedFrameError` (a ``ValueError``): data that is
  not ``bytes``/``bytearray``, a reply that is not 6 or 8 bytes long, a command that is
  not 8 bytes long. Non-finite floats given to the packers raise a plain ``ValueError``
  (that is a caller's bug, not a bus fault).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import NamedTuple

P_BITS = 16
V_BITS = 12
KP_BITS = 12
KD_BITS = 12
T_BITS = 12

COMMAND_LENGTH = 8
REPLY_LENGTH_SHORT = 6
REPLY_LENGTH_LONG = 8

_SPECIAL_PREFIX = b"\xff" * 7
ENTER_MOTOR_MODE = _SPECIAL_PREFIX + b"\xfc"
"""Put the motor in motor (torque-controlled) mode."""
EXIT_MOTOR_MODE = _SPECIAL_PREFIX + b"\xfd"
"""Leave motor mode: the motor applies no torque."""
SET_ZERO = _SPECIAL_PREFIX + b"\xfe"
"""Take the current position as zero."""

_SPECIAL_TORQUE_CODES = frozenset({0xFFC, 0xFFD, 0xFFE})
"""With every other field at its maximum, these torque codes pack to the special frames."""

TEMPERATURE_MIN_C = 0
TEMPERATURE_MAX_C = 255

ERROR_NONE = 0
ERROR_CODE_NAMES: Mapping[int, str] = MappingProxyType(
    {
        0: "none",
        1: "over-temperature",
        2: "over-current",
        3: "over-voltage",
        4: "under-voltage",
        5: "encoder",
        6: "phase imbalance",
    }
)
"""AK-series error codes (reply byte 7). Read-only."""


class MalformedFrameError(ValueError):
    """A CAN payload that is not a valid MIT-mode frame."""


@dataclass(frozen=True, slots=True)
class MotorRanges:
    """Fixed-point ranges of one motor model (the firmware's ``P_MIN`` ... ``KD_MAX``).

    Attributes:
        p_min_rad, p_max_rad: Position range.
        v_min_rad_s, v_max_rad_s: Velocity range.
        t_min_nm, t_max_nm: Torque range (feed-forward torque and torque estimate).
        kp_min_nm_rad, kp_max_nm_rad: Position gain range.
        kd_min_nm_s_rad, kd_max_nm_s_rad: Velocity gain range.
    """

    p_min_rad: float
    p_max_rad: float
    v_min_rad_s: float
    v_max_rad_s: float
    t_min_nm: float
    t_max_nm: float
    kp_min_nm_rad: float = 0.0
    kp_max_nm_rad: float = 500.0
    kd_min_nm_s_rad: float = 0.0
    kd_max_nm_s_rad: float = 5.0

    def __post_init__(self) -> None:
        pairs = (
            ("p", self.p_min_rad, self.p_max_rad),
            ("v", self.v_min_rad_s, self.v_max_rad_s),
            ("t", self.t_min_nm, self.t_max_nm),
            ("kp", self.kp_min_nm_rad, self.kp_max_nm_rad),
            ("kd", self.kd_min_nm_s_rad, self.kd_max_nm_s_rad),
        )
        for name, lo, hi in pairs:
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise ValueError(f"{name} range: need finite lo < hi, got {lo!r}..{hi!r}")

    @property
    def torque_max_nm(self) -> float:
        """Largest torque magnitude the model can be commanded."""
        return min(-self.t_min_nm, self.t_max_nm)


CURRENT_FIRMWARE = "current"
"""The range table of the firmware sold today (the CubeMars AK manual's MIT-mode table)."""

MOTOR_TABLES: Mapping[str, Mapping[str, MotorRanges]] = MappingProxyType(
    {
        "AK80-9": MappingProxyType(
            {
                CURRENT_FIRMWARE: MotorRanges(-12.5, 12.5, -50.0, 50.0, -18.0, 18.0),
                "V2.0": MotorRanges(-12.5, 12.5, -25.64, 25.64, -18.0, 18.0),
                "V1.1": MotorRanges(-12.5, 12.5, -22.5, 22.5, -18.0, 18.0),
            }
        ),
        "AK70-10": MappingProxyType({CURRENT_FIRMWARE: MotorRanges(-12.5, 12.5, -50.0, 50.0, -25.0, 25.0)}),
        "AK60-6": MappingProxyType({CURRENT_FIRMWARE: MotorRanges(-12.5, 12.5, -45.0, 45.0, -15.0, 15.0)}),
    }
)
"""Ranges by model, then by firmware range table. The motor packs and unpacks its frames
with the table of its firmware: a driver using another table reads wrong velocities (the
AK80-9's older firmwares use +-22.5 rad/s (V1.1) or +-25.64 rad/s (V2.0) where today's
uses +-50; the AK60-6 is +-45 rad/s in the manual). Read-only."""

MOTOR_MODELS: Mapping[str, MotorRanges] = MappingProxyType(
    {model: tables[CURRENT_FIRMWARE] for model, tables in MOTOR_TABLES.items()}
)
"""Ranges of the supported models with today's firmware, by name. Read-only."""


class MitCommand(NamedTuple):
    """A decoded command frame."""

    position_rad: float
    velocity_rad_s: float
    kp_nm_rad: float
    kd_nm_s_rad: float
    torque_nm: float


class MotorReply(NamedTuple):
    """A decoded reply frame.

    Attributes:
        motor_id: The id byte (byte 0).
        position_rad: Motor position.
        velocity_rad_s: Motor velocity.
        torque_nm: The motor's torque estimate.
        temperature_c: Motor temperature, NaN on 6-byte replies.
        error_code: Motor error code, 0 on 6-byte replies.
    """

    motor_id: int
    position_rad: float
    velocity_rad_s: float
    torque_nm: float
    temperature_c: float = math.nan
    error_code: int = ERROR_NONE


def motor_ranges(model: str, firmware: str = CURRENT_FIRMWARE) -> MotorRanges:
    """The ranges of ``model`` with the range table of ``firmware`` (see :data:`MOTOR_TABLES`).

    Raises:
        ValueError: Unknown model, or a firmware table the model does not have.
    """
    tables = MOTOR_TABLES.get(model)
    if tables is None:
        known = ", ".join(sorted(MOTOR_TABLES))
        raise ValueError(f"unknown motor model {model!r}; known: {known}")
    ranges = tables.get(firmware)
    if ranges is None:
        raise ValueError(f"the {model} has no firmware table {firmware!r}; known: {', '.join(tables)}")
    return ranges


def error_name(code: int) -> str:
    """Human-readable name of an AK-series error code."""
    return ERROR_CODE_NAMES.get(code, f"unknown error {code}")


def quantum(lo: float, hi: float, bits: int) -> float:
    """One quantisation step of a ``bits``-bit field over ``lo..hi``."""
    return (hi - lo) / ((1 << bits) - 1)


def float_to_uint(x: float, lo: float, hi: float, bits: int) -> int:
    """Encode ``x`` as an unsigned ``bits``-bit fixed-point number over ``lo..hi``.

    ``x`` is clamped to the range first; the result is truncated, as in the firmware.

    Raises:
        ValueError: ``x`` is NaN or infinite.
    """
    if not math.isfinite(x):
        raise ValueError(f"cannot encode {x!r}")
    clamped = lo if x < lo else (hi if x > hi else x)
    top = (1 << bits) - 1
    value = int((clamped - lo) * top / (hi - lo))
    # Guard against float rounding at the ends (never outside 0..top).
    return 0 if value < 0 else (top if value > top else value)


def uint_to_float(u: int, lo: float, hi: float, bits: int) -> float:
    """Decode an unsigned ``bits``-bit fixed-point number over ``lo..hi``."""
    return u * (hi - lo) / ((1 << bits) - 1) + lo


def _as_bytes(data: object) -> bytes:
    if isinstance(data, bytes):
        return data
    if isinstance(data, bytearray):
        return bytes(data)
    raise MalformedFrameError(f"frame data must be bytes or bytearray, got {type(data).__name__}")


def pack_command(
    ranges: MotorRanges,
    position_rad: float,
    velocity_rad_s: float,
    kp_nm_rad: float,
    kd_nm_s_rad: float,
    torque_nm: float,
) -> bytes:
    """Encode an MIT-mode command (8 bytes). Each field is clamped to its range.

    Torque control is ``pack_command(ranges, 0, 0, 0, 0, torque_nm)``. A command whose
    bytes would read as a special frame (every field at its maximum, the torque within 3
    steps of it: ``FF x7`` then ``FC``/``FD``/``FE``) has its torque lowered to the
    code below them (at most 3 steps, 0.03 N m on an AK80-9), so no command ever
    enables, disables or zeroes the motor.

    Raises:
        ValueError: A field is NaN or infinite.
    """
    r = ranges
    p = float_to_uint(position_rad, r.p_min_rad, r.p_max_rad, P_BITS)
    v = float_to_uint(velocity_rad_s, r.v_min_rad_s, r.v_max_rad_s, V_BITS)
    kp = float_to_uint(kp_nm_rad, r.kp_min_nm_rad, r.kp_max_nm_rad, KP_BITS)
    kd = float_to_uint(kd_nm_s_rad, r.kd_min_nm_s_rad, r.kd_max_nm_s_rad, KD_BITS)
    t = float_to_uint(torque_nm, r.t_min_nm, r.t_max_nm, T_BITS)
    if p == 0xFFFF and v == 0xFFF and kp == 0xFFF and kd == 0xFFF and t in _SPECIAL_TORQUE_CODES:
        t = min(_SPECIAL_TORQUE_CODES) - 1
    return bytes(
        (
            p >> 8,
            p & 0xFF,
            v >> 4,
            ((v & 0xF) << 4) | (kp >> 8),
            kp & 0xFF,
            kd >> 4,
            ((kd & 0xF) << 4) | (t >> 8),
            t & 0xFF,
        )
    )


def unpack_command(ranges: MotorRanges, data: bytes | bytearray) -> MitCommand:
    """Decode an 8-byte command frame (what the firmware does on reception).

    Special frames are not recognised here: compare with :data:`ENTER_MOTOR_MODE` etc.
    first.

    Raises:
        MalformedFrameError: Not bytes, or not 8 bytes long.
    """
    b = _as_bytes(data)
    if len(b) != COMMAND_LENGTH:
        raise MalformedFrameError(f"command frame must be {COMMAND_LENGTH} bytes, got {len(b)}")
    r = ranges
    p = (b[0] << 8) | b[1]
    v = (b[2] << 4) | (b[3] >> 4)
    kp = ((b[3] & 0xF) << 8) | b[4]
    kd = (b[5] << 4) | (b[6] >> 4)
    t = ((b[6] & 0xF) << 8) | b[7]
    return MitCommand(
        uint_to_float(p, r.p_min_rad, r.p_max_rad, P_BITS),
        uint_to_float(v, r.v_min_rad_s, r.v_max_rad_s, V_BITS),
        uint_to_float(kp, r.kp_min_nm_rad, r.kp_max_nm_rad, KP_BITS),
        uint_to_float(kd, r.kd_min_nm_s_rad, r.kd_max_nm_s_rad, KD_BITS),
        uint_to_float(t, r.t_min_nm, r.t_max_nm, T_BITS),
    )


def pack_reply(
    ranges: MotorRanges,
    motor_id: int,
    position_rad: float,
    velocity_rad_s: float,
    torque_nm: float,
    temperature_c: float | None = None,
    error_code: int | None = None,
) -> bytes:
    """Encode a reply frame as the firmware sends it.

    Args:
        ranges: Motor model ranges.
        motor_id: Id byte, 0..255.
        position_rad, velocity_rad_s, torque_nm: State; clamped to the ranges.
        temperature_c: Whole degrees Celsius (rounded, clamped to 0..255).
        error_code: Error code byte, 0..255.

    Returns:
        6 bytes when ``temperature_c`` and ``error_code`` are both None, else 8 bytes.

    Raises:
        ValueError: Only one of ``temperature_c`` / ``error_code`` given, a byte value out
            of range, or a non-finite number.
    """
    if not 0 <= motor_id <= 0xFF:
        raise ValueError(f"motor_id must be 0..255, got {motor_id}")
    r = ranges
    p = float_to_uint(position_rad, r.p_min_rad, r.p_max_rad, P_BITS)
    v = float_to_uint(velocity_rad_s, r.v_min_rad_s, r.v_max_rad_s, V_BITS)
    i = float_to_uint(torque_nm, r.t_min_nm, r.t_max_nm, T_BITS)
    head = bytes((motor_id, p >> 8, p & 0xFF, v >> 4, ((v & 0xF) << 4) | (i >> 8), i & 0xFF))
    if temperature_c is None and error_code is None:
        return head
    if temperature_c is None or error_code is None:
        raise ValueError("give both temperature_c and error_code (8-byte reply) or neither")
    if not math.isfinite(temperature_c):
        raise ValueError(f"temperature_c must be finite, got {temperature_c!r}")
    if not 0 <= error_code <= 0xFF:
        raise ValueError(f"error_code must be 0..255, got {error_code}")
    temp = min(TEMPERATURE_MAX_C, max(TEMPERATURE_MIN_C, round(temperature_c)))
    return head + bytes((temp, error_code))


def unpack_reply(ranges: MotorRanges, data: bytes | bytearray) -> MotorReply:
    """Decode a 6- or 8-byte reply frame.

    Raises:
        MalformedFrameError: Not bytes, or a length other than 6 or 8.
    """
    b = _as_bytes(data)
    if len(b) not in (REPLY_LENGTH_SHORT, REPLY_LENGTH_LONG):
        raise MalformedFrameError(f"reply frame must be 6 or 8 bytes, got {len(b)}")
    r = ranges
    p = (b[1] << 8) | b[2]
    v = (b[3] << 4) | (b[4] >> 4)
    i = ((b[4] & 0xF) << 8) | b[5]
    temperature_c = float(b[6]) if len(b) == REPLY_LENGTH_LONG else math.nan
    error_code = b[7] if len(b) == REPLY_LENGTH_LONG else ERROR_NONE
    return MotorReply(
        b[0],
        uint_to_float(p, r.p_min_rad, r.p_max_rad, P_BITS),
        uint_to_float(v, r.v_min_rad_s, r.v_max_rad_s, V_BITS),
        uint_to_float(i, r.t_min_nm, r.t_max_nm, T_BITS),
        temperature_c,
        error_code,
    )
