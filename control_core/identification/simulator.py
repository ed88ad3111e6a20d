"""The fitted model's simulation loops, compiled by numba when it is installed.

The refinement simulates every segment hundreds of times (each Jacobian column is a
simulation of every window); in plain Python a 3-trial spastic test took 5-25 s, most
of it in these loops. Each loop is written once, over plain floats and sequences: with
numba (the ``identify`` extra) it runs compiled on arrays, without it the same source
runs as Python on lists. :func:`control_core.identification.model.simulate_angles` is
the entry point.
"""

from __future__ import annotations

import math
from collections.abc import Callable, MutableSequence, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def passive_loop(
    coefficients: Sequence[float],
    q0: float,
    v0: float,
    taus: Sequence[float],
    substeps: int,
    out: MutableSequence[float],
    diverged: float,
) -> None:
    """Fill ``out`` with the angle at each sample; ``coefficients`` = (1/J, tau_g, A, B, K, q_r, h, 1/eps)."""
    inv_j, tau_g, a_c, b = coefficients[0], coefficients[1], coefficients[2], coefficients[3]
    k, q_r, h, inv_eps = coefficients[4], coefficients[5], coefficients[6], coefficients[7]
    q, v = q0, v0
    for i in range(len(taus)):
        if not abs(q) < diverged:
            break
        out[i] = q
        u = taus[i]
        for _ in range(substeps):
            v += h * inv_j * (u - tau_g * math.cos(q) - a_c * math.tanh(v * inv_eps) - b * v - k * (q - q_r))
            q += h * v


def reflex_loop(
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
    """The passive loop plus :func:`control_core.reflex.reflex_step`, inlined.

    ``reflex`` = (gain, threshold, cap, decay per sample); ``ring`` holds ``n_delay``
    zeros (the delay line as a ring buffer instead of the step function's tuple; the
    arithmetic is the same, and a test holds the two against each other).
    """
    inv_j, tau_g, a_c, b = coefficients[0], coefficients[1], coefficients[2], coefficients[3]
    k, q_r, h, inv_eps = coefficients[4], coefficients[5], coefficients[6], coefficients[7]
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
            v += h * inv_j * (u - tau_g * math.cos(q) - a_c * math.tanh(v * inv_eps) - b * v - k * (q - q_r))
            q += h * v


_compiled: tuple[Callable[..., None], Callable[..., None]] | bool | None = None


def _compiled_loops() -> tuple[Callable[..., None], Callable[..., None]] | None:
    """The loops compiled by numba (cached on disk), or None without numba."""
    global _compiled
    if _compiled is None:
        try:
            from numba import njit
        except ImportError:
            _compiled = False
        else:
            _compiled = (njit(cache=True)(passive_loop), njit(cache=True)(reflex_loop))
    return _compiled if isinstance(_compiled, tuple) else None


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
    """The angle at each sample (``diverged`` from where a candidate diverged on)."""
    loops = _compiled_loops()
    n = len(torque_nm)
    if loops is not None:
        out_array = np.full(n, diverged)
        taus = np.ascontiguousarray(torque_nm, dtype=np.float64)
        coef = np.asarray(coefficients, dtype=np.float64)
        if reflex is None:
            loops[0](coef, float(q0), float(v0), taus, substeps, out_array, diverged)
        else:
            ring_array = np.zeros(max(1, n_delay))
            rflx = np.asarray(reflex, dtype=np.float64)
            loops[1](coef, rflx, n_delay, float(q0), float(v0), taus, substeps, out_array, ring_array, diverged)
        return out_array
    out: list[Any] = [diverged] * n
    taus_list = torque_nm.tolist()
    if reflex is None:
        passive_loop(coefficients, float(q0), float(v0), taus_list, substeps, out, diverged)
    else:
        ring = [0.0] * n_delay
        reflex_loop(coefficients, reflex, n_delay, float(q0), float(v0), taus_list, substeps, out, ring, diverged)
    return np.asarray(out, dtype=np.float64)
