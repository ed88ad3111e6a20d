"""Subject and plant parameters of the shank-orthosis system.

The paper (Ding et al., "Robust and Safe Control of a Knee Joint Orthosis") gives the
model but no numbers. Inertia and gravity torque are derived here from body mass and
height with Winter's anthropometric table (Biomechanics and Motor Control of Human
Movement): the leg+foot segment has mass 0.061 M, shank length is 0.246 H, its centre of
mass lies 0.606 of that length from the knee and its radius of gyration about the knee is
0.735 of it. So ``J_s = 0.061 M (0.735 L)^2`` and ``tau_g,s = 0.061 M g (0.606 L)``; the
orthosis adds its own ``J_o`` and ``m_o l_o g``.

Coulomb friction A, viscous friction B, stiffness K and rest angle q_r cannot be
derived: the defaults below are assumptions of plausible order (0.3 N m, 1 N m s/rad,
2-4 N m/rad, q_r near the hanging position). Subject B is given stiffer, more viscous
passive tissue than A so that fixed-gain controllers degrade on B, as in the paper's
Table II. Every field can be overridden (a therapist's or an identification's values).

Angle convention (seated): q = -pi/2 is the shank hanging straight down, q = 0 is the
shank horizontal (full extension); gravity torque is largest at q = 0.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from control_core.plant import PlantParams, resting_angle_rad
from control_core.validation import (
    ParameterError,
    require_ordered,
    require_positive,
    require_range,
)

GRAVITY_M_S2 = 9.81
LEG_FOOT_MASS_FRACTION = 0.061
SHANK_LENGTH_FRACTION = 0.246
SHANK_COM_FRACTION = 0.606
SHANK_GYRATION_FRACTION = 0.735


BODY_MASS_RANGE_KG: tuple[float, float] = (10.0, 250.0)
HEIGHT_RANGE_M: tuple[float, float] = (0.8, 2.5)

SUBJECT_FIELD_RANGES: dict[str, tuple[float, float]] = {
    "body_mass_kg": BODY_MASS_RANGE_KG,
    "height_m": HEIGHT_RANGE_M,
    "orthosis_mass_kg": (0.0, 5.0),
    "orthosis_com_m": (0.0, 0.5),
    "orthosis_inertia_kgm2": (0.0, 0.5),
    "coulomb_nm": (0.0, 3.0),
    "viscous_nm_s_rad": (0.0, 10.0),
    "stiffness_nm_rad": (0.0, 50.0),
    "rest_angle_rad": (-math.pi, math.pi),
    "inertia_override_kgm2": (0.02, 1.0),
    "gravity_torque_override_nm": (0.0, 50.0),
    "rom_min_rad": (-math.pi, math.pi),
    "rom_max_rad": (-math.pi, math.pi),
    "velocity_limit_rad_s": (0.1, 30.0),
    "torque_limit_nm": (0.1, 100.0),
    "rest_posture_rad": (-math.pi, math.pi),
}
"""Closed interval allowed for each numeric subject field (SI units).

The one definition of these bounds: the request schemas, the store and the page use it.
They are what a shank with an orthosis can have (an adult's shank and foot: J about
0.03-0.08 kg m^2, tau_g 5-20 N m; an orthosis' shank part: up to a few kg and 0.5 kg m^2;
joint friction and passive stiffness of a few N m and tens of N m/rad).
Within them the subject must also pass
:func:`check_simulation_stable` (a light leg with heavy friction would make the
simulated leg diverge).
"""

SIMULATION_SUBSTEP_S = 0.00025
"""The simulated leg's integration step: four sub-steps of the 1 kHz loop."""


