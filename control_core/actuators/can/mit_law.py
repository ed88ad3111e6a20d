"""What an AK motor does with a MIT-mode command: its own PD law, in its own units."""

from __future__ import annotations

from control_core.actuators.can.codec import MitCommand, MotorRanges


def mit_field_nm(cmd: MitCommand, position_rad: float, velocity_rad_s: float, ranges: MotorRanges) -> float:
    """The torque field for ``cmd`` at the motor's ``position_rad`` and ``velocity_rad_s``.

    ``kp (p_des - p) + kd (v_des - v) + t_ff``, held to the model's torque range.
    """
    field = cmd.kp_nm_rad * (cmd.position_rad - position_rad)
    field += cmd.kd_nm_s_rad * (cmd.velocity_rad_s - velocity_rad_s) + cmd.torque_nm
    return min(max(field, ranges.t_min_nm), ranges.t_max_nm)
