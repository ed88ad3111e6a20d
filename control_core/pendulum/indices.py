"""Clinical indices of one release (free swing) of a pendulum test.

Angles follow the project's convention: q = 0 is full extension, q = -pi/2 the shank
hanging; flexion makes q smaller. For a trace starting at the release:

- ``start_angle_rad`` q_start: the first sample.
- ``plateau_angle_rad`` q_rest: mean angle over the last ``plateau_window_s`` (the
  trace must have settled there).
- Turning points: a zig-zag with hysteresis ``reversal_threshold_rad`` (2 degrees by
  default). A sample is a turning point (a direction reversal) when the leg afterwards
  moves back from it by at least the threshold; smaller wiggles (encoder counts,
  noise, the last creeping to rest) do not count.
- ``first_min_angle_rad`` q_first_minimum: the end of the first flexion swing, where
  the leg first stops flexing. After the peak flexion speed, the first sample whose
  smoothed velocity (central difference of the angle over ``smoothing_s``) is above
  ``-stop_speed_rad_s`` starts the stop; the lowest angle while the smoothed speed stays
  below ``stop_speed_rad_s`` is the minimum. For an oscillating leg this is the first
  turning point; a spastic "catch" that stops the leg above its rest angle ends the
  first swing there, so R2 can fall below 1.
- ``a0_rad`` = q_start - q_rest, ``a1_rad`` = q_start - q_first_minimum (the first
  flexion swing amplitude) and the relaxation index of Bajd & Vodovnik (1984)
  ``r2 = A1 / A0``. Unimpaired legs give about 1.6 or more; spasticity brakes the first
  swing and lowers it. ``r2_normalised`` = R2 / 1.6.
- ``oscillation_count``: the number of turning points (flexion minima and extension
  maxima both count, i.e. half cycles) whose following swing exceeds the threshold.
- ``first_period_s``: time between the first and second flexion minima; with only two
  turning points, twice the time between them; None with fewer.
- ``duration_s``: time from the release to the last sample further than
  ``settle_band_rad`` from the plateau.
- ``peak_flexion_speed_rad_s``: the largest flexion speed ``-q'``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

R2_UNIMPAIRED = 1.6
"""R2 of an unimpaired leg (Bajd & Vodovnik 1984), the normalisation of ``r2_normalised``."""


class PendulumIndexError(ValueError):
    """The trace does not allow the indices; the message says why."""

    def __init__(self, reason: str) -> None:
        super().__init__(f"cannot compute pendulum indices: {reason}")
        self.reason = reason


@dataclass(frozen=True, slots=True)
class PendulumIndices:
    """Indices of one release (see the module docstring for the definitions)."""

    start_angle_rad: float
    plateau_angle_rad: float
    first_min_angle_rad: float
    a0_rad: float
    a1_rad: float
    r2: float
    r2_normalised: float
    oscillation_count: int
    first_period_s: float | None
    duration_s: float
    peak_flexion_speed_rad_s: float
    reversal_threshold_rad: float

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return asdict(self)


def turning_points(angle_rad: npt.ArrayLike, threshold_rad: float) -> list[int]:
    """Indices of the direction reversals of a trace (zig-zag with hysteresis).

    A sample is kept when it is the extreme of a run and the trace later moves back
    from it by at least ``threshold_rad``. The first move away from the first sample
    must also reach the threshold before any reversal is looked for.
    """
    q = np.asarray(angle_rad, dtype=np.float64)
    points: list[int] = []
    if q.size == 0:
        return points
    away = np.flatnonzero(np.abs(q - q[0]) >= threshold_rad)
    if away.size == 0:
        return points
    i0 = int(away[0])
    direction = 1.0 if q[i0] > q[0] else -1.0
    ext = i0
    for i in range(i0 + 1, q.size):
        value = q[i]
        if direction * (value - q[ext]) > 0.0:
            ext = i
        elif direction * (q[ext] - value) >= threshold_rad:
            points.append(ext)
            direction = -direction
            ext = i
    return points


def _check_trace(t: npt.NDArray[np.float64], q: npt.NDArray[np.float64], v: npt.NDArray[np.float64]) -> None:
    if not (t.shape == q.shape == v.shape) or t.ndim != 1:
        raise PendulumIndexError(
            f"time, angle and velocity must be 1-D of one length, got {t.shape}, {q.shape}, {v.shape}"
        )
    if t.size < 10:
        raise PendulumIndexError(f"the trace has {t.size} samples; at least 10 are needed")
    for name, values in (("time", t), ("angle", q), ("velocity", v)):
        if not np.all(np.isfinite(values)):
            raise PendulumIndexError(
                f"{name} has non-finite values (first at sample {int(np.argmin(np.isfinite(values)))})"
            )
    if np.any(np.diff(t) <= 0.0):
        raise PendulumIndexError("time is not strictly increasing")


def smoothed_velocity_rad_s(
    t_s: npt.NDArray[np.float64], angle_rad: npt.NDArray[np.float64], span_s: float
) -> npt.NDArray[np.float64]:
    """Central difference of the angle over about ``span_s`` (one-sided at the ends)."""
    n = angle_rad.size
    dt = (t_s[-1] - t_s[0]) / (n - 1)
    half = max(1, round(0.5 * span_s / dt))
    idx = np.arange(n)
    hi = np.minimum(idx + half, n - 1)
    lo = np.maximum(idx - half, 0)
    return np.asarray((angle_rad[hi] - angle_rad[lo]) / (t_s[hi] - t_s[lo]), dtype=np.float64)


def _first_stop_angle(
    t: npt.NDArray[np.float64],
    q: npt.NDArray[np.float64],
    stop_speed_rad_s: float,
    smoothing_s: float,
) -> float:
    """Angle where the first flexion swing ends (see the module docstring)."""
    vs = smoothed_velocity_rad_s(t, q, smoothing_s)
    peak = int(np.argmin(vs))
    if vs[peak] > -stop_speed_rad_s:
        raise PendulumIndexError(f"no flexion swing: the leg never flexes faster than {stop_speed_rad_s:g} rad/s")
    after = np.flatnonzero(vs[peak:] >= -stop_speed_rad_s)
    if after.size == 0:
        raise PendulumIndexError("the first flexion swing does not end within the trace")
    begin = peak + int(after[0])
    moving = np.flatnonzero(np.abs(vs[begin:]) >= stop_speed_rad_s)
    end = begin + int(moving[0]) if moving.size else q.size
    return float(np.min(q[begin : max(end, begin + 1)]))


def _plateau_angle(t: FloatArray, q: FloatArray, window_s: float, band_rad: float) -> float:
    """Mean angle over the final window; refuses a trace that has not settled there."""
    if t[-1] - t[0] < 2.0 * window_s:
        raise PendulumIndexError(f"the trace lasts {t[-1] - t[0]:.2f} s; at least {2 * window_s:.2f} s is needed")
    tail = t >= t[-1] - window_s
    plateau = float(np.mean(q[tail]))
    spread = float(np.max(np.abs(q[tail] - plateau)))
    if spread > band_rad:
        raise PendulumIndexError(
            f"the swing has not settled: the angle is still {spread:.3f} rad from its mean over the last "
            f"{window_s:g} s (band {band_rad:g} rad)"
        )
    return plateau


def _first_period_s(t: FloatArray, q: FloatArray, points: list[int], start: float) -> float | None:
    """First to second flexion minimum; twice the first half cycle with two turning points."""
    first_is_min = bool(points) and q[points[0]] < start
    minima = points[0::2] if first_is_min else points[1::2]
    if len(minima) >= 2:
        return float(t[minima[1]] - t[minima[0]])
    if len(points) >= 2:
        return float(2.0 * (t[points[1]] - t[points[0]]))
    return None


def pendulum_indices(
    t_s: npt.ArrayLike,
    angle_rad: npt.ArrayLike,
    velocity_rad_s: npt.ArrayLike,
    *,
    reversal_threshold_rad: float = 0.035,
    plateau_window_s: float = 0.5,
    settle_band_rad: float = 0.0175,
    min_swing_rad: float = 0.05,
    stop_speed_rad_s: float = 0.05,
    smoothing_s: float = 0.02,
) -> PendulumIndices:
    """Indices of one release, from its first sample (the release) to its end.

    Args:
        t_s: Sample times.
        angle_rad: Measured angle.
        velocity_rad_s: Measured velocity.
        reversal_threshold_rad: Hysteresis of the turning points (2 degrees).
        plateau_window_s: Final window whose mean is the plateau angle.
        settle_band_rad: Band around the plateau that ends the ``duration_s``; the
            final window must also stay within it.
        min_swing_rad: Smallest start-to-rest amplitude A0 accepted.
        stop_speed_rad_s: Flexion speed below which the first swing has ended.
        smoothing_s: Span of the central difference that smooths the velocity used
            to find the end of the first swing.

    Raises:
        PendulumIndexError: Bad shapes, too few samples, non-finite values, time not
            increasing, a trace that has not settled, or one that hardly moves.
    """
    t = np.asarray(t_s, dtype=np.float64)
    q = np.asarray(angle_rad, dtype=np.float64)
    v = np.asarray(velocity_rad_s, dtype=np.float64)
    _check_trace(t, q, v)
    plateau = _plateau_angle(t, q, plateau_window_s, settle_band_rad)
    start = float(q[0])
    a0 = start - plateau
    if abs(a0) < min_swing_rad:
        raise PendulumIndexError(f"flat trace: start and rest angles differ by {abs(a0):.4f} rad (< {min_swing_rad:g})")
    first_min = _first_stop_angle(t, q, stop_speed_rad_s, smoothing_s)
    points = turning_points(q, reversal_threshold_rad)
    a1 = start - first_min
    period = _first_period_s(t, q, points, start)
    outside = np.flatnonzero(np.abs(q - plateau) > settle_band_rad)
    duration = float(t[outside[-1]] - t[0]) if outside.size else 0.0
    r2 = a1 / a0
    return PendulumIndices(
        start_angle_rad=start,
        plateau_angle_rad=plateau,
        first_min_angle_rad=first_min,
        a0_rad=a0,
        a1_rad=a1,
        r2=r2,
        r2_normalised=r2 / R2_UNIMPAIRED,
        oscillation_count=len(points),
        first_period_s=period,
        duration_s=duration,
        peak_flexion_speed_rad_s=float(max(0.0, -np.min(v))),
        reversal_threshold_rad=reversal_threshold_rad,
    )