def check_simulation_stable(plant: PlantParams, field: str, substep_s: float = SIMULATION_SUBSTEP_S) -> None:
    """Refuse a plant the simulated leg's integrator cannot follow.

    Semi-implicit Euler on ``J q'' = -c q' - k q`` is stable for ``h c / J < 2`` and
    ``h^2 k / J < 4 - 2 h c / J``; the check asks for half of that (``h c / J <= 1`` and
    ``h^2 k / J <= 1``) with the steepest slopes of the model: ``c = B + A / eps`` (the
    smoothed Coulomb friction at rest) and ``k = K + tau_g``.

    Raises:
        ParameterError: At ``field`` (the inertia to raise), with the smallest J allowed.
    """
    damping = plant.viscous_nm_s_rad + plant.coulomb_nm / plant.coulomb_smoothing_rad_s
    stiffness = plant.stiffness_nm_rad + plant.gravity_torque_nm
    needed_kgm2 = max(substep_s * damping, substep_s**2 * stiffness)
    if plant.inertia_kgm2 < needed_kgm2:
        raise ParameterError(
            field,
            f"J = {plant.inertia_kgm2:.4g} kg m^2 is too light for this friction and stiffness "
            f"(the simulated leg would diverge): J must be at least {needed_kgm2:.3g} kg m^2, "
            "or lower coulomb_nm / viscous_nm_s_rad",
        )


OPTIONAL_SUBJECT_FIELDS = frozenset({"inertia_override_kgm2", "gravity_torque_override_nm", "rest_posture_rad"})
"""Fields that may be None (the derived value is used)."""


