"""Names, domains and defaults of every parameter a sweep can vary.

Names are dotted: ``plant.<J|tau_g|A|B|K|q_r>`` (paper symbols), ``nonideal.<field>``
(:class:`~control_core.batch.spec.NonIdealities`), ``encoder.<field>``,
``controller.<kp|ki|kd|h_s|force_limit_nm|lambda_kp|lambda_ki|lambda_kd>``,
``trajectory.<centre_rad|amplitude_rad|period_s|switch_time_s|final_rad>`` and
``wearer.max_torque_nm`` (the disturbance test's wearer).
"""

from __future__ import annotations

import math

from control_core.batch import NONIDEALITY_FIELDS
from control_core.controllers import GainLimits, controller_preset
from sweeps.distributions import Domain

PI = math.pi
INF = math.inf

PLANT_FIELDS: dict[str, str] = {
    "J": "inertia_kgm2",
    "tau_g": "gravity_torque_nm",
    "A": "coulomb_nm",
    "B": "viscous_nm_s_rad",
    "K": "stiffness_nm_rad",
    "q_r": "rest_angle_rad",
}
"""Paper symbol -> :class:`~control_core.subject.PlantParams` field."""

PLANT_DOMAINS: dict[str, Domain] = {
    "plant.J": Domain(0.0, 10.0, lo_open=True),
    "plant.tau_g": Domain(0.0, 200.0),
    "plant.A": Domain(0.0, 20.0),
    "plant.B": Domain(0.0, 50.0),
    "plant.K": Domain(0.0, 200.0),
    "plant.q_r": Domain(-PI, PI),
}

NONIDEAL_DOMAINS: dict[str, Domain] = {
    "nonideal.actuator_delay_s": Domain(0.0, 0.01),
    "nonideal.torque_bandwidth_hz": Domain(0.0, 10000.0),
    "nonideal.velocity_noise_rad_s": Domain(0.0, 10.0),
    "nonideal.angle_noise_rad": Domain(0.0, 0.1),
    "nonideal.orthosis_friction_nm": Domain(0.0, 20.0),
    "nonideal.orthosis_breakaway_nm": Domain(0.0, 20.0),
    "nonideal.backlash_rad": Domain(0.0, 0.1),
    "nonideal.can_drop_probability": Domain(0.0, 0.99),
    "nonideal.can_latency_s": Domain(0.0, 0.01),
    "nonideal.can_jitter_s": Domain(0.0, 0.01),
    "nonideal.can_reply_timeout_s": Domain(0.0, 0.01, lo_open=True),
    "nonideal.random_bursts_per_s": Domain(0.0, 20.0),
    "nonideal.random_burst_max_mv": Domain(0.0, 1.0),
    "nonideal.random_burst_width_s": Domain(0.0, 5.0, lo_open=True),
}
assert {n.split(".", 1)[1] for n in NONIDEAL_DOMAINS} == set(NONIDEALITY_FIELDS)

OTHER_DOMAINS: dict[str, Domain] = {
    "encoder.counts_per_rev": Domain(0.0, 2.0**24, integer=True),
    "encoder.velocity_cutoff_hz": Domain(0.0, 10000.0),
    "controller.h_s": Domain(0.0, 10.0, lo_open=True),
    "controller.force_limit_nm": Domain(0.0, 100.0, lo_open=True),
    "controller.lambda_kp": Domain(0.0, 1e8),
    "controller.lambda_ki": Domain(0.0, 1e8),
    "controller.lambda_kd": Domain(0.0, 1e8),
    "trajectory.centre_rad": Domain(-PI, PI),
    "trajectory.amplitude_rad": Domain(0.0, 1.5),
    "trajectory.period_s": Domain(0.0, 100.0, lo_open=True),
    "trajectory.switch_time_s": Domain(0.0, 100.0),
    "trajectory.final_rad": Domain(-PI, PI),
    "wearer.max_torque_nm": Domain(0.0, 100.0),
}


def gain_domains(limits: GainLimits) -> dict[str, Domain]:
    """Domains of the initial gains: the adaptive laws' gain limits."""
    return {
        f"controller.{g}": Domain(getattr(limits, f"{g}_min"), getattr(limits, f"{g}_max")) for g in ("kp", "ki", "kd")
    }


def domains(preset: str) -> dict[str, Domain]:
    """Every known parameter and its domain, for controller preset ``preset``."""
    limits = controller_preset("apsmc", preset).gain_limits
    return {**PLANT_DOMAINS, **NONIDEAL_DOMAINS, **gain_domains(limits), **OTHER_DOMAINS}


