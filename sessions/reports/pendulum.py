"""A recorded pendulum test, analysed: trials, clinical indices, the fit and its curves.

One pipeline for the server's identification answers (and any report): from a
session's configuration and sample columns to plain JSON.

- :func:`trial_summaries`: each trial's release with its indices (no scipy needed);
- :func:`precheck`: the identification's checks, fast, before a fit is started;
- :func:`analyse`: indices, the identified model (scipy), the fitted curve of every
  free swing, the model the session ran with and the overrides accepting it would set.

Refusals are :class:`~control_core.identification.errors.IdentificationError`
(``cannot identify: ...``). ``reflex=None`` ("auto") fits the passive model and, when
the data refuse it, the model with a stretch reflex.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from control_core.contract import PERIOD_S
from control_core.identification.errors import Cancelled, IdentificationError
from control_core.pendulum.indices import PendulumIndexError, pendulum_indices
from control_core.pendulum.marking import phases_from_flags
from control_core.pendulum.protocol import PendulumPhase, PendulumProtocol
from control_core.pendulum.recorded import PendulumTrialData, pendulum_trials
from control_core.plant import PlantParams
from control_core.subject import SUBJECT_FIELD_RANGES, SubjectParams
from control_core.validation import ParameterError

if TYPE_CHECKING:
    from control_core.identification import IdentificationOptions, IdentificationResult

OVERRIDE_OF_SYMBOL: dict[str, str] = {
    "J": "inertia_override_kgm2",
    "tau_g": "gravity_torque_override_nm",
    "A": "coulomb_nm",
    "B": "viscous_nm_s_rad",
    "K": "stiffness_nm_rad",
    "q_r": "rest_angle_rad",
}
"""The subject override that takes each identified parameter."""

SCALES: dict[str, str] = {"hold": "known-torque segment", "anthropometric": "anthropometric J"}
"""Request names of the scale sources."""

CURVE_POINTS = 800
"""Largest number of points of each trial's curves in the answer."""

MAX_FILLED_GAP_PERIODS = 10
"""Longest run of skipped deadlines filled in by interpolation before identification."""


def fill_skipped_ticks(
    columns: Mapping[str, npt.NDArray[Any]], period_s: float, max_gap_periods: int = MAX_FILLED_GAP_PERIODS
) -> tuple[dict[str, npt.NDArray[Any]], int]:
    """The samples with each short gap of skipped deadlines filled in; how many were filled.

    When the loop skips deadlines (a stall of the machine) the session time jumps by
    the periods it missed, and a release is no longer evenly sampled. Every gap of at
    most ``max_gap_periods`` is filled by linear interpolation of the angle, velocity
    and torque (the flags of the sample before), wherever it lies; a longer gap is left
    as it is, and only the trial whose hold or release holds it cannot be identified
    (:func:`uneven_part`). Time running backwards leaves the columns unchanged.
    """
    t = np.asarray(columns["t_s"], dtype=np.float64)
    out = {k: np.asarray(v) for k, v in columns.items()}
    if t.size < 2:
        return out, 0
    steps = np.rint(np.diff(t) / period_s).astype(np.int64)
    if np.any(steps < 1):
        return out, 0
    filled_steps = np.where(steps <= max_gap_periods, steps, 1)
    if np.all(filled_steps == 1):
        return out, 0
    ticks = np.concatenate(([0], np.cumsum(filled_steps)))
    grid = np.arange(int(ticks[-1]) + 1)
    before = np.searchsorted(ticks, grid, side="right") - 1
    # Time on the grid: from the sample before, plus the periods since it (a long gap
    # keeps its jump, since it stays one step of the grid).
    t_grid = t[before] + (grid - ticks[before]) * period_s
    for name, values in columns.items():
        v = np.asarray(values)
        if name in ("q_rad", "qd_rad_s", "tau_nm"):
            out[name] = np.interp(grid, ticks, v.astype(np.float64))
        else:
            out[name] = v[before]
    out["t_s"] = t_grid
    if "tick" in out:
        tick = np.asarray(columns["tick"])
        out["tick"] = tick[before] + (grid - ticks[before])
    return out, int(grid.size - t.size)


def uneven_part(trial: PendulumTrialData, period_s: float) -> str | None:
    """Why a trial cannot be identified after filling (a long gap in its hold or release), or None."""
    parts = (("hold", trial.known_torque), ("release", trial.release))
    for name, segment in parts:
        if segment is None or len(segment) < 2:
            continue
        missed = int(np.rint(np.diff(segment.t_s) / period_s).max()) - 1
        if missed > 0:
            limit = MAX_FILLED_GAP_PERIODS
            return f"trial {trial.trial + 1}: {missed} ticks missing in its {name} (at most {limit} are filled)"
    return None


