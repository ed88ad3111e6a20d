"""``orthosis hardware check | zero | profile``: the device's motor without a session.

- ``check``: open the bus, enable the motor with zero torque, show angle, velocity,
  temperature and error code live for ``--seconds``, disable the motor. It never
  applies torque.
- ``zero --pose RAD``: with the leg held at the known joint angle ``RAD``, make the motor
  read zero there (it is silent for about a second) and store the offset in the profile.
- ``profile``: show the device profile; ``--set KEY=VALUE`` changes fields
  (``motor_model``, ``firmware``, ``motor_id``, ``angle_offset_rad``, ``direction``,
  ``torque_scale``).

The profile lives in the device's database (``--db``); the bus is given as for
``orthosis serve`` (``--can-interface``, ``--can-channel``, ``--can-bitrate``,
``--can-option``), or ``--backend can-emulated`` to try it all on the emulated motor.
Run it while no server owns the database: the motor belongs to one process at a time.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from control_core.validation import ParameterError

if TYPE_CHECKING:
    SubParsers = argparse._SubParsersAction[argparse.ArgumentParser]

PROFILE_FIELDS = {
    "motor_model": str,
    "firmware": str,
    "motor_id": int,
    "angle_offset_rad": float,
    "direction": int,
    "torque_scale": float,
}


def add_parser(subparsers: SubParsers) -> argparse.ArgumentParser:
    """Add ``hardware`` with ``check``, ``zero`` and ``profile``."""
    p = subparsers.add_parser("hardware", help="the device's motor: read-only check, zeroing, profile")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--db", type=Path, default=None, help="the device's database (default: ORTHOSIS_DB)")
    common.add_argument("--backend", default="can", choices=("can", "can-emulated"), help="default can")
    common.add_argument("--can-interface", help="python-can interface: socketcan, pcan, kvaser, slcan, gs_usb, ...")
    common.add_argument("--can-channel", help="python-can channel, e.g. can0")
    common.add_argument("--can-bitrate", type=int, help="bit rate (default: python-can's configuration)")
    common.add_argument("--can-option", action="append", default=None, metavar="KEY=VALUE", help="a can.Bus option")
    commands = p.add_subparsers(dest="hardware_command", metavar="COMMAND", required=True)
    check = commands.add_parser("check", parents=[common], help="read the motor with zero torque for a few seconds")
    check.add_argument("--seconds", type=float, default=3.0, help="how long (default 3)")
    check.set_defaults(func=cmd_check)
    zero = commands.add_parser("zero", parents=[common], help="zero the motor with the leg at a known pose")
    zero.add_argument("--pose", type=float, required=True, metavar="RAD", help="the joint angle the leg is held at")
    zero.set_defaults(func=cmd_zero)
    profile = commands.add_parser("profile", parents=[common], help="show or change the device profile")
    profile.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="change a field")
    profile.set_defaults(func=cmd_profile)
    return p


def _store(args: argparse.Namespace) -> Any:
    from sessions.paths import default_db_path
    from sessions.store import SessionStore

    return SessionStore(Path(args.db).expanduser() if args.db else default_db_path())


def _actuator(args: argparse.Namespace, profile: Any) -> Any:
    from control_core.actuators.calibration import BENCH_SUBJECT
    from control_core.actuators.registry import create_actuator
    from orthosis.commands.serve import parse_bus_option

    options: dict[str, Any] = {"plant": BENCH_SUBJECT.plant(), **profile.driver_options()}
    if args.backend == "can":
        for name, key in (("can_interface", "interface"), ("can_channel", "channel"), ("can_bitrate", "bitrate")):
            if getattr(args, name) is not None:
                options[key] = getattr(args, name)
        if args.can_option:
            options["bus_options"] = dict(parse_bus_option(text) for text in args.can_option)
    return create_actuator(args.backend, **options)


def cmd_check(args: argparse.Namespace) -> int:
    """Read the motor live with zero torque."""
    from control_core.actuators.base import ActuatorError
    from control_core.actuators.calibration import CheckReading, hardware_check

    with _store(args) as store:
        profile = store.device_profile()
    print(f"{profile.motor_model} ({profile.firmware} table), id {profile.motor_id}: enabling with zero torque")
    print(f"{'t (s)':>7} {'angle (rad)':>12} {'velocity (rad/s)':>17} {'temp (C)':>9}  error")

    def show(r: CheckReading) -> None:
        if int(r.t_s * 10) != int((r.t_s - 0.0101) * 10) or r.error_code:
            error = f"{r.error_code} {r.error}" if r.error_code else "none"
            print(f"{r.t_s:7.2f} {r.angle_rad:12.4f} {r.velocity_rad_s:17.3f} {r.temperature_c:9.0f}  {error}")

    try:
        readings = hardware_check(_actuator(args, profile), args.seconds, on_reading=show)
    except ActuatorError as exc:
        print(f"error: hardware: {exc}", file=sys.stderr)
        return 1
    fresh = sum(r.fresh for r in readings)
    print(f"motor disabled; {fresh} of {len(readings)} readings fresh")
    return 0


def cmd_zero(args: argparse.Namespace) -> int:
    """Zero the motor at a known pose and store the offset."""
    from control_core.actuators.base import ActuatorError
    from control_core.actuators.calibration import zero_at_pose
    from sessions.storage.values import to_db_time, utc_now

    with _store(args) as store:
        profile = store.device_profile()
        try:
            angle = zero_at_pose(_actuator(args, profile), args.pose)
        except ActuatorError as exc:
            print(f"error: hardware: {exc}", file=sys.stderr)
            return 1
        store.save_device_profile(profile.with_changes(angle_offset_rad=args.pose, zeroed_at=to_db_time(utc_now())))
    print(f"zeroed: the motor reads zero at {args.pose:.4f} rad (read back {angle:.4f} rad); profile saved")
    return 0


def cmd_profile(args: argparse.Namespace) -> int:
    """Show (and change) the profile."""
    changes: dict[str, Any] = {}
    for text in args.set:
        key, sep, value = text.partition("=")
        if not sep:
            raise ParameterError("--set", f"expected KEY=VALUE, got {text!r}")
        if key not in PROFILE_FIELDS:
            raise ParameterError("--set", f"unknown field {key!r}; one of {', '.join(PROFILE_FIELDS)}")
        try:
            changes[key] = PROFILE_FIELDS[key](value)
        except ValueError:
            raise ParameterError(f"--set {key}", f"not a {PROFILE_FIELDS[key].__name__}: {value!r}") from None
    with _store(args) as store:
        profile = store.device_profile()
        if changes:
            profile = store.save_device_profile(profile.with_changes(**changes))
    for key, value in profile.to_dict().items():
        print(f"{key:<17} {value}")
    print(f"{'torque_capacity':<17} {profile.torque_capacity_nm:g} N m at the joint")
    return 0
