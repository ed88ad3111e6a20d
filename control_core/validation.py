"""Field checks shared by the parameter dataclasses.

Every check raises :class:`ParameterError` naming the field and the reason, so a CLI or
an HTTP layer can show it as it is.
"""

from __future__ import annotations

import math


class ParameterError(ValueError):
    """A parameter is out of its allowed domain.

    Attributes:
        field: Name of the offending field (dotted for nested values).
        reason: Human-readable reason, without the field name.
    """

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


def require_finite(field: str, value: float) -> None:
    """Refuse NaN and infinities."""
    if not isinstance(value, (int, float)) or isinstance(value, bool):
        raise ParameterError(field, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ParameterError(field, f"must be finite, got {value!r}")


def require_positive(field: str, value: float) -> None:
    """Refuse non-finite, zero and negative values."""
    require_finite(field, value)
    if value <= 0:
        raise ParameterError(field, f"must be positive, got {value!r}")


def require_non_negative(field: str, value: float) -> None:
    """Refuse non-finite and negative values."""
    require_finite(field, value)
    if value < 0:
        raise ParameterError(field, f"must be zero or positive, got {value!r}")


def require_range(field: str, value: float, lo: float, hi: float) -> None:
    """Refuse values outside the closed interval [lo, hi]."""
    require_finite(field, value)
    if not lo <= value <= hi:
        raise ParameterError(field, f"must be within [{lo}, {hi}], got {value!r}")


def require_ordered(field: str, lo: float, hi: float) -> None:
    """Refuse an interval whose lower end is not strictly below its upper end."""
    require_finite(f"{field}.min", lo)
    require_finite(f"{field}.max", hi)
    if not lo < hi:
        raise ParameterError(field, f"min ({lo}) must be below max ({hi})")


def prefixed(prefix: str, err: ParameterError) -> ParameterError:
    """``err`` with ``prefix`` put before its field (``controller`` + ``kp`` -> ``controller.kp``).

    A field already named with the last part of the prefix (``adaptation.kp`` under
    ``controller.adaptation``) does not repeat it.
    """
    parts = [p for p in err.field.split(".") if p]
    head = [p for p in prefix.split(".") if p]
    if head and parts and parts[0] == head[-1]:
        parts = parts[1:]
    return ParameterError(".".join([*head, *parts]), err.reason)
