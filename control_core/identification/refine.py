"""Second estimate: simulation-error refinement with ``scipy.optimize.least_squares``.

Each free swing (and each known-torque segment) is simulated from its measured start
with the candidate parameters and the recorded torque; a tracking session is cut into
windows of ``tracking_window_s``, each simulated from the measured (filtered) state at
its start, so that a drifting simulation cannot dominate. The residual is simulated
minus measured angle over every sample.

Standard errors come from the Jacobian at the solution. Simulation errors are strongly
correlated in time (a wrong parameter shifts a whole swing), so the textbook
``sqrt(diag(s^2 (J^T J)^-1))``, which takes every sample for an independent one, is
far too small: measured on random legs, its 95 % intervals held the truth in almost
no case. :func:`block_std_errors` is the sandwich form with the score summed over
blocks of :data:`STD_ERROR_BLOCK_S` (batch means): correlated errors inside a block
count once. The variance accounted for is ``VAF = 100 (1 - var(e) / var(q))`` over the free
swings (over all windows when there is none).

When the windows outnumber the model's parameters (a tracking session of more than a few
windows), the Jacobian is passed sparse and each step solved iteratively (``lsmr``): the
exact step's SVD of the dense samples-by-unknowns Jacobian grows with the square of the
windows, and a two-minute session (60 windows) took 48 s for one fit.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt
from scipy import sparse
from scipy.optimize import least_squares

from control_core.identification.errors import Cancelled, stop_if_cancelled
from control_core.identification.model import LOWER_BOUNDS, UPPER_BOUNDS, simulate_angles
from control_core.identification.options import IdentificationOptions
from control_core.identification.regression import derivatives
from control_core.pendulum.recorded import Segment

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class Window:
    """A piece of a segment simulated on its own.

    Attributes:
        q0_rad: Measured angle at its first sample.
        v0_rad_s: Filtered velocity at its first sample.
        torque_nm: Torque acting over each sample.
        measured_rad: Measured angle at each sample.
        is_release: Part of a free swing (counted in the VAF).
    """

    q0_rad: float
    v0_rad_s: float
    torque_nm: FloatArray
    measured_rad: FloatArray
    is_release: bool


@dataclass(frozen=True)
class RefineResult:
    """Outcome of the refinement (``start_velocities_rad_s``: fitted, one per window)."""

    params: dict[str, float]
    std_errors: dict[str, float]
    vaf_percent: float
    rms_error_rad: float
    n_samples: int
    nfev: int
    start_velocities_rad_s: tuple[float, ...] = ()
    jacobian: FloatArray | None = field(default=None, repr=False, compare=False)
    """The Jacobian at the values (samples x unknowns, the parameters first)."""
    residuals: FloatArray | None = field(default=None, repr=False, compare=False)
    """Simulated minus measured angle at the values, every window's samples in turn."""
    block: int = 1
    """Samples in a block of :func:`block_std_errors`."""

    def std_errors_with_jacobian_of(self, other: RefineResult) -> dict[str, float]:
        """Standard errors from these residuals and the Jacobian of ``other``, a fit of the
        same windows (its parameters first, the same names)."""
        if self.residuals is None or other.jacobian is None:
            raise ValueError("both fits must keep their residuals and Jacobian")
        se = block_std_errors(other.jacobian, self.residuals, self.block)[: len(other.std_errors)]
        return {n: float(v) for n, v in zip(other.std_errors, se, strict=True)}


def make_windows(segments: Sequence[Segment], dt_s: float, options: IdentificationOptions) -> list[Window]:
    """Windows of the segments (tracking segments cut, the others whole)."""
    windows: list[Window] = []
    for seg in segments:
        _, qd, _ = derivatives(seg, dt_s, options)
        n = len(seg)
        step = n if seg.kind != "tracking" else max(2, round(options.tracking_window_s / dt_s))
        for start in range(0, n - 1, step):
            stop = min(n, start + step)
            if stop - start < 2:
                continue
            windows.append(
                Window(
                    q0_rad=float(seg.angle_rad[start]),
                    v0_rad_s=float(qd[start]),
                    torque_nm=seg.torque_nm[start:stop],
                    measured_rad=seg.angle_rad[start:stop],
                    is_release=seg.kind == "release",
                )
            )
    return windows


def simulate_windows(
    params: dict[str, float], windows: Sequence[Window], dt_s: float, options: IdentificationOptions
) -> list[FloatArray]:
    """Simulated angles of every window from its measured start."""
    return [_sim_window(params, w, w.q0_rad, w.v0_rad_s, dt_s, options) for w in windows]


