"""What a batch run returns: per-case metrics and, for chosen cases, full series.

Metrics cover the ticks of the session: all of them, or those up to and including the
tick at which the supervisor tripped (after it the leg is in the safe stop, then
released, and tracking is no longer asked for).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from control_core.batch.arrays import BoolArray, FloatArray, IntArray, MetricArrays
from control_core.contract import PERIOD_S, SampleFlag
from control_core.simulate import SERIES_COLUMNS

RAW_SERIES: tuple[str, ...] = (
    "t_s",
    "q_des_rad",
    "q_true_rad",
    "qd_true_rad_s",
    "q_meas_rad",
    "qd_rad_s",
    "proxy_rad",
    "tau_nm",
    "kp",
    "ki",
    "kd",
    "tau_h_nm",
    "emg_mv",
    "limit_bits",
    "saturated",
    "stale",
    "safe_stop",
    "tau_applied_nm",
)
"""What the kernels record per tick, in this order (as float64)."""

SERIES_NAMES: tuple[str, ...] = (*SERIES_COLUMNS, "tau_applied_nm")
"""The series of a recorded case: those of :func:`control_core.simulate.simulate`
(the contract's sample row, then the true state and the EMG), then the torque acting
on the joint at the end of the tick (after the actuator's delay and torque loop). The
flags hold the gain-limit and saturation bits as ``simulate`` writes them, plus
``STALE_FEEDBACK`` and ``SAFE_STOP``."""


def series_of(raw: FloatArray) -> dict[str, FloatArray]:
    """One case's recorded columns (:data:`RAW_SERIES` x ticks) as named series."""
    col = {name: raw[i] for i, name in enumerate(RAW_SERIES)}
    flags = col["limit_bits"].astype(np.int64)
    flags |= np.where(col["saturated"] != 0.0, int(SampleFlag.TORQUE_SATURATED), 0)
    flags |= np.where(col["stale"] != 0.0, int(SampleFlag.STALE_FEEDBACK), 0)
    flags |= np.where(col["safe_stop"] != 0.0, int(SampleFlag.SAFE_STOP), 0)
    named = {
        "tick": np.arange(raw.shape[1], dtype=np.float64),
        "q_rad": col["q_meas_rad"],
        "flags": flags.astype(np.float64),
    }
    return {name: (named[name] if name in named else col[name]).copy() for name in SERIES_NAMES}


METRIC_NAMES: tuple[str, ...] = (
    "rmse_rad",
    "max_abs_error_rad",
    "max_abs_torque_nm",
    "saturated_fraction",
    "kp_limit_hits",
    "ki_limit_hits",
    "kd_limit_hits",
    "final_kp",
    "final_ki",
    "final_kd",
    "overshoot_rad",
    "peak_speed_towards_target_rad_s",
    "reach_time_s",
    "max_abs_error_in_window_rad",
    "max_abs_deviation_in_window_rad",
    "max_abs_wearer_torque_nm",
    "stale_fraction",
    "tripped",
    "trip_time_s",
    "trip_reason",
    "diverged",
)
"""Per-case metrics (NaN where one does not apply, e.g. overshoot of a sine)."""


class Accumulators(NamedTuple):
    """Running sums and extremes both kernels fill (one entry per case)."""

    sum_e2: FloatArray
    n_ticks: IntArray
    max_e: FloatArray
    max_tau: FloatArray
    sat: IntArray
    hits: IntArray
    gains: FloatArray
    direction: FloatArray
    overshoot: FloatArray
    peak: FloatArray
    first_after: IntArray
    last_out: IntArray
    out_last: BoolArray
    win_e: FloatArray
    win_dev: FloatArray
    max_tau_h: FloatArray
    stale: IntArray
    tripped: BoolArray
    trip_t: FloatArray
    reason: IntArray
    diverged: BoolArray


def new_accumulators(n: int, gains: FloatArray) -> Accumulators:
    """Accumulators of ``n`` cases before the first tick."""
    return Accumulators(
        sum_e2=np.zeros(n),
        n_ticks=np.zeros(n, dtype=np.int64),
        max_e=np.zeros(n),
        max_tau=np.zeros(n),
        sat=np.zeros(n, dtype=np.int64),
        hits=np.zeros((n, 3), dtype=np.int64),
        gains=gains.copy(),
        direction=np.zeros(n),
        overshoot=np.full(n, -np.inf),
        peak=np.full(n, -np.inf),
        first_after=np.full(n, -1, dtype=np.int64),
        last_out=np.full(n, -1, dtype=np.int64),
        out_last=np.zeros(n, dtype=np.bool_),
        win_e=np.zeros(n),
        win_dev=np.zeros(n),
        max_tau_h=np.zeros(n),
        stale=np.zeros(n, dtype=np.int64),
        tripped=np.zeros(n, dtype=np.bool_),
        trip_t=np.full(n, np.nan),
        reason=np.zeros(n, dtype=np.int64),
        diverged=np.zeros(n, dtype=np.bool_),
    )


def finish_metrics(acc: Accumulators, m: MetricArrays, dt_s: float) -> dict[str, np.ndarray]:
    """Final metrics from the accumulators."""
    count = np.maximum(acc.n_ticks, 1)
    step = ~np.isnan(m.switch)
    seen = acc.first_after >= 0
    with np.errstate(invalid="ignore"):
        reach = np.where(acc.last_out < 0, acc.first_after * dt_s - m.switch, (acc.last_out + 1) * dt_s - m.switch)
    reach = np.where(seen & ~acc.out_last, reach, math.nan)
    window = ~np.isnan(m.win_lo)
    return {
        "rmse_rad": np.sqrt(acc.sum_e2 / count),
        "max_abs_error_rad": acc.max_e,
        "max_abs_torque_nm": acc.max_tau,
        "saturated_fraction": acc.sat / count,
        "kp_limit_hits": acc.hits[:, 0],
        "ki_limit_hits": acc.hits[:, 1],
        "kd_limit_hits": acc.hits[:, 2],
        "final_kp": acc.gains[:, 0],
        "final_ki": acc.gains[:, 1],
        "final_kd": acc.gains[:, 2],
        "overshoot_rad": np.where(step, np.where(seen, np.maximum(acc.overshoot, 0.0), 0.0), math.nan),
        "peak_speed_towards_target_rad_s": np.where(step, np.where(seen, np.maximum(acc.peak, 0.0), 0.0), math.nan),
        "reach_time_s": np.where(step, reach, math.nan),
        "max_abs_error_in_window_rad": np.where(window, acc.win_e, math.nan),
        "max_abs_deviation_in_window_rad": np.where(window & (m.pair >= 0), acc.win_dev, math.nan),
        "max_abs_wearer_torque_nm": acc.max_tau_h,
        "stale_fraction": acc.stale / count,
        "tripped": acc.tripped.copy(),
        "trip_time_s": acc.trip_t.copy(),
        "trip_reason": acc.reason.copy(),
        "diverged": acc.diverged.copy(),
    }


@dataclass(frozen=True)
class BatchResult:
    """Metrics of every case and the series of the recorded ones.

    Attributes:
        metrics: :data:`METRIC_NAMES` -> array of shape (N,).
        series: Case index -> :data:`SERIES_NAMES` -> array of shape (n_steps,).
        dt_s: Control period.
        n_steps: Ticks simulated.
        backend: ``"numba"`` or ``"numpy"``.
    """

    metrics: dict[str, np.ndarray]
    series: dict[int, dict[str, np.ndarray]] = field(default_factory=dict)
    dt_s: float = PERIOD_S
    n_steps: int = 0
    backend: str = "numpy"

    def __len__(self) -> int:
        return int(self.metrics["rmse_rad"].shape[0])

    def case_metrics(self, i: int) -> dict[str, float]:
        """The metrics of case ``i`` as plain floats."""
        return {k: float(v[i]) for k, v in self.metrics.items()}
