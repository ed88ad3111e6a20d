"""Pendulum tests of random legs under the conditions a real orthosis has.

Shared by ``benchmarks/identification.py`` and the tests that inject one condition.

- :func:`random_legs`: subjects drawn around the presets A and B (body mass 49-108 kg,
  height 1.50-1.90 m; A, B, K and q_r each scaled by 0.5-1.5), a share of them
  spastic (the ``spastic`` reflex preset);
- :data:`CONDITIONS`: how each sensor or plant condition is injected into the offline
  session (:func:`~control_core.pendulum.simulate.simulate_pendulum`);
- :func:`recorded_test`: one leg's pendulum test under one condition, as the record the
  server's pipeline (:mod:`sessions.reports.pendulum`) analyses.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from control_core.contract import PERIOD_S
from control_core.pendulum import PendulumProtocol, PendulumSimConfig, feasible_start_angle_rad, simulate_pendulum
from control_core.plant import EncoderParams, PlantParams
from control_core.reflex import RELAXED_REFLEX, SPASTIC_REFLEX, ReflexParams
from control_core.subject import SUBJECT_PRESETS, SubjectParams
from sessions.reports.pendulum import PendulumRecord

AK_COUNTS_PER_REV = 16470
"""Counts per joint revolution of an AK80-9's reported position (0.38 mrad)."""

NOISE_RAD = 0.0005
"""Standard deviation of the angle noise of the noisy conditions (before quantisation)."""


@dataclass(frozen=True)
class Condition:
    """What a condition changes in the offline session.

    Attributes:
        counts_per_rev: The encoder's counts per joint revolution.
        noise_rad: Angle noise (standard deviation) before quantisation.
        delay_ticks: Actuator delay, drawn per leg from this range (inclusive).
        stick_slip: Stick-slip (Karnopp) friction in the true leg.
    """

    counts_per_rev: int = EncoderParams().counts_per_rev
    noise_rad: float = 0.0
    delay_ticks: tuple[int, int] = (0, 0)
    stick_slip: bool = False


CONDITIONS: dict[str, Condition] = {
    "clean": Condition(),
    "quantised": Condition(counts_per_rev=AK_COUNTS_PER_REV),
    "noise": Condition(noise_rad=NOISE_RAD),
    "delay": Condition(delay_ticks=(1, 2)),
    "friction": Condition(stick_slip=True),
    "realistic": Condition(counts_per_rev=AK_COUNTS_PER_REV, noise_rad=NOISE_RAD, delay_ticks=(1, 2), stick_slip=True),
}
"""The conditions by name; ``realistic`` is all of them together."""


@dataclass(frozen=True)
class Leg:
    """One random subject: its true leg, the model the test starts from, its reflex.

    Attributes:
        subject: The subject as the controller knows it (anthropometric defaults).
        plant: The true leg.
        reflex: The true stretch reflex (none for a relaxed leg).
        start_angle_rad: The protocol's start, lowered where holding it needs too much torque.
        seed: Seed of this leg's noise and delay draws.
    """

    subject: SubjectParams
    plant: PlantParams
    reflex: ReflexParams
    start_angle_rad: float
    seed: int

    @property
    def spastic(self) -> bool:
        return self.reflex.gain_nm_s_rad > 0.0


def random_legs(n: int, seed: int, spastic_share: float = 1.0 / 3.0) -> list[Leg]:
    """``n`` legs drawn around the presets A and B (see the module docstring)."""
    rng = np.random.default_rng(seed)
    n_spastic = round(n * spastic_share)
    spastic = set(rng.choice(n, size=n_spastic, replace=False).tolist()) if n_spastic else set()
    legs = []
    for i in range(n):
        preset = SUBJECT_PRESETS["A" if rng.random() < 0.5 else "B"]
        scale = rng.uniform(0.5, 1.5, size=4)
        truth = SubjectParams(
            code=f"L{i:02d}",
            body_mass_kg=float(rng.uniform(49.0, 108.0)),
            height_m=float(rng.uniform(1.50, 1.90)),
            coulomb_nm=preset.coulomb_nm * float(scale[0]),
            viscous_nm_s_rad=preset.viscous_nm_s_rad * float(scale[1]),
            stiffness_nm_rad=preset.stiffness_nm_rad * float(scale[2]),
            rest_angle_rad=max(-math.pi, preset.rest_angle_rad * float(scale[3])),
        )
        plant = truth.plant()
        model = SubjectParams(code=truth.code, body_mass_kg=truth.body_mass_kg, height_m=truth.height_m)
        start = feasible_start_angle_rad(
            PendulumProtocol(), plant.gravity_torque_nm, plant.stiffness_nm_rad, plant.rest_angle_rad, 18.0
        )
        reflex = SPASTIC_REFLEX if i in spastic else RELAXED_REFLEX
        legs.append(Leg(model, plant, reflex, start, seed=int(rng.integers(2**31))))
    return legs


def protocol_for(leg: Leg, trials: int = 3) -> PendulumProtocol:
    """The protocol of a leg's test: its start angle, swings allowed down to -2.9 rad."""
    return PendulumProtocol(start_angle_rad=leg.start_angle_rad, swing_min_rad=-2.9, trials=trials)


def recorded_test(leg: Leg, condition: Condition, trials: int = 3) -> tuple[PendulumRecord, dict[str, Any]]:
    """The leg's test under ``condition``: the record and what happened (outcome, delay).

    Raises:
        RuntimeError: The session did not complete (its reason).
    """
    rng = np.random.default_rng(leg.seed)
    lo, hi = condition.delay_ticks
    delay = int(rng.integers(lo, hi + 1))
    plant = replace(leg.plant, stick_slip=condition.stick_slip)
    protocol = protocol_for(leg, trials)
    config = PendulumSimConfig(
        plant=plant,
        model=leg.subject.plant(),
        encoder=EncoderParams(counts_per_rev=condition.counts_per_rev),
        reflex=leg.reflex,
        noise_rad=condition.noise_rad,
        actuator_delay_ticks=delay,
        seed=leg.seed,
    )
    rec = simulate_pendulum(protocol, config)
    if rec.outcome != "completed":
        raise RuntimeError(f"session {rec.outcome}: {rec.reason}")
    record = PendulumRecord(
        config={"pendulum": protocol.to_dict(), "period_s": PERIOD_S, "subject": leg.subject.to_dict()},
        columns=rec.columns,
    )
    return record, {"delay_ticks": delay, "samples": len(rec)}