def vaf_percent(measured: FloatArray, simulated: FloatArray) -> float:
    """Variance accounted for, in percent (100 is a perfect fit)."""
    var = float(np.var(measured))
    if var == 0.0:
        return 0.0
    return 100.0 * (1.0 - float(np.var(measured - simulated)) / var)


def _sim_window(
    params: dict[str, float], w: Window, q0: float, v0: float, dt_s: float, options: IdentificationOptions
) -> FloatArray:
    return simulate_angles(
        params,
        q0,
        v0,
        w.torque_nm,
        dt_s,
        substeps=options.substeps,
        coulomb_smoothing_rad_s=options.coulomb_smoothing_rad_s,
        reflex=options.reflex if options.fit_reflex else None,
        stick_velocity_rad_s=options.stick_velocity_rad_s if options.friction_model == "stick-slip" else 0.0,
    )


class _Problem:
    """Residuals and a finite-difference Jacobian that knows its sparsity.

    The unknowns are the model parameters ``free`` followed by the initial velocity of
    every window (a nuisance value: the filtered velocity at a segment's edge is noisy,
    and a wrong start would bias the model; the initial angle is the measured one). A
    model parameter moves every window; a window's initial velocity moves only that
    window, so its Jacobian column costs one window's simulation.
    """

    def __init__(
        self,
        start: dict[str, float],
        free: Sequence[str],
        windows: Sequence[Window],
        dt_s: float,
        options: IdentificationOptions,
        cancelled: Cancelled | None = None,
    ) -> None:
        self.start, self.names, self.windows = dict(start), list(free), list(windows)
        self.dt_s, self.options, self.cancelled = dt_s, options, cancelled
        self.p = len(self.names)
        sizes = [w.measured_rad.size for w in self.windows]
        self.offsets = np.concatenate(([0], np.cumsum(sizes)))
        self.measured = np.concatenate([w.measured_rad for w in self.windows])
        self._cache: tuple[bytes, list[FloatArray]] | None = None

    def bounds(self) -> tuple[FloatArray, FloatArray]:
        lower = [LOWER_BOUNDS[n] for n in self.names]
        upper = [UPPER_BOUNDS[n] for n in self.names]
        lower += [w.v0_rad_s - 1.0 for w in self.windows]
        upper += [w.v0_rad_s + 1.0 for w in self.windows]
        return np.array(lower), np.array(upper)

    def x0(self) -> FloatArray:
        lower, upper = self.bounds()
        span = upper - lower
        x = [self.start[n] for n in self.names] + [w.v0_rad_s for w in self.windows]
        return np.asarray(np.clip(np.array(x), lower + 1e-6 * span, upper - 1e-6 * span), dtype=np.float64)

    def params(self, x: FloatArray) -> dict[str, float]:
        p = dict(self.start)
        p.update(zip(self.names, (float(v) for v in x[: self.p]), strict=True))
        return p

    def simulate(self, x: FloatArray) -> list[FloatArray]:
        key = x.tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1]
        stop_if_cancelled(self.cancelled)
        params = self.params(x)
        sims = [
            _sim_window(params, w, w.q0_rad, float(x[self.p + i]), self.dt_s, self.options)
            for i, w in enumerate(self.windows)
        ]
        self._cache = (key, sims)
        return sims

    def residuals(self, x: FloatArray) -> FloatArray:
        return np.asarray(np.concatenate(self.simulate(x)) - self.measured, dtype=np.float64)

    def _columns(self, x: FloatArray) -> tuple[FloatArray, list[FloatArray]]:
        """The Jacobian's model columns (every sample) and each window's initial-velocity column (its samples)."""
        base = np.concatenate(self.simulate(x))
        lower, upper = self.bounds()
        model = np.zeros((base.size, self.p))
        for j in range(self.p):
            stop_if_cancelled(self.cancelled)
            xj, h = _stepped(x, j, lower, upper)
            params = self.params(xj)
            moved = [
                _sim_window(params, w, w.q0_rad, float(x[self.p + i]), self.dt_s, self.options)
                for i, w in enumerate(self.windows)
            ]
            model[:, j] = (np.concatenate(moved) - base) / h
        params = self.params(x)
        starts: list[FloatArray] = []
        for i, w in enumerate(self.windows):
            col = self.p + i
            xk, h = _stepped(x, col, lower, upper)
            moved_w = _sim_window(params, w, w.q0_rad, float(xk[col]), self.dt_s, self.options)
            starts.append((moved_w - base[int(self.offsets[i]) : int(self.offsets[i + 1])]) / h)
        return model, starts

    def jacobian(self, x: FloatArray) -> FloatArray:
        model, starts = self._columns(x)
        jac = np.zeros((model.shape[0], x.size))
        jac[:, : self.p] = model
        for i, column in enumerate(starts):
            jac[int(self.offsets[i]) : int(self.offsets[i + 1]), self.p + i] = column
        return jac

    def sparse_jacobian(self, x: FloatArray) -> sparse.csr_matrix:
        """:meth:`jacobian` as a sparse matrix (each initial velocity moves its own window only)."""
        model, starts = self._columns(x)
        rows = np.arange(model.shape[0])
        window_of = np.repeat(np.arange(len(starts)), np.diff(self.offsets).astype(int))
        nuisance = sparse.csr_matrix((np.concatenate(starts), (rows, window_of)), shape=(model.shape[0], len(starts)))
        return sparse.hstack([sparse.csr_matrix(model), nuisance], format="csr")