def defaults(preset: str) -> dict[str, float]:
    """Values of the non-plant parameters when a sweep does not vary them."""
    from control_core.batch import IDEAL
    from control_core.plant import EncoderParams
    from control_core.trajectories import SafetyStep
    from control_core.wearer import PAPER_DISTURBANCE

    ctrl = controller_preset("apsmc", preset)
    step = SafetyStep()
    enc = EncoderParams()
    out = {f"nonideal.{f}": float(getattr(IDEAL, f)) for f in NONIDEALITY_FIELDS}
    out.update(
        {
            "encoder.counts_per_rev": float(enc.counts_per_rev),
            "encoder.velocity_cutoff_hz": enc.velocity_cutoff_hz,
            "controller.kp": ctrl.kp,
            "controller.ki": ctrl.ki,
            "controller.kd": ctrl.kd,
            "controller.h_s": ctrl.h_s,
            "controller.force_limit_nm": ctrl.force_limit_nm,
            "controller.lambda_kp": ctrl.adaptation.kp,
            "controller.lambda_ki": ctrl.adaptation.ki,
            "controller.lambda_kd": ctrl.adaptation.kd,
            "trajectory.centre_rad": step.centre_rad,
            "trajectory.amplitude_rad": step.amplitude_rad,
            "trajectory.period_s": step.period_s,
            "trajectory.switch_time_s": step.switch_time_s,
            "trajectory.final_rad": step.final_rad,
            "wearer.max_torque_nm": PAPER_DISTURBANCE.max_torque_nm,
        }
    )
    return out


LABELS: dict[str, str] = {
    "plant.J": "Inertia of shank and orthosis J (kg m²)",
    "plant.tau_g": "Gravity torque τg (N·m)",
    "plant.A": "Dry friction A (N·m)",
    "plant.B": "Viscous friction B (N·m·s/rad)",
    "plant.K": "Passive stiffness K (N·m/rad)",
    "plant.q_r": "Rest angle of the stiffness q_r (rad)",
    "nonideal.actuator_delay_s": "Actuator delay (s)",
    "nonideal.torque_bandwidth_hz": "Torque bandwidth of the motor (Hz)",
    "nonideal.velocity_noise_rad_s": "Noise of the measured speed (rad/s)",
    "nonideal.angle_noise_rad": "Noise of the measured angle (rad)",
    "nonideal.orthosis_friction_nm": "Friction of the orthosis (N·m)",
    "nonideal.orthosis_breakaway_nm": "Breakaway friction of the orthosis (N·m)",
    "nonideal.backlash_rad": "Backlash of the gear (rad)",
    "nonideal.can_drop_probability": "Share of CAN replies lost",
    "nonideal.can_latency_s": "CAN reply delay (s)",
    "nonideal.can_jitter_s": "CAN reply jitter (s)",
    "nonideal.can_reply_timeout_s": "CAN reply time-out (s)",
    "nonideal.random_bursts_per_s": "Wearer's random muscle bursts (per s)",
    "nonideal.random_burst_max_mv": "Largest random burst (mV of EMG)",
    "nonideal.random_burst_width_s": "Length of a random burst (s)",
    "encoder.counts_per_rev": "Encoder counts per revolution",
    "encoder.velocity_cutoff_hz": "Speed filter cut-off (Hz; 0: none)",
    "controller.kp": "Initial gain Kp (N·m/rad)",
    "controller.ki": "Initial gain Ki",
    "controller.kd": "Initial gain Kd (N·m·s/rad)",
    "controller.h_s": "Proxy time constant H (s)",
    "controller.force_limit_nm": "Largest assistance torque F (N·m)",
    "controller.lambda_kp": "Adaptation rate of Kp",
    "controller.lambda_ki": "Adaptation rate of Ki",
    "controller.lambda_kd": "Adaptation rate of Kd",
    "trajectory.centre_rad": "Middle of the swing (rad)",
    "trajectory.amplitude_rad": "Swing amplitude (rad)",
    "trajectory.period_s": "One repetition (s)",
    "trajectory.switch_time_s": "Safety step: time of the step (s)",
    "trajectory.final_rad": "Safety step: angle after the step (rad)",
    "wearer.max_torque_nm": "Wearer's push: largest torque (N·m)",
}
"""Each parameter in words, with its unit (the values are SI, as the sweep takes them)."""