@dataclass(frozen=True)
class PendulumRecord:
    """A recorded session's configuration and samples (a pendulum test or a tracking session)."""

    config: Mapping[str, Any]
    columns: Mapping[str, npt.NDArray[Any]]

    @property
    def protocol(self) -> PendulumProtocol | None:
        raw = self.config.get("pendulum")
        return PendulumProtocol(**raw) if isinstance(raw, dict) else None

    def even_columns(self) -> tuple[dict[str, npt.NDArray[Any]], int]:
        """The columns with short gaps of skipped deadlines filled in (:func:`fill_skipped_ticks`), made once."""
        return self._even

    @cached_property
    def _even(self) -> tuple[dict[str, npt.NDArray[Any]], int]:
        return fill_skipped_ticks(self.columns, float(self.config.get("period_s") or PERIOD_S))

    @property
    def model(self) -> PlantParams | None:
        """The plant of the subject the session ran with."""
        raw = self.config.get("subject")
        return SubjectParams(**raw).plant() if isinstance(raw, dict) else None


def _trials(record: PendulumRecord, wanted: Sequence[int] | None) -> tuple[list[PendulumTrialData], list[str]]:
    """The trials whose release ended by the protocol and that are evenly sampled, and why others were left out.

    A release cut by a stop is left out silently (the test's ending says so); a trial
    with a gap too long to fill is left out with its reason, unless it was asked for.
    """
    period = float(record.config.get("period_s") or PERIOD_S)
    try:
        trials = pendulum_trials(record.even_columns()[0])
    except ParameterError as exc:
        raise IdentificationError(exc.reason) from None
    phases = phases_from_flags(record.columns["flags"])
    last_phase = int(phases[-1]) if len(phases) else 0
    complete = [t for t in trials if t.trial < len(trials) - 1 or last_phase != PendulumPhase.RELEASE]
    if wanted:
        known = {t.trial + 1: t for t in complete}
        missing = [n for n in wanted if n not in known]
        if missing:
            raise IdentificationError(f"no complete trial {missing[0]} (complete: {sorted(known)})")
        for n in wanted:
            reason = uneven_part(known[n], period)
            if reason is not None:
                raise IdentificationError(f"uneven sampling in {reason}")
        return [known[n] for n in wanted], []
    if not complete:
        raise IdentificationError("no trial's release ran to its end")
    reasons = [uneven_part(t, period) for t in complete]
    left_out = [r for r in reasons if r is not None]
    usable = [t for t, r in zip(complete, reasons, strict=True) if r is None]
    if not usable:
        raise IdentificationError(f"uneven sampling in every trial: {'; '.join(left_out)}")
    return usable, left_out


def _stride(n: int, points: int) -> int:
    return max(1, math.ceil(n / points))


def trial_summaries(record: PendulumRecord, points: int = CURVE_POINTS) -> list[dict[str, Any]]:
    """Every trial's release (time from the release, measured angle) and its indices."""
    try:
        trials = pendulum_trials(record.columns)
    except ParameterError:
        return []
    out = []
    for t in trials:
        rel = t.release
        k = _stride(len(rel), points)
        entry: dict[str, Any] = {
            "trial": t.trial + 1,
            "release_t_s": float(rel.t_s[0]),
            "duration_s": rel.duration_s,
            "t_s": (rel.t_s[::k] - rel.t_s[0]).tolist(),
            "q_rad": rel.angle_rad[::k].tolist(),
            "indices": None,
            "indices_error": None,
        }
        try:
            entry["indices"] = pendulum_indices(rel.t_s, rel.angle_rad, rel.velocity_rad_s).to_dict()
        except PendulumIndexError as exc:
            entry["indices_error"] = str(exc)
        out.append(entry)
    return out


def options_for(record: PendulumRecord, *, reflex: bool) -> IdentificationOptions:
    """Identification options for this session: its swing range is the range checked."""
    from control_core.identification import IdentificationOptions

    protocol = record.protocol
    return IdentificationOptions(
        fit_reflex=reflex,
        rom_min_rad=None if protocol is None else protocol.swing_min_rad,
        rom_max_rad=None if protocol is None else protocol.swing_max_rad,
    )


def _inertia(record: PendulumRecord, scale: str) -> float | None:
    if scale != "anthropometric":
        return None
    model = record.model
    if model is None:
        raise IdentificationError("the session keeps no subject: the anthropometric J is not known")
    return model.inertia_kgm2


