"""The pendulum test on the orthosis: protocol, offline simulation, clinical indices.

- :mod:`~control_core.pendulum.protocol`: :class:`PendulumProtocol` and the pure phase
  logic (target, torque authority, end of each phase).
- :mod:`~control_core.pendulum.settle`: the settle test of the free swing.
- :mod:`~control_core.pendulum.controller`: :func:`pendulum_step`, the protocol as a
  per-tick controller (used by the real-time loop and the offline simulator alike).
- :mod:`~control_core.pendulum.marking`: phase bits in the recorded ``flags``.
- :mod:`~control_core.pendulum.simulate`: an offline session as sample rows.
- :mod:`~control_core.pendulum.recorded`: trials and segments from recorded samples.
- :mod:`~control_core.pendulum.indices`: R2 and the other clinical indices.

Nothing here needs scipy (identification, in :mod:`control_core.identification`, does).
"""

from control_core.pendulum.controller import PendulumCommand, PendulumState, pendulum_init, pendulum_step
from control_core.pendulum.indices import PendulumIndexError, PendulumIndices, pendulum_indices
from control_core.pendulum.marking import PHASE_MASK, phase_flags, phases_from_flags, trials_from_phases
from control_core.pendulum.protocol import PendulumPhase, PendulumProtocol, feasible_start_angle_rad
from control_core.pendulum.simulate import PendulumRecording, PendulumSimConfig, rest_angle_rad, simulate_pendulum

__all__ = [
    "PHASE_MASK",
    "PendulumCommand",
    "PendulumIndexError",
    "PendulumIndices",
    "PendulumPhase",
    "PendulumProtocol",
    "PendulumRecording",
    "PendulumSimConfig",
    "PendulumState",
    "feasible_start_angle_rad",
    "pendulum_indices",
    "pendulum_init",
    "pendulum_step",
    "phase_flags",
    "phases_from_flags",
    "rest_angle_rad",
    "simulate_pendulum",
    "trials_from_phases",
]
