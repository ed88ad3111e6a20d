"""Parameter distributions of a sweep, and the domains they must stay in.

Each distribution maps a point u of the unit interval to a value (its inverse CDF), so
Monte Carlo draws and a Saltelli design are both turned into parameter values the same
way. A normal distribution is truncated to its parameter's domain.

Checking a distribution needs only the standard library (the server checks a sweep in
its own process); drawing from one imports scipy.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from control_core.validation import ParameterError

FloatArray = npt.NDArray[np.float64]
KINDS: tuple[str, ...] = ("constant", "uniform", "normal", "lognormal")
MAX_MASS_OUTSIDE = 0.01
"""Largest share of a normal distribution's mass allowed outside the parameter's domain."""


@dataclass(frozen=True, slots=True)
class Domain:
    """Values a parameter may take: [lo, hi], the lower end excluded when ``lo_open``."""

    lo: float
    hi: float
    lo_open: bool = False
    integer: bool = False

    def contains(self, value: float) -> bool:
        """Whether ``value`` lies in the domain."""
        above = value > self.lo if self.lo_open else value >= self.lo
        return math.isfinite(value) and above and value <= self.hi

    def describe(self) -> str:
        """The domain as an interval, e.g. ``(0, inf]``."""
        return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}]"


@dataclass(frozen=True, slots=True)
class Distribution:
    """A distribution of one parameter.

    Attributes:
        kind: ``constant`` (value), ``uniform`` (min, max), ``normal`` (mean, sigma,
            truncated to the domain) or ``lognormal`` (median, sigma of the logarithm).
        a: value, min, mean or median.
        b: max or sigma (unused for constant).
    """

    kind: str
    a: float
    b: float = 0.0

    @property
    def varies(self) -> bool:
        """False for a constant (not a factor of the design)."""
        return self.kind != "constant"

    def ppf(self, u: FloatArray, domain: Domain) -> FloatArray:
        """Values at unit-interval points ``u`` (inverse CDF)."""
        from scipy.special import ndtr, ndtri

        u = np.clip(u, 1e-12, 1.0 - 1e-12)
        if self.kind == "constant":
            return np.full(u.shape, self.a)
        if self.kind == "uniform":
            return self.a + (self.b - self.a) * u
        if self.kind == "lognormal":
            return np.asarray(self.a * np.exp(self.b * ndtri(u)), dtype=np.float64)
        lo = ndtr((domain.lo - self.a) / self.b) if math.isfinite(domain.lo) else 0.0
        hi = ndtr((domain.hi - self.a) / self.b) if math.isfinite(domain.hi) else 1.0
        x = self.a + self.b * ndtri(lo + (hi - lo) * u)
        return np.asarray(np.clip(x, np.nextafter(domain.lo, math.inf) if domain.lo_open else domain.lo, domain.hi))

    def describe(self) -> str:
        """Short text, e.g. ``uniform(0.3, 0.5)``."""
        if self.kind == "constant":
            return f"{self.a:g}"
        names = {"uniform": ("min", "max"), "normal": ("mean", "sigma"), "lognormal": ("median", "sigma")}[self.kind]
        return f"{self.kind}({names[0]} {self.a:g}, {names[1]} {self.b:g})"


def _number(field: str, table: dict[str, Any], key: str) -> float:
    if key not in table:
        raise ParameterError(field, f"needs '{key}'")
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ParameterError(f"{field}.{key}", f"must be a finite number, got {value!r}")
    return float(value)


def parse_distribution(field: str, spec: Any, domain: Domain) -> Distribution:
    """A distribution from its TOML form (a number is a constant), checked against ``domain``."""
    if isinstance(spec, int | float) and not isinstance(spec, bool):
        spec = {"dist": "constant", "value": spec}
    if not isinstance(spec, dict):
        raise ParameterError(field, f"must be a number or a table with 'dist', got {spec!r}")
    kind = spec.get("dist")
    if kind not in KINDS:
        raise ParameterError(f"{field}.dist", f"unknown distribution {kind!r}; known: {', '.join(KINDS)}")
    allowed = {"constant": {"value"}, "uniform": {"min", "max"}, "normal": {"mean", "sigma"}}
    allowed["lognormal"] = {"median", "sigma"}
    extra = sorted(set(spec) - allowed[kind] - {"dist"})
    if extra:
        raise ParameterError(
            f"{field}.{extra[0]}", f"is not a parameter of {kind}; it takes {', '.join(sorted(allowed[kind]))}"
        )
    if kind == "constant":
        dist = Distribution(kind, _number(field, spec, "value"))
    elif kind == "uniform":
        dist = Distribution(kind, _number(field, spec, "min"), _number(field, spec, "max"))
        if not dist.a < dist.b:
            raise ParameterError(field, f"min ({dist.a:g}) must be below max ({dist.b:g})")
    else:
        centre = "mean" if kind == "normal" else "median"
        dist = Distribution(kind, _number(field, spec, centre), _number(field, spec, "sigma"))
        if dist.b <= 0:
            raise ParameterError(f"{field}.sigma", f"must be positive, got {dist.b:g}")
    check_domain(field, dist, domain)
    return dist


def check_domain(field: str, dist: Distribution, domain: Domain) -> None:
    """Refuse a distribution that puts values outside the parameter's domain."""
    where = f"outside the parameter's domain {domain.describe()}"
    if dist.kind == "constant" and not domain.contains(dist.a):
        raise ParameterError(field, f"value {dist.a:g} is {where}")
    if dist.kind == "uniform":
        for end, value in (("min", dist.a), ("max", dist.b)):
            if not domain.contains(value):
                raise ParameterError(field, f"{end} {value:g} is {where}")
    if dist.kind == "lognormal":
        if dist.a <= 0:
            raise ParameterError(f"{field}.median", f"must be positive, got {dist.a:g}")
        if domain.lo < 0 or dist.a > domain.hi:
            raise ParameterError(
                field, f"a lognormal distribution (positive values) does not fit the domain {domain.describe()}"
            )
    if dist.kind == "normal":
        if not domain.contains(dist.a):
            raise ParameterError(field, f"mean {dist.a:g} is {where}")
        normal = statistics.NormalDist(dist.a, dist.b)
        lo = normal.cdf(domain.lo) if math.isfinite(domain.lo) else 0.0
        hi = normal.cdf(domain.hi) if math.isfinite(domain.hi) else 1.0
        outside = lo + 1.0 - hi
        if outside > MAX_MASS_OUTSIDE:
            raise ParameterError(
                field,
                f"normal(mean {dist.a:g}, sigma {dist.b:g}) puts {outside:.1%} of its mass {where} "
                f"(at most {MAX_MASS_OUTSIDE:.0%}); use a smaller sigma, a uniform or a lognormal distribution",
            )
