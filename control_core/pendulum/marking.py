"""How phases and trials of a pendulum test are marked in recorded sample rows.

The stored sample row has one integer of condition bits, ``flags``
(:class:`control_core.contract.SampleFlag`). A pendulum session marks its phase in the
contract's protocol-phase bits (:data:`~control_core.contract.PROTOCOL_PHASE_MASK`,
bits 11-13): 0 not in a pendulum protocol, 1 LIFT, 2 HOLD, 3 RELEASE, 4 RETURN, 5 DONE
(:class:`PendulumPhase`).

Trials are not numbered in the row: trial ``k`` (0-based) begins at the ``k``-th tick
whose phase is LIFT while the previous recorded tick's is not. The phase code is
stored at every tick, so a lost tick or a lost chunk cannot shift the numbering the
way a one-tick "trial start" bit could. The session's configuration keeps the
protocol under ``"pendulum"`` (:meth:`PendulumProtocol.to_dict`) so that a reader
knows the swing range and the settle thresholds that were used.

"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from control_core.contract import PROTOCOL_PHASE_MASK, PROTOCOL_PHASE_SHIFT
from control_core.pendulum.protocol import PendulumPhase

PHASE_SHIFT = PROTOCOL_PHASE_SHIFT
PHASE_MASK = PROTOCOL_PHASE_MASK

IntArray = npt.NDArray[np.int64]


def phase_flags(phase: PendulumPhase | int) -> int:
    """The ``flags`` bits that mark ``phase`` (0 for "not in a pendulum protocol")."""
    code = int(phase)
    if not 0 <= code <= 7:
        raise ValueError(f"phase code must be in [0, 7], got {code}")
    return code << PHASE_SHIFT


def phases_from_flags(flags: npt.ArrayLike) -> IntArray:
    """Phase code of every sample (0 where no pendulum phase is marked)."""
    return (np.asarray(flags, dtype=np.int64) & PHASE_MASK) >> PHASE_SHIFT


def trials_from_phases(phases: npt.ArrayLike) -> IntArray:
    """0-based trial index of every sample (-1 before the first lift).

    A trial starts at each sample whose phase is LIFT while the previous one's is not.
    """
    codes = np.asarray(phases, dtype=np.int64)
    lift = codes == int(PendulumPhase.LIFT)
    starts = lift & ~np.concatenate(([False], lift[:-1]))
    trials: IntArray = np.cumsum(starts, dtype=np.int64) - 1
    return trials
