"""Identification of eq. 1 from pendulum trials or a tracking session.

Steps: check every segment (:mod:`~control_core.identification.checks`), regress on
filtered derivatives (:mod:`~control_core.identification.regression`), refine by
simulation error (:mod:`~control_core.identification.refine`) with smooth and with
stick-slip friction (:func:`refine_friction`), refuse a fit whose VAF is below
``min_vaf_percent``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace

import numpy as np

from control_core.identification.checks import check_release, check_torque_segment
from control_core.identification.errors import Cancelled, IdentificationError
from control_core.identification.intervals import Z_95
from control_core.identification.model import LOWER_BOUNDS, PARAM_NAMES, REFLEX_NAMES, UPPER_BOUNDS
from control_core.identification.options import IdentificationOptions
from control_core.identification.refine import (
    RefineResult,
    Window,
    make_windows,
    refine,
    simulate_windows,
    vaf_percent,
)
from control_core.identification.regression import regress
from control_core.identification.result import SCALE_SOURCES, IdentificationResult
from control_core.pendulum.recorded import PendulumTrialData, Segment

DEFAULT_OPTIONS = IdentificationOptions()


def identify_segments(
    releases: Sequence[Segment],
    scale_segments: Sequence[Segment],
    scale_source: str,
    *,
    inertia_kgm2: float | None = None,
    options: IdentificationOptions = DEFAULT_OPTIONS,
    cancelled: Cancelled | None = None,
) -> IdentificationResult:
    """Fit eq. 1 to free swings plus the segments that carry the scale.

    Args:
        releases: Free swings (may be empty for a tracking session alone).
        scale_segments: Segments with known torque (ignored when ``inertia_kgm2`` is
            the scale).
        scale_source: One of :data:`SCALE_SOURCES`.
        inertia_kgm2: The anthropometric J (required for "anthropometric J").
        options: Checks, filter and fit settings.
        cancelled: Asked during the fit; True stops it.

    Raises:
        IdentificationError: Bad data (see :mod:`~control_core.identification.checks`),
            no scale, an ill-posed regression, or a VAF below ``min_vaf_percent``.
        IdentificationCancelledError: ``cancelled`` said so.
    """
    began = time.perf_counter()
    fixed_j = scale_source == "anthropometric J"
    releases, scale, dt = check_segments(releases, scale_segments, scale_source, inertia_kgm2, options)
    segments = [*releases, *scale]
    regression = regress(segments, dt, options, inertia_kgm2=inertia_kgm2 if fixed_j else None)
    start = _start_values(regression, segments)
    free = [n for n in PARAM_NAMES if not (fixed_j and n == "J")]
    if options.fit_reflex:
        free += list(REFLEX_NAMES)
    if not options.refine:
        return _regression_only(regression, start, segments, dt, scale_source, options, began)
    fit, friction = refine_friction(start, free, make_windows(segments, dt, options), dt, options, cancelled=cancelled)
    if friction == "stick-slip" and scale_source == "known-torque segment":
        fit = with_hold_friction_band(fit, scale)
    _check_vaf(fit.vaf_percent, options)
    _check_rms(fit.rms_error_rad, options)
    _check_physical(fit.params)
    return _refined_result(fit, friction, regression, scale_source, len(releases), len(segments), began)


SCALED_NAMES: tuple[str, ...] = ("J", "tau_g", "A", "B", "K", "reflex_gain")
"""The values the scale multiplies (a free swing fixes them only relative to J)."""


def with_hold_friction_band(fit: RefineResult, holds: Sequence[Segment]) -> RefineResult:
    """``fit`` with standard errors that cover the scale a still hold leaves open.

    A joint with static friction held still by a torque ``tau`` is held as well by any
    torque within A of it: the holds fix the scale only to within ``u = A / mean|tau|``.
    Each scaled value's 95 % interval is widened to reach ``u`` of it
    (``Z_95 se' = hypot(Z_95 se, u |value|)``).
    """
    torque = float(np.mean(np.abs(np.concatenate([h.torque_nm for h in holds])))) if holds else 0.0
    if not torque > 0.0:
        return fit
    share = fit.params["A"] / torque
    widened = dict(fit.std_errors)
    for name in SCALED_NAMES:
        if name in widened:
            widened[name] = math.hypot(widened[name], share * abs(fit.params[name]) / Z_95)
    return replace(fit, std_errors=widened)


HOPELESS_RMS_FACTOR = 2.0
"""A smooth fit that misses the recording by more than this many times ``max_rms_error_rad``
is not refitted with stick-slip friction: the two models differ near rest only, by about
1 mrad on the benchmark's legs, so the stick-slip fit could not be accepted either (a
spastic swing fitted as passive misses by 20 mrad)."""


def refine_friction(
    start: dict[str, float],
    free: Sequence[str],
    windows: Sequence[Window],
    dt_s: float,
    options: IdentificationOptions,
    *,
    cancelled: Cancelled | None = None,
) -> tuple[RefineResult, str]:
    """The refinement with the friction model of ``options``, and the model kept.

    With ``friction_model="either"`` the smooth model is fitted first, then (unless the
    smooth fit is hopeless, :data:`HOPELESS_RMS_FACTOR`) the stick-slip one twice: from
    the smooth fit's values and from ``start``. A sticking joint makes the error a
    stepped function of the values, and either start alone could stop in a minimum
    that is not the best (on one random leg: K +16 % from the smooth fit's values, +4 %
    from the regression, at nearly the same error). The fit with the smallest
    simulation error is kept, and each standard error grows so that the 95 % interval
    also reaches the values of the other fits (``Z_95 se' = hypot(Z_95 se, largest
    |difference|)``): a real joint's friction near rest is neither model exactly, and how
    far the answer moves between the fits is part of how sure it is. A recording of a
    joint whose friction is smooth pays for it in wider intervals. (Counting only the
    fits whose error is within 10 % of the best was tried: on the benchmark's clean
    legs the intervals then held the truth 26 % of the time, and a spastic leg's K came
    out 5.9 % and its q_r 32 mrad off without a flag.)

    A kept stick-slip fit's own standard errors are not taken below those of its
    residuals through the smooth fit's Jacobian: sticking starts and ends at a tick, so
    the stick-slip model's error is stepped in the values, and its finite-difference
    Jacobian says nothing of how well the noise lets the recording pin them (on one
    random leg under realistic sensors its standard error of q_r was below 0.1 mrad,
    the interval ± 11 mrad, and the value 28 mrad off). The smooth model is the same
    joint with the step rounded off, so its Jacobian stands in. (The smooth fit's own
    standard errors, tried first as the floor, also carry its misfit: the intervals
    then held the truth 99 % of the time on the benchmark's second seed, not 95 %.)
    """
    if options.friction_model != "either":
        return refine(start, free, windows, dt_s, options, cancelled=cancelled), options.friction_model
    smooth = refine(start, free, windows, dt_s, replace(options, friction_model="smooth"), cancelled=cancelled)
    if not smooth.rms_error_rad <= HOPELESS_RMS_FACTOR * options.max_rms_error_rad:
        return smooth, "smooth"
    sticking = replace(options, friction_model="stick-slip")

    def stick_slip_from(values: dict[str, float]) -> RefineResult:
        # Only the smooth fit's Jacobian is used: the others' go at once (a two-minute
        # session's is 60 MB).
        return replace(refine(values, free, windows, dt_s, sticking, cancelled=cancelled), jacobian=None)

    fits = [(smooth, "smooth"), (stick_slip_from(smooth.params), "stick-slip"), (stick_slip_from(start), "stick-slip")]
    kept, name = min(fits, key=lambda f: f[0].rms_error_rad)
    floor = kept.std_errors if kept is smooth else kept.std_errors_with_jacobian_of(smooth)
    widened = {
        n: math.hypot(_not_below(se, floor[n]), max(abs(kept.params[n] - f.params[n]) for f, _ in fits) / Z_95)
        for n, se in kept.std_errors.items()
    }
    return replace(kept, std_errors=widened, jacobian=None, residuals=None), name


def _not_below(se: float, floor: float) -> float:
    """The larger standard error, a value not known (NaN) taken as unbounded."""
    return max(math.inf if math.isnan(se) else se, math.inf if math.isnan(floor) else floor)


def check_segments(
    releases: Sequence[Segment],
    scale_segments: Sequence[Segment],
    scale_source: str,
    inertia_kgm2: float | None,
    options: IdentificationOptions,
) -> tuple[list[Segment], list[Segment], float]:
    """The checks before any fit (fast): the trimmed free swings, the scale segments, the period.

    Raises:
        IdentificationError: As :func:`identify_segments` for bad data or no scale.
    """
    if scale_source not in SCALE_SOURCES:
        raise IdentificationError(f"unknown scale source {scale_source!r} (known: {', '.join(SCALE_SOURCES)})")
    fixed_j = scale_source == "anthropometric J"
    if fixed_j and (inertia_kgm2 is None or not inertia_kgm2 > 0.0):
        raise IdentificationError("the anthropometric J is missing or not positive")
    scale = [] if fixed_j else list(scale_segments)
    if not releases and not scale:
        raise IdentificationError("no data: neither a free swing nor a segment with known torque")
    if not fixed_j and not scale:
        raise IdentificationError(f"the scale source is the {scale_source}, but no such segment was given")
    periods = [check_release(s, options) for s in releases]
    trimmed = [trim_release(s, options) for s in releases]
    periods += [check_torque_segment(s, options) for s in scale]
    return trimmed, scale, _common_period(periods, options)


def _refined_result(
    fit: RefineResult,
    friction_model: str,
    regression: dict[str, float],
    scale_source: str,
    n_releases: int,
    n_segments: int,
    began: float,
) -> IdentificationResult:
    std: dict[str, float | None] = {n: fit.std_errors.get(n) for n in fit.params}
    return IdentificationResult(
        params=fit.params,
        std_errors=std,
        vaf_percent=fit.vaf_percent,
        scale_source=scale_source,
        n_samples=fit.n_samples,
        regression=regression,
        rms_error_rad=fit.rms_error_rad,
        n_segments=n_segments,
        nfev=fit.nfev,
        fit_time_s=time.perf_counter() - began,
        release_start_velocities_rad_s=fit.start_velocities_rad_s[:n_releases],
        friction_model=friction_model,
    )


def trim_release(segment: Segment, options: IdentificationOptions) -> Segment:
    """A free swing cut ``trim_margin_s`` after it last left ``trim_band_rad`` of its final angle."""
    q = segment.angle_rad
    dt = segment.duration_s / max(1, len(segment) - 1)
    tail = max(1, round(options.trim_margin_s / dt))
    final = float(np.mean(q[-tail:]))
    outside = np.flatnonzero(np.abs(q - final) > options.trim_band_rad)
    stop = min(len(segment), (int(outside[-1]) if outside.size else 0) + tail + 1)
    if stop >= len(segment):
        return segment
    keep = slice(0, stop)
    return replace(
        segment,
        t_s=segment.t_s[keep],
        angle_rad=q[keep],
        velocity_rad_s=segment.velocity_rad_s[keep],
        torque_nm=segment.torque_nm[keep],
        flags=segment.flags[keep],
    )


def _common_period(periods: Sequence[float], options: IdentificationOptions) -> float:
    dt = float(np.median(periods))
    if any(abs(p - dt) > options.max_dt_jitter * dt for p in periods):
        raise IdentificationError(f"segments are sampled at different periods: {sorted(set(periods))}")
    return dt


def _start_values(regression: Mapping[str, float], segments: Sequence[Segment]) -> dict[str, float]:
    """The regression clipped into the parameter bounds (a start for the refinement)."""
    start = dict(regression)
    if not math.isfinite(start["q_r"]):
        start["q_r"] = float(np.mean([s.angle_rad[-1] for s in segments]))
    for name, value in start.items():
        if not math.isfinite(value):
            raise IdentificationError(f"the regression gives a non-finite {name}")
        start[name] = min(max(value, LOWER_BOUNDS[name]), UPPER_BOUNDS[name])
    return start


def _check_physical(params: Mapping[str, float]) -> None:
    """Refuse a fit that ran into the lower bound of a physically positive parameter."""
    for name in ("J", "tau_g"):
        if params[name] <= LOWER_BOUNDS[name] * 1.01 + 1e-6:
            raise IdentificationError(
                f"the fit drove {name} to its lower bound ({params[name]:.4g}): eq. 1 does not describe the data "
                "(an unmodelled reflex or a disturbed swing?)"
            )


def _check_vaf(vaf: float, options: IdentificationOptions) -> None:
    if not vaf >= options.min_vaf_percent:
        raise IdentificationError(
            f"the model accounts for only {vaf:.1f} % of the angle's variance "
            f"(at least {options.min_vaf_percent:g} % needed): the data do not follow eq. 1"
        )


def _check_rms(rms_rad: float, options: IdentificationOptions) -> None:
    if not rms_rad <= options.max_rms_error_rad:
        raise IdentificationError(
            f"the model misses the recorded angle by {1000 * rms_rad:.1f} mrad (root mean square; at most "
            f"{1000 * options.max_rms_error_rad:g} mrad accepted): the data do not follow eq. 1 (a slipping "
            "sensor, a knock or a leg that was not relaxed?)"
        )


def _regression_only(
    regression: dict[str, float],
    start: dict[str, float],
    segments: Sequence[Segment],
    dt: float,
    scale_source: str,
    options: IdentificationOptions,
    began: float,
) -> IdentificationResult:
    windows = make_windows(segments, dt, options)
    simulated = simulate_windows(start, windows, dt, options)
    idx = [i for i, w in enumerate(windows) if w.is_release] or list(range(len(windows)))
    measured = np.concatenate([windows[i].measured_rad for i in idx])
    vaf = vaf_percent(measured, np.concatenate([simulated[i] for i in idx]))
    _check_vaf(vaf, options)
    _check_physical(start)
    residual = measured - np.concatenate([simulated[i] for i in idx])
    return IdentificationResult(
        params=start,
        std_errors={n: None for n in start},
        vaf_percent=vaf,
        scale_source=scale_source,
        n_samples=int(measured.size),
        regression=regression,
        rms_error_rad=float(np.sqrt(np.mean(residual**2))),
        n_segments=len(segments),
        nfev=0,
        fit_time_s=time.perf_counter() - began,
    )


def identify_pendulum(
    trials: Sequence[PendulumTrialData],
    *,
    scale: str | None = None,
    inertia_kgm2: float | None = None,
    tracking: Segment | None = None,
    options: IdentificationOptions = DEFAULT_OPTIONS,
    cancelled: Cancelled | None = None,
) -> IdentificationResult:
    """Fit eq. 1 to the free swings of pendulum trials.

    Args:
        trials: Trials from :func:`control_core.pendulum.recorded.pendulum_trials`.
        scale: Where the scale comes from (:data:`SCALE_SOURCES`). None chooses: the
            anthropometric J when ``inertia_kgm2`` is given, else the tracking session
            when ``tracking`` is given, else the trials' known-torque segments.
        inertia_kgm2: Anthropometric J (for ``scale="anthropometric J"``).
        tracking: A tracking session's segment (for ``scale="tracking session"``).
        options: Checks, filter and fit settings.
        cancelled: Asked during the fit; True stops it (:class:`IdentificationCancelledError`).

    Raises:
        IdentificationError: See :func:`identify_segments`; also no trial.
    """
    releases, scale_segments, source = pendulum_segments(trials, scale, inertia_kgm2, tracking)
    return identify_segments(
        releases, scale_segments, source, inertia_kgm2=inertia_kgm2, options=options, cancelled=cancelled
    )


def pendulum_segments(
    trials: Sequence[PendulumTrialData],
    scale: str | None,
    inertia_kgm2: float | None,
    tracking: Segment | None,
) -> tuple[list[Segment], list[Segment], str]:
    """The free swings, the scale segments and the scale source of :func:`identify_pendulum`."""
    if not trials:
        raise IdentificationError("no pendulum trial in the data")
    if scale is None:
        scale = (
            "anthropometric J"
            if inertia_kgm2 is not None
            else ("tracking session" if tracking is not None else "known-torque segment")
        )
    releases = [t.release for t in trials]
    if scale == "known-torque segment":
        missing = [t.trial + 1 for t in trials if t.known_torque is None]
        if missing:
            raise IdentificationError(f"trial(s) {missing} have no recorded hold to fix the scale")
        return releases, [t.known_torque for t in trials if t.known_torque is not None], scale
    if scale == "tracking session":
        return releases, [] if tracking is None else [tracking], scale
    return releases, [], scale


def check_pendulum(
    trials: Sequence[PendulumTrialData],
    *,
    scale: str | None = None,
    inertia_kgm2: float | None = None,
    options: IdentificationOptions = DEFAULT_OPTIONS,
) -> None:
    """The checks :func:`identify_pendulum` makes before fitting (fast: no fit).

    Raises:
        IdentificationError: The data cannot be identified (the reason says why).
    """
    releases, scale_segments, source = pendulum_segments(trials, scale, inertia_kgm2, None)
    check_segments(releases, scale_segments, source, inertia_kgm2, options)
