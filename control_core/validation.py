"""Field checks shared by the parameter dataclasses.

Every check raises :class:`ParameterError` naming the field and the reason, so a CLI or
an HTTP layer can show it as it is.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from typing import Any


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


@dataclasses.dataclass(frozen=True)
class Domain:
    """The values a parameter may take: from ``lo`` to ``hi`` (``lo`` itself excluded when ``lo_open``).

    Declared on a dataclass field (``field(default=..., metadata=Domain(...).metadata())``)
    and checked by :func:`check_domains`; the HTTP schemas take their bounds from it.
    """

    lo: float
    hi: float = math.inf
    lo_open: bool = False

    def check(self, field: str, value: float) -> None:
        """Refuse a value outside the domain (and any non-finite one)."""
        require_finite(field, value)
        if value < self.lo or (self.lo_open and value == self.lo):
            bound = f"above {self.lo}" if self.lo_open else f"at least {self.lo}"
            raise ParameterError(field, f"must be {bound}, got {value!r}")
        if value > self.hi:
            raise ParameterError(field, f"must be at most {self.hi}, got {value!r}")

    def metadata(self) -> dict[str, Any]:
        """The field metadata that declares this domain."""
        return {"domain": self}


def domains(cls: type) -> Mapping[str, Domain]:
    """The domains declared on a dataclass's fields, by field name."""
    return {f.name: f.metadata["domain"] for f in dataclasses.fields(cls) if "domain" in f.metadata}


def check_domains(instance: Any) -> None:
    """Check every field of a dataclass instance that declares a domain."""
    for name, domain in domains(type(instance)).items():
        domain.check(name, getattr(instance, name))