def precheck(
    record: PendulumRecord, *, scale: str = "hold", trials: Sequence[int] | None = None, reflex: bool | None = None
) -> None:
    """The identification's checks on the chosen trials (no fit; milliseconds).

    ``reflex`` as for :func:`analyse`: the checks are those of the model that will be
    fitted last, the reflex model unless ``reflex`` is False (a spastic swing braked
    before it reverses passes them; the passive model's need one reversal).

    Raises:
        IdentificationError: The reason the data cannot be identified.
    """
    from control_core.identification import check_pendulum

    chosen, _ = _trials(record, trials)
    options = options_for(record, reflex=reflex is not False)
    check_pendulum(chosen, scale=SCALES[scale], inertia_kgm2=_inertia(record, scale), options=options)


def _fit(
    record: PendulumRecord,
    chosen: list[PendulumTrialData],
    scale: str,
    reflex: bool | None,
    cancelled: Cancelled | None = None,
) -> tuple[IdentificationResult, IdentificationOptions]:
    from control_core.identification import identify_pendulum

    inertia = _inertia(record, scale)
    attempts = [False, True] if reflex is None else [reflex]
    for i, with_reflex in enumerate(attempts):
        options = options_for(record, reflex=with_reflex)
        try:
            fit = identify_pendulum(
                chosen, scale=SCALES[scale], inertia_kgm2=inertia, options=options, cancelled=cancelled
            )
            return fit, options
        except IdentificationError:
            if i == len(attempts) - 1:
                raise
    raise AssertionError("unreachable")


def proposed_overrides(result: IdentificationResult, base: Mapping[str, Any]) -> dict[str, Any]:
    """``base`` overrides with the identified values (J only when it was fitted)."""
    out = dict(base)
    for symbol, field in OVERRIDE_OF_SYMBOL.items():
        if symbol == "J" and result.std_errors.get("J") is None and result.scale_source == "anthropometric J":
            continue
        out[field] = float(result.params[symbol])
    return out


def out_of_range(overrides: Mapping[str, Any]) -> list[str]:
    """The overrides outside the bounds a subject may have, as readable text."""
    bad = []
    for field in OVERRIDE_OF_SYMBOL.values():
        value = overrides.get(field)
        lo, hi = SUBJECT_FIELD_RANGES[field]
        if value is not None and not lo <= value <= hi:
            bad.append(f"{field} = {value:.4g} is outside [{lo:g}, {hi:g}]")
    return bad


def analyse(
    record: PendulumRecord,
    *,
    scale: str = "hold",
    reflex: bool | None = None,
    trials: Sequence[int] | None = None,
    base_overrides: Mapping[str, Any] | None = None,
    points: int = CURVE_POINTS,
    cancelled: Cancelled | None = None,
) -> dict[str, Any]:
    """Indices, the identified model and the fitted curves (see the module docstring).

    ``cancelled`` is asked during the fit: True stops it.

    Raises:
        IdentificationError: The data cannot be identified.
        IdentificationCancelledError: ``cancelled`` said so.
    """
    from sessions.reports.identification import model_swings

    chosen, left_out = _trials(record, trials)
    result, options = _fit(record, chosen, scale, reflex, cancelled)
    releases = [t.release for t in chosen]
    curves = []
    for t, sim in zip(chosen, model_swings(result, releases, options), strict=True):
        rel = t.release
        k = _stride(len(sim), points)
        curves.append(
            {"trial": t.trial + 1, "t_s": (rel.t_s[: len(sim) : k] - rel.t_s[0]).tolist(), "q_rad": sim[::k].tolist()}
        )
    indices: list[dict[str, Any]] = []
    r2: list[float] = []
    for t in chosen:
        try:
            ix = pendulum_indices(t.release.t_s, t.release.angle_rad, t.release.velocity_rad_s)
        except PendulumIndexError:
            indices.append({"trial": t.trial + 1, "indices": None})
            continue
        r2.append(ix.r2)
        indices.append({"trial": t.trial + 1, "indices": ix.to_dict()})
    model = record.model
    proposed = proposed_overrides(result, base_overrides or {})
    return {
        "identification": result.to_dict(),
        "reflex_fitted": result.has_reflex,
        "trials": [t.trial + 1 for t in chosen],
        "left_out": left_out,
        "indices": indices,
        "r2_mean": float(np.mean(r2)) if r2 else None,
        "fit": curves,
        "filled_samples": record.even_columns()[1],
        "current": None if model is None else model.paper_symbols(),
        "proposed_overrides": proposed,
        "out_of_range": out_of_range(proposed),
    }
