"""Subjects: pseudonymous code, anthropometry, plant overrides."""

from __future__ import annotations

import math
from typing import Any

from pydantic import BaseModel, Field

from server.schemas.common import Body, Finite

CODE_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,31}$"
"""A pseudonymous code: letters, digits, ``_ . -``, up to 32 characters (no names)."""


class PlantOverrides(Body):
    """Subject parameters that replace the derived or default values (all optional)."""

    orthosis_mass_kg: Finite | None = Field(None, ge=0, le=20)
    orthosis_com_m: Finite | None = Field(None, ge=0, le=1)
    orthosis_inertia_kgm2: Finite | None = Field(None, ge=0, le=5)
    coulomb_nm: Finite | None = Field(None, ge=0, le=20)
    viscous_nm_s_rad: Finite | None = Field(None, ge=0, le=50)
    stiffness_nm_rad: Finite | None = Field(None, ge=0, le=200)
    rest_angle_rad: Finite | None = Field(None, ge=-math.pi, le=math.pi)
    inertia_override_kgm2: Finite | None = Field(None, gt=0, le=10)
    gravity_torque_override_nm: Finite | None = Field(None, ge=0, le=100)
    rom_min_rad: Finite | None = Field(None, ge=-math.pi, le=math.pi)
    rom_max_rad: Finite | None = Field(None, ge=-math.pi, le=math.pi)
    velocity_limit_rad_s: Finite | None = Field(None, gt=0, le=30)
    torque_limit_nm: Finite | None = Field(None, gt=0, le=100)


class SubjectCreate(Body):
    """``POST /api/subjects``."""

    code: str = Field(pattern=CODE_PATTERN, description="Pseudonymous code, never a name")
    body_mass_kg: Finite = Field(ge=10, le=250)
    height_m: Finite = Field(ge=0.8, le=2.5)
    notes: str = Field("", max_length=2000)
    plant_overrides: PlantOverrides = Field(default_factory=lambda: PlantOverrides())


class SubjectPatch(Body):
    """``PATCH /api/subjects/{id}``: any field; ``plant_overrides`` replaces the whole set."""

    code: str | None = Field(None, pattern=CODE_PATTERN)
    body_mass_kg: Finite | None = Field(None, ge=10, le=250)
    height_m: Finite | None = Field(None, ge=0.8, le=2.5)
    notes: str | None = Field(None, max_length=2000)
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


class SubjectOut(BaseModel):
    """A subject as the API returns it."""

    id: int
    code: str
    body_mass_kg: float | None
    height_m: float | None
    notes: str
    plant_overrides: dict[str, Any]
    created_at: str | None
    plant: PlantOut | None
    limits: LimitsOut | None
