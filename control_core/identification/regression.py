"""First estimate: linear regression of eq. 1 on filtered derivatives.

q' and q'' come from a Savitzky-Golay filter of the measured angle
(``scipy.signal.savgol_filter``; the half-window at each end of a segment is
dropped). Eq. 1 is linear in ``phi = (J, tau_g, A, B, K, K q_r)``:

    J q'' + tau_g cos q + A tanh(q'/eps) + B q' + K q - (K q_r) [- g r] = tau

with ``r`` the unit-gain reflex torque (computed from the filtered q' with the guessed
threshold) when the reflex gain g is fitted. q_r enters only through the product
``K q_r``, recovered as ``phi[5] / phi[4]``.

Rows of a free swing have tau = 0: alone they fix phi only up to a common factor.
The scale comes from rows with a known, non-zero torque (the hold before a release, tracking), or
from a given J, which then moves ``J q''`` to the right-hand side.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import numpy.typing as npt
from scipy.signal import savgol_filter

from control_core.identification.errors import IdentificationError
from control_core.identification.options import IdentificationOptions
from control_core.pendulum.recorded import Segment
from control_core.reflex import reflex_init, reflex_step

FloatArray = npt.NDArray[np.float64]


def sg_window_samples(options: IdentificationOptions, dt_s: float) -> int:
    """Odd Savitzky-Golay window length (samples) for ``sg_window_s``."""
    n = max(options.sg_polyorder + 2, round(options.sg_window_s / dt_s))
    return n + 1 if n % 2 == 0 else n


def derivatives(
    segment: Segment, dt_s: float, options: IdentificationOptions
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Filtered angle, velocity and acceleration of a segment."""
    window = sg_window_samples(options, dt_s)
    if len(segment) <= window:
        raise IdentificationError(f"a {segment.kind} segment of {len(segment)} samples is shorter than the filter")
    q = segment.angle_rad
    order = options.sg_polyorder
    q_f = savgol_filter(q, window, order, deriv=0)
    qd = savgol_filter(q, window, order, deriv=1, delta=dt_s)
    qdd = savgol_filter(q, window, order, deriv=2, delta=dt_s)
    return q_f, qd, qdd


REFLEX_THRESHOLD_GRID_RAD_S: tuple[float, ...] = tuple(round(0.1 * i, 1) for i in range(0, 21))
"""Thresholds tried by the regression when the reflex is fitted (0 to 2 rad/s)."""


def unit_reflex_torque(
    velocity_rad_s: FloatArray, dt_s: float, options: IdentificationOptions, threshold_rad_s: float
) -> FloatArray:
    """Reflex torque of unit gain (no cap) along a velocity trace, from rest."""
    params = replace(options.reflex, gain_nm_s_rad=1.0, threshold_rad_s=threshold_rad_s, max_torque_nm=1e9)
    state = reflex_init(params, dt_s)
    out = np.empty_like(velocity_rad_s)
    for i, v in enumerate(velocity_rad_s.tolist()):
        state, out[i] = reflex_step(params, state, 0.0, v, dt_s)
    return out


@dataclass(frozen=True)
class _Rows:
    """Regressors ``[q'', cos q, tanh, q', q, -1]``, torque and filtered velocity of a segment."""

    x: FloatArray
    y: FloatArray
    qd: FloatArray
    keep: slice


def _rows(segment: Segment, dt_s: float, options: IdentificationOptions) -> _Rows:
    q, qd, qdd = derivatives(segment, dt_s, options)
    cols = [qdd, np.cos(q), np.tanh(qd / options.coulomb_smoothing_rad_s), qd, q, -np.ones_like(q)]
    half = sg_window_samples(options, dt_s) // 2
    keep = slice(half, len(q) - half)
    return _Rows(np.column_stack(cols)[keep], segment.torque_nm[keep], qd, keep)