@dataclass(frozen=True, slots=True)
class SubjectParams:
    """A subject wearing the orthosis: anthropometry, orthosis and limits.

    Attributes:
        code: Pseudonymous subject code (never a name).
        body_mass_kg: Body mass M.
        height_m: Body height H.
        orthosis_mass_kg: m_o, moving mass of the orthosis' shank part.
        orthosis_com_m: l_o, distance of that mass from the knee axis.
        orthosis_inertia_kgm2: J_o about the knee axis.
        coulomb_nm, viscous_nm_s_rad, stiffness_nm_rad, rest_angle_rad: A, B, K, q_r.
        inertia_override_kgm2: Replaces the derived J when set.
        gravity_torque_override_nm: Replaces the derived tau_g when set.
        rom_min_rad, rom_max_rad: Range of motion allowed for this subject.
        velocity_limit_rad_s: Largest joint speed a trajectory may ask for.
        torque_limit_nm: Actuator saturation.
        rest_posture_rad: Where an exercise brings the leg before releasing it; None:
            the model's passive resting angle (see :meth:`resting_posture_rad`).
    """

    code: str
    body_mass_kg: float
    height_m: float
    orthosis_mass_kg: float = 1.0
    orthosis_com_m: float = 0.15
    orthosis_inertia_kgm2: float = 0.03
    coulomb_nm: float = 0.3
    viscous_nm_s_rad: float = 1.0
    stiffness_nm_rad: float = 2.0
    rest_angle_rad: float = -1.4
    inertia_override_kgm2: float | None = None
    gravity_torque_override_nm: float | None = None
    rom_min_rad: float = -1.75
    rom_max_rad: float = 0.05
    velocity_limit_rad_s: float = 6.0
    torque_limit_nm: float = 18.0
    rest_posture_rad: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.code, str) or not self.code.strip():
            raise ParameterError("code", "must be a non-empty pseudonymous code")
        for name, (lo, hi) in SUBJECT_FIELD_RANGES.items():
            value = getattr(self, name)
            if value is not None or name not in OPTIONAL_SUBJECT_FIELDS:
                require_range(name, value, lo, hi)
        if self.inertia_override_kgm2 is not None:
            require_positive("inertia_override_kgm2", self.inertia_override_kgm2)
        require_ordered("rom", self.rom_min_rad, self.rom_max_rad)
        require_positive("velocity_limit_rad_s", self.velocity_limit_rad_s)
        require_positive("torque_limit_nm", self.torque_limit_nm)
        inertia_field = "inertia_override_kgm2" if self.inertia_override_kgm2 is not None else "orthosis_inertia_kgm2"
        check_simulation_stable(self.plant(), inertia_field)

    @property
    def shank_length_m(self) -> float:
        """Knee-to-ankle length from Winter's table."""
        return SHANK_LENGTH_FRACTION * self.height_m

    def derived_inertia_kgm2(self) -> float:
        """J = J_s + J_o with J_s = 0.061 M (0.735 L)^2."""
        length_m = self.shank_length_m
        shank = LEG_FOOT_MASS_FRACTION * self.body_mass_kg * (SHANK_GYRATION_FRACTION * length_m) ** 2
        return shank + self.orthosis_inertia_kgm2

    def derived_gravity_torque_nm(self) -> float:
        """tau_g = (m_s l_s + m_o l_o) g with m_s = 0.061 M and l_s = 0.606 L."""
        shank = LEG_FOOT_MASS_FRACTION * self.body_mass_kg * SHANK_COM_FRACTION * self.shank_length_m
        return (shank + self.orthosis_mass_kg * self.orthosis_com_m) * GRAVITY_M_S2

    def plant(self, **overrides: Any) -> PlantParams:
        """The plant of this subject (eq. 1), with optional field overrides."""
        inertia = self.inertia_override_kgm2 or self.derived_inertia_kgm2()
        gravity = self.gravity_torque_override_nm
        if gravity is None:
            gravity = self.derived_gravity_torque_nm()
        base = PlantParams(
            inertia_kgm2=inertia,
            gravity_torque_nm=gravity,
            coulomb_nm=self.coulomb_nm,
            viscous_nm_s_rad=self.viscous_nm_s_rad,
            stiffness_nm_rad=self.stiffness_nm_rad,
            rest_angle_rad=self.rest_angle_rad,
            torque_limit_nm=self.torque_limit_nm,
        )
        return replace(base, **overrides) if overrides else base

    def with_overrides(self, **overrides: Any) -> SubjectParams:
        """A copy with some fields replaced (validated again)."""
        known = {f.name for f in fields(self)}
        unknown = sorted(set(overrides) - known)
        if unknown:
            raise ParameterError(unknown[0], "is not a subject parameter")
        return replace(self, **overrides)

    def resting_posture_rad(self, margin_rad: float = 0.05) -> float:
        """The posture an exercise ends in: the given one, else where the relaxed leg hangs.

        Kept ``margin_rad`` inside the range of motion.
        """
        posture = self.rest_posture_rad
        if posture is None:
            posture = resting_angle_rad(self.plant())
        lo = self.rom_min_rad + margin_rad
        hi = self.rom_max_rad - margin_rad
        return min(max(posture, lo), hi) if lo < hi else 0.5 * (self.rom_min_rad + self.rom_max_rad)

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form of the parameters."""
        return asdict(self)


TYPICAL_ADULT = SubjectParams(code="typical", body_mass_kg=70.0, height_m=1.75)
"""A 70 kg, 175 cm adult with the default model: the leg of a bench check, of a preview
without a patient, and what a stored patient's overrides are compared against."""

SUBJECT_PRESETS: dict[str, SubjectParams] = {
    "A": SubjectParams(code="A", body_mass_kg=58.0, height_m=1.72),
    "B": SubjectParams(
        code="B",
        body_mass_kg=63.0,
        height_m=1.80,
        coulomb_nm=0.45,
        viscous_nm_s_rad=1.6,
        stiffness_nm_rad=4.0,
        rest_angle_rad=-1.3,
    ),
}
"""The paper's two subjects (Table I): A 58 kg, 172 cm; B 63 kg, 180 cm.

B's friction, viscosity and stiffness (assumed, not measured) are higher than A's.
"""


def subject_preset(name: str) -> SubjectParams:
    """Return the preset subject ``name`` ("A" or "B")."""
    try:
        return SUBJECT_PRESETS[name]
    except KeyError:
        raise ParameterError("subject", f"unknown preset {name!r}; known: A, B") from None