def _stepped(x: FloatArray, j: int, lower: FloatArray, upper: FloatArray) -> tuple[FloatArray, float]:
    """``x`` with element ``j`` moved by a small step inside the bounds, and the signed step."""
    h = 1e-6 * max(abs(float(x[j])), 1e-2)
    if x[j] + h > upper[j]:
        h = -h
    moved = x.copy()
    moved[j] += h
    return moved, h


STD_ERROR_BLOCK_S = 0.5
"""Length of the blocks over which the score is summed for the standard errors."""


def block_std_errors(jac: FloatArray, residuals: FloatArray, block: int) -> FloatArray:
    """Standard errors of least squares with errors correlated within ``block`` samples.

    ``cov = (J^T J)^-1 S (J^T J)^-1`` with ``S = sum_b g_b g_b^T`` and ``g_b`` the sum of
    ``J_t r_t`` over block ``b``; blocks are consecutive samples (a short last block
    joins the one before). Infinite where ``J^T J`` is singular.
    """
    m, n = jac.shape
    try:
        bread = np.linalg.inv(jac.T @ jac)
    except np.linalg.LinAlgError:
        return np.full(n, np.inf)
    score = jac * residuals[:, None]
    edges = list(range(0, m, max(1, block)))
    if len(edges) > 1 and m - edges[-1] < max(1, block) // 2:
        edges.pop()
    sums = np.add.reduceat(score, edges, axis=0)
    dof = m / max(1, m - n)
    cov = bread @ (sums.T @ sums) @ bread * dof
    return np.asarray(np.sqrt(np.clip(np.diag(cov), 0.0, None)), dtype=np.float64)


def refine(
    start: dict[str, float],
    free: Sequence[str],
    windows: Sequence[Window],
    dt_s: float,
    options: IdentificationOptions,
    *,
    cancelled: Cancelled | None = None,
) -> RefineResult:
    """Minimise the simulation error over the ``free`` parameters, from ``start``.

    Raises:
        IdentificationCancelledError: ``cancelled`` said so (asked before each simulation of
            every window and each parameter's column of the Jacobian).
    """
    problem = _Problem(start, free, windows, dt_s, options, cancelled)
    many = len(windows) > len(free)
    fit = least_squares(
        problem.residuals,
        problem.x0(),
        jac=problem.sparse_jacobian if many else problem.jacobian,
        bounds=problem.bounds(),
        x_scale="jac",
        max_nfev=options.max_nfev,
        tr_solver="lsmr" if many else "exact",
    )
    jac = fit.jac.toarray() if many else fit.jac
    params = problem.params(fit.x)
    simulated = problem.simulate(fit.x)
    release = [i for i, w in enumerate(windows) if w.is_release] or list(range(len(windows)))
    vaf = vaf_percent(
        np.concatenate([windows[i].measured_rad for i in release]), np.concatenate([simulated[i] for i in release])
    )
    m = fit.fun.size
    block = round(STD_ERROR_BLOCK_S / dt_s)
    se = block_std_errors(jac, fit.fun, block)[: problem.p]
    return RefineResult(
        params=params,
        std_errors={n: float(v) for n, v in zip(problem.names, se, strict=True)},
        vaf_percent=vaf,
        rms_error_rad=float(np.sqrt(np.mean(fit.fun**2))),
        n_samples=int(m),
        nfev=int(fit.nfev),
        start_velocities_rad_s=tuple(float(v) for v in fit.x[problem.p :]),
        jacobian=jac,
        residuals=fit.fun,
        block=block,
    )