def _with_reflex(rows: Sequence[_Rows], dt_s: float, options: IdentificationOptions, threshold: float) -> FloatArray:
    return np.vstack(
        [np.column_stack([r.x, -unit_reflex_torque(r.qd, dt_s, options, threshold)[r.keep]]) for r in rows]
    )


def regress(
    segments: Sequence[Segment],
    dt_s: float,
    options: IdentificationOptions,
    *,
    inertia_kgm2: float | None = None,
) -> dict[str, float]:
    """Least-squares estimate of eq. 1 from every segment's rows.

    When the reflex is fitted, the regression is solved for each threshold of
    :data:`REFLEX_THRESHOLD_GRID_RAD_S` (and the guessed one) and the threshold with
    the smallest residual is kept.

    Args:
        segments: Free swings and known-torque segments, already checked.
        dt_s: Sample period.
        options: Filter settings and whether the reflex gain is fitted.
        inertia_kgm2: A given J (the scale); None to estimate it from torque rows.

    Returns:
        ``J, tau_g, A, B, K, q_r`` (and ``reflex_gain``, ``reflex_threshold`` when fitted).

    Raises:
        IdentificationError: No scale (no torque and no J), or an ill-posed system.
    """
    rows = [_rows(s, dt_s, options) for s in segments]
    y = np.concatenate([r.y for r in rows])
    if inertia_kgm2 is None and float(np.max(np.abs(y))) < 1e-6:
        raise IdentificationError(
            "a free swing with zero torque fixes the model only relative to J: give a known-torque segment, "
            "a tracking session or an anthropometric J"
        )
    if not options.fit_reflex:
        return _params(_solve_scaled(np.vstack([r.x for r in rows]), y, inertia_kgm2)[0], inertia_kgm2)
    best: tuple[float, FloatArray, float] | None = None
    for threshold in sorted({*REFLEX_THRESHOLD_GRID_RAD_S, options.reflex.threshold_rad_s}):
        coef, residual = _solve_scaled(_with_reflex(rows, dt_s, options, threshold), y, inertia_kgm2)
        if best is None or residual < best[0]:
            best = (residual, coef, threshold)
    assert best is not None
    params = _params(best[1], inertia_kgm2)
    params["reflex_gain"] = float(best[1][-1])
    params["reflex_threshold"] = best[2]
    return params


def _solve_scaled(x: FloatArray, y: FloatArray, inertia_kgm2: float | None) -> tuple[FloatArray, float]:
    """Coefficients (J first, given or estimated) and the residual norm."""
    if inertia_kgm2 is None:
        coef = _solve(x, y)
    else:
        rhs = y - inertia_kgm2 * x[:, 0]
        coef = np.concatenate(([inertia_kgm2], _solve(x[:, 1:], rhs)))
    return coef, float(np.linalg.norm(x @ coef - y))


def _params(coef: FloatArray, inertia_kgm2: float | None) -> dict[str, float]:
    j = float(coef[0])
    if j <= 0.0:
        raise IdentificationError(f"the regression gives a non-physical inertia J = {j:.4g} kg m^2")
    tau_g, a_c, b, k, kq_r = (float(v) for v in coef[1:6])
    q_r = kq_r / k if abs(k) > 1e-6 else float("nan")
    return {"J": j, "tau_g": tau_g, "A": a_c, "B": b, "K": k, "q_r": q_r}


def _solve(x: FloatArray, y: FloatArray) -> FloatArray:
    scale = np.linalg.norm(x, axis=0)
    if np.any(scale < 1e-12):
        raise IdentificationError("a regressor of eq. 1 is identically zero in the data")
    coef, _, rank, sv = np.linalg.lstsq(x / scale, y, rcond=None)
    if rank < x.shape[1] or sv[-1] < 1e-9 * sv[0]:
        raise IdentificationError("the data do not excite every term of eq. 1 (rank-deficient regression)")
    return np.asarray(coef / scale, dtype=np.float64)
