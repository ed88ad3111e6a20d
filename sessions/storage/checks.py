"""Argument checks of the store's write methods (each raises InvalidValueError)."""

from __future__ import annotations

from importlib import metadata
from typing import Any

from control_core.subject import BODY_MASS_RANGE_KG, HEIGHT_RANGE_M
from sessions.errors import InvalidValueError
from sessions.storage.values import dumps_json


def installed_version() -> str:
    """The installed package version ("unknown" when not installed)."""
    try:
        return metadata.version("knee-orthosis")
    except metadata.PackageNotFoundError:
        return "unknown"


def check_number(name: str, value: float | None, low: float, high: float) -> float | None:
    """None, or a number in ``[low, high]`` as a float."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
        raise InvalidValueError(f"{name} must be a number in [{low}, {high}], got {value!r}")
    return float(value)


def check_code(code: str) -> str:
    """A non-empty subject code of at most 64 characters, stripped."""
    if not isinstance(code, str) or not code.strip():
        raise InvalidValueError("subject code must be a non-empty pseudonymous code")
    code = code.strip()
    if len(code) > 64:
        raise InvalidValueError("subject code must be at most 64 characters")
    return code


def check_overrides(overrides: dict[str, Any] | None) -> str:
    """Plant overrides (a mapping with text keys) as JSON text."""
    overrides = {} if overrides is None else overrides
    if not isinstance(overrides, dict) or not all(isinstance(k, str) for k in overrides):
        raise InvalidValueError("plant_overrides must be a mapping of parameter names to values")
    return dumps_json(overrides)


def check_period(value: Any) -> float:
    """A positive loop period in seconds."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
        raise InvalidValueError(f"period_s must be positive, got {value!r}")
    return float(value)


AFFECTED_SIDES = ("", "left", "right", "both")
"""The affected side of a patient ('' when not given)."""


def check_side(side: str) -> str:
    """A patient's affected side (one of :data:`AFFECTED_SIDES`)."""
    if side not in AFFECTED_SIDES:
        raise InvalidValueError("affected_side is one of left, right, both (or empty)")
    return side


def check_subject(
    code: str,
    body_mass_kg: float | None,
    height_m: float | None,
    plant_overrides: dict[str, Any] | None,
    notes: str,
    affected_side: str,
    diagnosis: str,
) -> dict[str, Any]:
    """A new patient record's fields, checked, in the order of the subjects table (overrides as a mapping)."""
    fields = {
        "code": code,
        "body_mass_kg": body_mass_kg,
        "height_m": height_m,
        "plant_overrides": plant_overrides,
        "notes": notes,
        "affected_side": affected_side,
        "diagnosis": diagnosis,
    }
    return {name: check_subject_field(name, value) for name, value in fields.items()}


def check_subject_field(name: str, value: Any) -> Any:
    """One field of a patient record, checked (``plant_overrides`` as a mapping).

    Raises:
        InvalidValueError: The value is out of its domain, or no such field.
    """
    if name == "code":
        return check_code(value)
    if name == "body_mass_kg":
        return check_number(name, value, *BODY_MASS_RANGE_KG)
    if name == "height_m":
        return check_number(name, value, *HEIGHT_RANGE_M)
    if name == "plant_overrides":
        check_overrides(value)
        return dict(value or {})
    if name == "affected_side":
        return check_side(value)
    if name in ("notes", "diagnosis"):
        return str(value)
    raise InvalidValueError(f"{name} is not a field of a patient record")
