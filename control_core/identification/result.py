"""The identified model: values, standard errors, fit quality and where the scale came from."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

from control_core.identification.intervals import uncertainty_flags
from control_core.identification.model import FRICTION_MODELS, PARAM_NAMES, PARAM_UNITS, REFLEX_NAMES, reflex_with
from control_core.plant import PlantParams
from control_core.reflex import ReflexParams
from control_core.validation import ParameterError

SCALE_SOURCES: tuple[str, ...] = ("known-torque segment", "tracking session", "anthropometric J")
"""Where the scale of the model (its J) came from.

A free swing with zero torque fixes every term of eq. 1 only relative to J: the scale
comes from a segment with known torque (the hold before a release), from a
recorded tracking session with torque, or from an anthropometric J held fixed.
"""

_PLANT_FIELDS = {
    "J": "inertia_kgm2",
    "tau_g": "gravity_torque_nm",
    "A": "coulomb_nm",
    "B": "viscous_nm_s_rad",
    "K": "stiffness_nm_rad",
    "q_r": "rest_angle_rad",
}


@dataclass(frozen=True)
class IdentificationResult:
    """An identified model of eq. 1.

    Attributes:
        params: ``J, tau_g, A, B, K, q_r`` (SI) and, when fitted, ``reflex_gain`` and
            ``reflex_threshold``.
        std_errors: Standard error of each value (None for a value held fixed, such as
            an anthropometric J, or when only the regression ran).
        vaf_percent: Variance of the measured free-swing angle accounted for by the
            simulated model (of every fitted sample when there is no free swing).
        scale_source: One of :data:`SCALE_SOURCES`.
        n_samples: Samples compared in the fit.
        regression: The first (linear regression) estimate.
        rms_error_rad: Root-mean-square simulation error.
        n_segments: Segments used (free swings plus scale segments).
        nfev: Model evaluations of the refinement (0: regression only).
        fit_time_s: Wall-clock time of the identification.
        release_start_velocities_rad_s: Fitted velocity at the release of each free
            swing, in the order given (empty when only the regression ran).
        actuator_delay_ticks: Ticks between writing a torque and its acting that the fit
            assumed.
        delay_estimated: True when that delay was not told but estimated (the best of
            those tried).
        friction_model: The model's friction near rest of the fit that was kept
            (:data:`~control_core.identification.model.FRICTION_MODELS`); when both were
            fitted, the standard errors include the distance to the other fits' values
            (:func:`~control_core.identification.fit.refine_friction`).
    """

    params: dict[str, float]
    std_errors: dict[str, float | None]
    vaf_percent: float
    scale_source: str
    n_samples: int
    regression: dict[str, float] = field(default_factory=dict)
    rms_error_rad: float = math.nan
    n_segments: int = 0
    nfev: int = 0
    fit_time_s: float = 0.0
    release_start_velocities_rad_s: tuple[float, ...] = ()
    actuator_delay_ticks: int = 0
    delay_estimated: bool = False
    friction_model: str = "smooth"

    def __post_init__(self) -> None:
        if self.friction_model not in FRICTION_MODELS:
            raise ParameterError(
                "friction_model", f"must be one of {', '.join(FRICTION_MODELS)}, got {self.friction_model!r}"
            )
        if self.scale_source not in SCALE_SOURCES:
            raise ParameterError(
                "scale_source", f"must be one of {', '.join(SCALE_SOURCES)}, got {self.scale_source!r}"
            )
        missing = [n for n in PARAM_NAMES if n not in self.params]
        if missing:
            raise ParameterError("params", f"missing {', '.join(missing)}")

    @property
    def flags(self) -> list[str]:
        """What a reader must know before trusting the values (:func:`uncertainty_flags`)."""
        return uncertainty_flags(self.params, self.std_errors)

    @property
    def has_reflex(self) -> bool:
        """True when the reflex gain and threshold were fitted."""
        return all(n in self.params for n in REFLEX_NAMES)

    def plant(self, base: PlantParams) -> PlantParams:
        """``base`` with the identified J, tau_g, A, B, K, q_r (validated)."""
        changes: dict[str, Any] = {_PLANT_FIELDS[n]: self.params[n] for n in PARAM_NAMES}
        return replace(base, **changes)

    def reflex(self, base: ReflexParams) -> ReflexParams | None:
        """``base`` with the fitted gain and threshold, or None when not fitted."""
        if not self.has_reflex:
            return None
        return reflex_with(base, self.params["reflex_gain"], self.params["reflex_threshold"])

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form (units per parameter under ``units``)."""
        return {
            "params": dict(self.params),
            "std_errors": dict(self.std_errors),
            "flags": self.flags,
            "units": {n: PARAM_UNITS[n] for n in self.params},
            "vaf_percent": self.vaf_percent,
            "scale_source": self.scale_source,
            "n_samples": self.n_samples,
            "regression": dict(self.regression),
            "rms_error_rad": self.rms_error_rad,
            "n_segments": self.n_segments,
            "nfev": self.nfev,
            "fit_time_s": self.fit_time_s,
            "release_start_velocities_rad_s": list(self.release_start_velocities_rad_s),
            "actuator_delay_ticks": self.actuator_delay_ticks,
            "delay_estimated": self.delay_estimated,
            "friction_model": self.friction_model,
        }
