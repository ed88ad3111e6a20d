"""Subjects: pseudonymous code, anthropometry, plant overrides."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, Field

from control_core.subject import BODY_MASS_RANGE_KG, HEIGHT_RANGE_M, SUBJECT_FIELD_RANGES
from server.schemas.common import Body, Finite


def _bounded(name: str) -> Any:
    """An optional field within the subject's range for ``name`` (``control_core.subject``)."""
    lo, hi = SUBJECT_FIELD_RANGES[name]
    return Field(None, ge=lo, le=hi)


CODE_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,31}$"
"""A pseudonymous code: letters, digits, ``_ . -``, up to 32 characters (no names)."""

Side = Literal["", "left", "right", "both"]
"""The affected side ('' when not given)."""


class PlantOverrides(Body):
    """Subject parameters that replace the derived or default values (all optional)."""

    orthosis_mass_kg: Finite | None = _bounded("orthosis_mass_kg")
    orthosis_com_m: Finite | None = _bounded("orthosis_com_m")
    orthosis_inertia_kgm2: Finite | None = _bounded("orthosis_inertia_kgm2")
    coulomb_nm: Finite | None = _bounded("coulomb_nm")
    viscous_nm_s_rad: Finite | None = _bounded("viscous_nm_s_rad")
    stiffness_nm_rad: Finite | None = _bounded("stiffness_nm_rad")
    rest_angle_rad: Finite | None = _bounded("rest_angle_rad")
    inertia_override_kgm2: Finite | None = _bounded("inertia_override_kgm2")
    gravity_torque_override_nm: Finite | None = _bounded("gravity_torque_override_nm")
    rom_min_rad: Finite | None = _bounded("rom_min_rad")
    rom_max_rad: Finite | None = _bounded("rom_max_rad")
    velocity_limit_rad_s: Finite | None = _bounded("velocity_limit_rad_s")
    torque_limit_nm: Finite | None = _bounded("torque_limit_nm")
    rest_posture_rad: Finite | None = _bounded("rest_posture_rad")


class SubjectCreate(Body):
    """``POST /api/subjects``."""

    code: str = Field(pattern=CODE_PATTERN, description="Pseudonymous code, never a name")
    body_mass_kg: Finite = Field(ge=BODY_MASS_RANGE_KG[0], le=BODY_MASS_RANGE_KG[1])
    height_m: Finite = Field(ge=HEIGHT_RANGE_M[0], le=HEIGHT_RANGE_M[1])
    notes: str = Field("", max_length=2000)
    affected_side: Side = ""
    diagnosis: str = Field("", max_length=500, description="Free text, no names")
    plant_overrides: PlantOverrides = Field(default_factory=lambda: PlantOverrides())


class SubjectPatch(Body):
    """``PATCH /api/subjects/{id}``: any field; ``plant_overrides`` replaces the whole set."""

    code: str | None = Field(None, pattern=CODE_PATTERN)
    body_mass_kg: Finite | None = Field(None, ge=BODY_MASS_RANGE_KG[0], le=BODY_MASS_RANGE_KG[1])
    height_m: Finite | None = Field(None, ge=HEIGHT_RANGE_M[0], le=HEIGHT_RANGE_M[1])
    notes: str | None = Field(None, max_length=2000)
    affected_side: Side | None = None
    diagnosis: str | None = Field(None, max_length=500)
    plant_overrides: PlantOverrides | None = None


class PlantOut(BaseModel):
    """Derived plant of eq. 1 under the paper's symbols (SI units)."""

    J: float
    tau_g: float
    A: float
    B: float
    K: float
    q_r: float


class LimitsOut(BaseModel):
    """The subject's limits used by every session."""

    rom_min_rad: float
    rom_max_rad: float
    velocity_limit_rad_s: float
    torque_limit_nm: float


class LastSessionOut(BaseModel):
    """A patient's latest session."""

    id: int
    started_at: str
    status: str


class SubjectOut(BaseModel):
    """A subject (a patient) as the API returns it."""

    id: int
    uuid: str | None = Field(None, description="Global id: the same on every device and in the clinic database")
    code: str
    body_mass_kg: float | None
    height_m: float | None
    notes: str
    affected_side: str
    diagnosis: str
    last_session: LastSessionOut | None = None
    plant_overrides: dict[str, Any]
    created_at: str | None
    plant: PlantOut | None
    limits: LimitsOut | None
