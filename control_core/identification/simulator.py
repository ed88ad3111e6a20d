"""The fitted model's simulation loop, compiled by numba when it is installed.

The refinement simulates every segment hundreds of times (each Jacobian column is a
simulation of every window); in plain Python a 3-trial spastic test took 5-25 s, most
of it in this loop. It is written once, over plain floats and sequences, for the
passive model and the one with a reflex: with numba (the ``identify`` extra) it runs
compiled on arrays, without it the same source runs as Python on lists.
:func:`control_core.identification.model.simulate_angles` is the entry point.
"""

from __future__ import annotations

import math
from collections.abc import Callable, MutableSequence, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def model_loop(
    coefficients: Sequence[float],
    reflex: Sequence[float],
    n_delay: int,
    q0: float,
    v0: float,
    taus: Sequence[float],
    substeps: int,
    out: MutableSequence[float],
    ring: MutableSequence[float],
    diverged: float,
) -> None:
    """Fill ``out`` with the angle at each sample: eq. 1 plus :func:`control_core.reflex.reflex_step`, inlined.

    ``coefficients`` = (1/J, tau_g, A, B, K, q_r, h, 1/eps, v_stick); ``reflex`` = (gain,
    threshold, cap, decay per sample), all zero for the passive model (its torque is
    then exactly 0); ``ring`` holds ``n_delay`` zeros (the delay line as a ring buffer
    instead of the step function's tuple; the arithmetic is the same, and a test holds
    the two against each other). ``v_stick`` 0 is the smooth friction ``A tanh(q'/eps)``;
    above 0 it is the stick-slip friction of :func:`control_core.plant.plant_step`
    (Karnopp: below ``v_stick`` the joint sticks while the net torque is within A).
    """
    inv_j, tau_g, a_c, b = coefficients[0], coefficients[1], coefficients[2], coefficients[3]
    k, q_r, h, inv_eps = coefficients[4], coefficients[5], coefficients[6], coefficients[7]
    v_stick = coefficients[8]
    gain, threshold, cap, decay = reflex[0], reflex[1], reflex[2], reflex[3]
    head = 0
    activation = 0.0
    q, v = q0, v0
    for i in range(len(taus)):
        if not abs(q) < diverged:
            break
        out[i] = q
        if n_delay:
            delayed = ring[head]
            ring[head] = -v
            head = head + 1 if head + 1 < n_delay else 0
        else:
            delayed = -v
        excess = delayed - threshold
        drive = min(gain * excess, cap) if excess > 0.0 else 0.0
        activation = drive + (activation - drive) * decay
        u = taus[i] + activation
        for _ in range(substeps):
            if v_stick > 0.0:
                applied = u - tau_g * math.cos(q) - k * (q - q_r)
                if abs(v) < v_stick and abs(applied) <= a_c:
                    v = 0.0
                else:
                    friction = a_c if (v if v != 0.0 else applied) > 0.0 else -a_c
                    moved = v + h * inv_j * (applied - friction - b * v)
                    # Friction cannot reverse the motion within one step.
                    v = 0.0 if v != 0.0 and v * moved < 0.0 and abs(applied) <= a_c else moved
            else:
                v += h * inv_j * (u - tau_g * math.cos(q) - a_c * math.tanh(v * inv_eps) - b * v - k * (q - q_r))
            q += h * v


PASSIVE = (0.0, 0.0, 0.0, 0.0)
"""The reflex of the passive model: no gain, no torque."""

_compiled: Callable[..., None] | bool | None = None


def _compiled_loop() -> Callable[..., None] | None:
    """The loop compiled by numba (cached on disk), or None without numba."""
    global _compiled
    if _compiled is None:
        try:
            from numba import njit
        except ImportError:
            _compiled = False
        else:
            _compiled = njit(cache=True)(model_loop)
    return None if isinstance(_compiled, bool) else _compiled


def simulate(
    coefficients: tuple[float, ...],
    reflex: tuple[float, float, float, float] | None,
    n_delay: int,
    q0: float,
    v0: float,
    torque_nm: FloatArray,
    substeps: int,
    diverged: float,
) -> FloatArray:
    """The angle at each sample (``diverged`` from where a candidate diverged on); ``reflex`` None: passive."""
    drive = PASSIVE if reflex is None else reflex
    delay = 0 if reflex is None else n_delay
    loop = _compiled_loop()
    if loop is not None:
        out_array = np.full(len(torque_nm), diverged)
        taus = np.ascontiguousarray(torque_nm, dtype=np.float64)
        coef, rflx = np.asarray(coefficients, dtype=np.float64), np.asarray(drive, dtype=np.float64)
        loop(coef, rflx, delay, float(q0), float(v0), taus, substeps, out_array, np.zeros(max(1, delay)), diverged)
        return out_array
    out: list[Any] = [diverged] * len(torque_nm)
    model_loop(
        coefficients, drive, delay, float(q0), float(v0), torque_nm.tolist(), substeps, out, [0.0] * delay, diverged
    )
    return np.asarray(out, dtype=np.float64)
