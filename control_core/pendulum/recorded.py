"""Trials and segments of a recorded session, from its sample columns.

A :class:`Segment` is a stretch of samples the identification treats as one piece:

- ``"release"``: a free swing (commanded torque zero), from the release tick on;
- ``"known-torque"``: the hold before a release, where the torque written to the
  actuator is recorded, the leg is still and the wearer relaxed. The lift before it is
  left out on purpose: its torque is a feedback of the measured state, and replaying
  it open-loop into the model is sensitive to its timing (a 1 ms actuator delay the
  model does not know biased K by up to 18 % in the benchmark), while the hold is
  static, so its timing does not matter;
- ``"tracking"``: a tracking session with recorded torque, wearer relaxed.

:func:`pendulum_trials` splits a pendulum session by the phase bits of
:mod:`control_core.pendulum.marking`. Its ``torque_nm`` is the torque as it acted on
the leg: the written torque delayed by ``actuator_delay_ticks``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from control_core.contract import SAMPLE_FIELDS
from control_core.pendulum.marking import phases_from_flags, trials_from_phases
from control_core.pendulum.protocol import PendulumPhase
from control_core.validation import ParameterError

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.int64]

SEGMENT_KINDS: tuple[str, ...] = ("release", "known-torque", "tracking")
"""What a segment is (see the module docstring)."""

REQUIRED_FIELDS: tuple[str, ...] = ("t_s", "q_rad", "qd_rad_s", "tau_nm", "flags")
"""Sample fields the readers need."""


@dataclass(frozen=True)
class Segment:
    """A contiguous run of samples.

    Attributes:
        kind: One of :data:`SEGMENT_KINDS`.
        t_s: Sample times (evenly spaced).
        angle_rad: Measured angle.
        velocity_rad_s: Measured velocity.
        torque_nm: Torque acting on the leg (the written torque, delayed as the
            actuator delays it).
        flags: Sample flag bits.
        trial: 0-based trial index (-1 when not part of a pendulum trial).
    """

    kind: str
    t_s: FloatArray
    angle_rad: FloatArray
    velocity_rad_s: FloatArray
    torque_nm: FloatArray
    flags: IntArray
    trial: int = -1

    def __post_init__(self) -> None:
        if self.kind not in SEGMENT_KINDS:
            raise ParameterError("kind", f"must be one of {', '.join(SEGMENT_KINDS)}, got {self.kind!r}")
        n = len(self.t_s)
        for name in ("angle_rad", "velocity_rad_s", "torque_nm", "flags"):
            if len(getattr(self, name)) != n:
                raise ParameterError(name, f"has {len(getattr(self, name))} samples, t_s has {n}")

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def duration_s(self) -> float:
        """Time from the first to the last sample."""
        return float(self.t_s[-1] - self.t_s[0]) if len(self.t_s) > 1 else 0.0


@dataclass(frozen=True)
class PendulumTrialData:
    """One trial: its free swing and the known-torque hold before it.

    Attributes:
        trial: 0-based trial index.
        release: The free swing.
        known_torque: The hold before the release (None when not recorded).
    """

    trial: int
    release: Segment
    known_torque: Segment | None


def columns_from_rows(rows: Sequence[Sequence[Any]]) -> dict[str, npt.NDArray[Any]]:
    """Sample tuples (``SAMPLE_FIELDS`` order) as one array per field."""
    block = np.asarray(rows, dtype=np.float64).reshape(-1, len(SAMPLE_FIELDS))
    columns: dict[str, npt.NDArray[Any]] = {name: block[:, i].copy() for i, name in enumerate(SAMPLE_FIELDS)}
    columns["tick"] = columns["tick"].astype(np.int64)
    columns["flags"] = columns["flags"].astype(np.int64)
    return columns


def _require(columns: Mapping[str, npt.ArrayLike]) -> dict[str, npt.NDArray[Any]]:
    missing = [name for name in REQUIRED_FIELDS if name not in columns]
    if missing:
        raise ParameterError("samples", f"missing fields: {', '.join(missing)}")
    out = {name: np.asarray(columns[name]) for name in REQUIRED_FIELDS}
    n = len(out["t_s"])
    if any(len(v) != n for v in out.values()):
        raise ParameterError("samples", "fields differ in length")
    return out


def applied_torque_nm(written_nm: npt.ArrayLike, actuator_delay_ticks: int = 0) -> FloatArray:
    """The torque acting on the leg: the written torque ``actuator_delay_ticks`` later (0 before)."""
    tau = np.asarray(written_nm, dtype=np.float64)
    if actuator_delay_ticks <= 0:
        return tau.copy()
    out = np.zeros_like(tau)
    out[actuator_delay_ticks:] = tau[:-actuator_delay_ticks]
    return out


def segment_from_columns(
    columns: Mapping[str, npt.ArrayLike],
    kind: str,
    mask: npt.NDArray[np.bool_] | None = None,
    *,
    actuator_delay_ticks: int = 0,
    trial: int = -1,
) -> Segment:
    """The samples selected by ``mask`` (all when None) as one segment."""
    cols = _require(columns)
    tau = applied_torque_nm(cols["tau_nm"], actuator_delay_ticks)
    sel = slice(None) if mask is None else np.asarray(mask, dtype=bool)
    return Segment(
        kind=kind,
        t_s=np.asarray(cols["t_s"], dtype=np.float64)[sel],
        angle_rad=np.asarray(cols["q_rad"], dtype=np.float64)[sel],
        velocity_rad_s=np.asarray(cols["qd_rad_s"], dtype=np.float64)[sel],
        torque_nm=tau[sel],
        flags=np.asarray(cols["flags"], dtype=np.int64)[sel],
        trial=trial,
    )


def pendulum_trials(columns: Mapping[str, npt.ArrayLike], *, actuator_delay_ticks: int = 0) -> list[PendulumTrialData]:
    """Split a recorded pendulum session into trials by the phase bits of ``flags``.

    A trial whose release was never reached (e.g. stopped during the lift) is left out;
    one whose release was cut (e-stop, fault) is kept with what was recorded, so that
    the identification can say why it refuses it.

    Raises:
        ParameterError: Fields are missing, or no sample is marked as a release.
    """
    cols = _require(columns)
    phases = phases_from_flags(cols["flags"])
    trials = trials_from_phases(phases)
    out: list[PendulumTrialData] = []
    for k in range(int(trials.max(initial=-1)) + 1):
        release = (trials == k) & (phases == int(PendulumPhase.RELEASE))
        if not np.any(release):
            continue
        before = (trials == k) & (phases == int(PendulumPhase.HOLD))
        known = (
            segment_from_columns(columns, "known-torque", before, actuator_delay_ticks=actuator_delay_ticks, trial=k)
            if np.any(before)
            else None
        )
        rel = segment_from_columns(columns, "release", release, actuator_delay_ticks=actuator_delay_ticks, trial=k)
        out.append(PendulumTrialData(k, rel, known))
    if not out:
        raise ParameterError("samples", "no sample is marked as a pendulum release (flags bits 11-13 = 3)")
    return out
