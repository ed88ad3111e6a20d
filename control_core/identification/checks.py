"""Refusing bad data before any fit: each check raises :class:`IdentificationError`.

A model fitted to an aborted, clipped, saturated or uninformative trace would look
plausible and be wrong; these checks make such data an error with its reason.
"""

from __future__ import annotations

import math

import numpy as np

from control_core.contract import SampleFlag
from control_core.identification.errors import IdentificationError
from control_core.identification.options import IdentificationOptions
from control_core.pendulum.indices import turning_points
from control_core.pendulum.recorded import Segment

MIN_SAMPLES = 200
"""Fewest samples of any segment (0.2 s at 1 kHz)."""


def _name(segment: Segment) -> str:
    where = f" of trial {segment.trial + 1}" if segment.trial >= 0 else ""
    return f"the {segment.kind} segment{where}"


def _first_time(segment: Segment, mask: np.ndarray) -> float:
    return float(segment.t_s[int(np.argmax(mask))])


def check_samples(segment: Segment, options: IdentificationOptions) -> float:
    """Checks every segment must pass; returns its sample period.

    Refused: too few samples, non-finite values, uneven sampling, a safe stop
    (e-stop or supervisor fault) in progress, saturated torque, an angle at the
    range-of-motion or encoder limit.
    """
    name = _name(segment)
    if len(segment) < MIN_SAMPLES:
        raise IdentificationError(f"{name} is too short: {len(segment)} samples (at least {MIN_SAMPLES})")
    for field, values in (
        ("time", segment.t_s),
        ("angle", segment.angle_rad),
        ("velocity", segment.velocity_rad_s),
        ("torque", segment.torque_nm),
    ):
        bad = ~np.isfinite(values)
        if np.any(bad):
            raise IdentificationError(f"non-finite {field} values in {name} (first at sample {int(np.argmax(bad))})")
    steps = np.diff(segment.t_s)
    dt = float(np.median(steps))
    if dt <= 0.0 or np.any(np.abs(steps - dt) > options.max_dt_jitter * dt):
        worst = int(np.argmax(np.abs(steps - dt)))
        raise IdentificationError(
            f"{name} is not evenly sampled: a step of {steps[worst]:.4g} s at t = {segment.t_s[worst]:.3f} s "
            f"(median {dt:.4g} s; a tick was lost or time jumps)"
        )
    stopped = (segment.flags & SampleFlag.SAFE_STOP) != 0
    if np.any(stopped):
        raise IdentificationError(
            f"{name} was aborted by a safe stop (e-stop or fault) at t = {_first_time(segment, stopped):.3f} s"
        )
    saturated = (segment.flags & SampleFlag.TORQUE_SATURATED) != 0
    if np.any(saturated):
        raise IdentificationError(
            f"torque saturated in {name} at t = {_first_time(segment, saturated):.3f} s "
            f"({int(np.count_nonzero(saturated))} samples): the torque acting on the leg is not known there"
        )
    _check_limits(segment, options, name)
    return dt


def _check_limits(segment: Segment, options: IdentificationOptions, name: str) -> None:
    q = segment.angle_rad
    margin = options.rom_margin_rad
    lo, hi = float(np.min(q)), float(np.max(q))
    if max(abs(lo), abs(hi)) >= math.pi - margin:
        raise IdentificationError(
            f"the angle in {name} reaches the encoder's limit of +-pi rad ({lo:.3f}..{hi:.3f} rad)"
        )
    if options.rom_min_rad is not None and lo <= options.rom_min_rad + margin:
        raise IdentificationError(
            f"{name} was cut short by the range-of-motion limit: it reaches {lo:.3f} rad, "
            f"the limit is {options.rom_min_rad:.3f} rad"
        )
    if options.rom_max_rad is not None and hi >= options.rom_max_rad - margin:
        raise IdentificationError(
            f"{name} was cut short by the range-of-motion limit: it reaches {hi:.3f} rad, "
            f"the limit is {options.rom_max_rad:.3f} rad"
        )


def check_release(segment: Segment, options: IdentificationOptions) -> float:
    """Checks of a free swing on top of :func:`check_samples`; returns the sample period.

    Refused also: shorter than ``min_release_s``, commanded torque not zero, a flat
    trace, fewer direction reversals than ``options.reversals_required``.
    """
    dt = check_samples(segment, options)
    name = _name(segment)
    if segment.duration_s < options.min_release_s:
        raise IdentificationError(
            f"{name} is too short: {segment.duration_s:.2f} s (at least {options.min_release_s:g} s)"
        )
    pushing = np.abs(segment.torque_nm) > 1e-6
    if np.count_nonzero(pushing) > 2:
        raise IdentificationError(
            f"{name} is not a free swing: torque {float(np.max(np.abs(segment.torque_nm))):.3f} N m is commanded "
            f"(from t = {_first_time(segment, pushing):.3f} s)"
        )
    span = float(np.ptp(segment.angle_rad))
    if span < options.min_swing_rad:
        raise IdentificationError(
            f"flat trace: {name} moves by only {span:.4f} rad (at least {options.min_swing_rad:g})"
        )
    reversals = len(turning_points(segment.angle_rad, options.reversal_threshold_rad))
    needed = options.reversals_required
    if reversals < needed:
        raise IdentificationError(
            f"too few oscillations to fit: {name} has {reversals} direction reversal(s) larger than "
            f"{options.reversal_threshold_rad:g} rad (at least {needed} needed)"
        )
    return dt


def check_torque_segment(segment: Segment, options: IdentificationOptions) -> float:
    """Checks of a segment that carries the scale; returns the sample period.

    Refused also: no torque at all (it then cannot fix the scale).
    """
    dt = check_samples(segment, options)
    if float(np.max(np.abs(segment.torque_nm))) < 1e-3:
        raise IdentificationError(f"{_name(segment)} has no torque: it cannot fix the scale of the model")
    return dt
