"""Options of the identification (filters, checks, fit), validated."""

from __future__ import annotations

from dataclasses import dataclass, field

from control_core.identification.model import FRICTION_MODELS
from control_core.reflex import ReflexParams
from control_core.validation import ParameterError, require_non_negative, require_positive, require_range

FRICTION_CHOICES: tuple[str, ...] = (*FRICTION_MODELS, "either")
"""Values of :attr:`IdentificationOptions.friction_model`."""


@dataclass(frozen=True, slots=True)
class IdentificationOptions:
    """How the data are checked, filtered and fitted.

    Attributes:
        sg_window_s: Savitzky-Golay window for q' and q'' of the regression.
        sg_polyorder: Savitzky-Golay polynomial order.
        coulomb_smoothing_rad_s: eps of ``tanh(q'/eps)``, the model's sgn(q').
        friction_model: The model's friction near rest, one of :data:`FRICTION_CHOICES`:
            ``smooth`` or ``stick-slip`` (:data:`~control_core.identification.model.FRICTION_MODELS`),
            or ``either``: both are fitted and the fit that follows the recording
            best is kept, with standard errors that include how far the other fits
            lie (:func:`control_core.identification.fit.refine_friction`). A real
            joint sticks short of its rest, which the smooth model can only explain by
            moving K and q_r (K up to 360 % off on random legs), while the stick-slip
            model misfits a joint whose friction is smooth.
        stick_velocity_rad_s: Speed below which the stick-slip model's joint sticks
            while the net torque is within A.
        substeps: Integration steps per sample of the simulation-error model.
        refine: Run the simulation-error refinement (False: regression only).
        max_nfev: Budget of model evaluations of the refinement.
        tracking_window_s: Tracking data are simulated in windows of this length,
            each from the measured state at its start.
        min_release_s: Shortest free swing accepted.
        min_swing_rad: Smallest angle range of a free swing accepted.
        min_reversals: Fewest direction reversals (above ``reversal_threshold_rad``)
            a free swing must show. None: 1 for the passive model (a swing that never
            passes its rest and comes back is refused: an unmodelled reflex braking it
            would be fitted as friction), 0 when the reflex is fitted (a spastic swing
            is often braked before it reverses).
        reversal_threshold_rad: Hysteresis of a direction reversal.
        min_vaf_percent: Smallest variance accounted for accepted.
        max_rms_error_rad: Largest root-mean-square simulation error accepted. The VAF
            alone lets through a fit that misses the recording by centimetres at the
            ankle: a swing's angle varies by a radian, so an encoder slip of 0.05 rad
            still leaves 99.9 %. A leg that follows eq. 1 leaves the sensor's noise
            (0.5 mrad on an AK encoder) and the friction the model smooths (about
            1 mrad with stick-slip friction); 5 mrad is ten times the noise.
        trim_band_rad: A free swing is fitted up to ``trim_margin_s`` after the last
            sample further than this from its final angle (a long quiet tail carries
            no information, only noise and cost).
        trim_margin_s: Quiet time kept after the swing.
        rom_min_rad: Lower range-of-motion (or mechanical) limit of the test; a trace
            that comes within ``rom_margin_rad`` of it was cut short (None: unchecked).
        rom_max_rad: Upper limit, likewise.
        rom_margin_rad: Margin of the limit checks (also from the encoder's +-pi).
        max_dt_jitter: Largest relative deviation of a sample interval from the median.
        fit_reflex: Also fit the gain and threshold of a stretch reflex.
        reflex: Initial reflex guess; its delay and activation time stay fixed.
    """

    sg_window_s: float = 0.051
    sg_polyorder: int = 3
    coulomb_smoothing_rad_s: float = 0.02
    friction_model: str = "either"
    stick_velocity_rad_s: float = 0.005
    substeps: int = 2
    refine: bool = True
    max_nfev: int = 100
    tracking_window_s: float = 2.0
    min_release_s: float = 1.0
    min_swing_rad: float = 0.1
    min_reversals: int | None = None
    reversal_threshold_rad: float = 0.035
    min_vaf_percent: float = 99.0
    max_rms_error_rad: float = 0.005
    trim_band_rad: float = 0.005
    trim_margin_s: float = 0.5
    rom_min_rad: float | None = None
    rom_max_rad: float | None = None
    rom_margin_rad: float = 0.01
    max_dt_jitter: float = 0.01
    fit_reflex: bool = False
    reflex: ReflexParams = field(default_factory=lambda: ReflexParams(gain_nm_s_rad=2.0, threshold_rad_s=0.5))

    @property
    def reversals_required(self) -> int:
        """``min_reversals``, or its default for the model being fitted."""
        if self.min_reversals is not None:
            return self.min_reversals
        return 0 if self.fit_reflex else 1

    def __post_init__(self) -> None:
        require_positive("sg_window_s", self.sg_window_s)
        if isinstance(self.sg_polyorder, bool) or not 2 <= self.sg_polyorder <= 6:
            raise ParameterError("sg_polyorder", f"must be an integer in [2, 6], got {self.sg_polyorder!r}")
        require_positive("coulomb_smoothing_rad_s", self.coulomb_smoothing_rad_s)
        if self.friction_model not in FRICTION_CHOICES:
            raise ParameterError(
                "friction_model", f"must be one of {', '.join(FRICTION_CHOICES)}, got {self.friction_model!r}"
            )
        require_positive("stick_velocity_rad_s", self.stick_velocity_rad_s)
        for name in ("substeps", "max_nfev"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ParameterError(name, f"must be a positive integer, got {value!r}")
        require_positive("tracking_window_s", self.tracking_window_s)
        require_non_negative("min_release_s", self.min_release_s)
        require_non_negative("min_swing_rad", self.min_swing_rad)
        if self.min_reversals is not None and (
            isinstance(self.min_reversals, bool) or not isinstance(self.min_reversals, int) or self.min_reversals < 0
        ):
            raise ParameterError("min_reversals", f"must be a non-negative integer or None, got {self.min_reversals!r}")
        require_positive("reversal_threshold_rad", self.reversal_threshold_rad)
        require_range("min_vaf_percent", self.min_vaf_percent, 0.0, 100.0)
        require_positive("max_rms_error_rad", self.max_rms_error_rad)
        require_positive("trim_band_rad", self.trim_band_rad)
        require_positive("trim_margin_s", self.trim_margin_s)
        if self.rom_min_rad is not None and self.rom_max_rad is not None and self.rom_min_rad >= self.rom_max_rad:
            raise ParameterError("rom_min_rad", f"must be below rom_max_rad ({self.rom_max_rad})")
        require_non_negative("rom_margin_rad", self.rom_margin_rad)
        require_positive("max_dt_jitter", self.max_dt_jitter)
