"""The identification figure: measured free swings, the fitted model, indices, parameters.

Drawn with matplotlib's object API (no pyplot state), written as PNG or PDF by the file
suffix; used by ``orthosis identify``, the server's identification answers and reports.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import numpy.typing as npt

from control_core.pendulum.indices import PendulumIndices
from control_core.plant import PlantParams
from sessions.reports.literal_text import literal_text

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from control_core.identification import IdentificationOptions, IdentificationResult
    from control_core.pendulum.recorded import Segment

_SYMBOL_FIELD = {
    "J": "inertia_kgm2",
    "tau_g": "gravity_torque_nm",
    "A": "coulomb_nm",
    "B": "viscous_nm_s_rad",
    "K": "stiffness_nm_rad",
    "q_r": "rest_angle_rad",
}


@literal_text
def plot_fit(
    result: IdentificationResult,
    releases: Sequence[Segment],
    out_path: str | Path | None = None,
    *,
    current_model: PlantParams | None = None,
    indices: Sequence[PendulumIndices | None] = (),
    options: IdentificationOptions | None = None,
    title: str = "",
) -> Figure:
    """The measured free swings with the fitted model overlaid, indices and parameters.

    Args:
        result: The identification.
        releases: Free swings to draw (each from its release, time from 0).
        out_path: Write the figure here (PNG, PDF... by the suffix); None: do not write.
        current_model: Model the parameters are compared with (e.g. the subject's).
        indices: Indices of each release (None where they could not be computed).
        options: Options the fit used (filter and integration of the model).
        title: Figure title.

    Returns:
        The figure (a plain :class:`matplotlib.figure.Figure`, no pyplot state).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from control_core.identification import IdentificationOptions

    opts = options or IdentificationOptions(fit_reflex=result.has_reflex)
    fig = Figure(figsize=(12.0, 6.5), layout="constrained")
    FigureCanvasAgg(fig)
    grid = fig.add_gridspec(2, 2, width_ratios=(1.7, 1.0), height_ratios=(3.0, 1.0))
    ax, ax_res, ax_tab = fig.add_subplot(grid[0, 0]), fig.add_subplot(grid[1, 0]), fig.add_subplot(grid[:, 1])
    for k, (seg, sim) in enumerate(zip(releases, model_swings(result, releases, opts), strict=True)):
        t = seg.t_s - seg.t_s[0]
        label = f"trial {seg.trial + 1}" if seg.trial >= 0 else f"swing {k + 1}"
        line = ax.plot(t, seg.angle_rad, lw=1.2, label=f"{label} measured")[0]
        ax.plot(t, sim, ls="--", lw=1.0, color=line.get_color(), label=f"{label} model")
        ax_res.plot(t, 1000.0 * (seg.angle_rad - sim), lw=0.8, color=line.get_color())
    ax.set_ylabel("knee angle q (rad)")
    ax.set_title(f"free swing and fitted eq. 1 (VAF {result.vaf_percent:.2f} %)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3)
    ax_res.set_xlabel("time from release (s)")
    ax_res.set_ylabel("residual (mrad)")
    ax_res.grid(alpha=0.3)
    _draw_table(ax_tab, result, current_model, indices)
    if title:
        fig.suptitle(title)
    if out_path is not None:
        fig.savefig(out_path, dpi=120)
    return fig


def model_swings(
    result: IdentificationResult, releases: Sequence[Segment], options: IdentificationOptions
) -> list[npt.NDArray[np.float64]]:
    """The fitted model's angle at every sample of each free swing (from its measured start).

    Each swing starts at its fitted release velocity when the fit gives one per swing,
    with the friction model the fit kept.
    """
    from control_core.identification.refine import make_windows, simulate_windows

    starts = result.release_start_velocities_rad_s
    options = replace(options, friction_model=result.friction_model)
    out = []
    for k, seg in enumerate(releases):
        dt = seg.duration_s / max(1, len(seg) - 1)
        window = make_windows([seg], dt, options)[0]
        if len(starts) == len(releases):
            window = replace(window, v0_rad_s=starts[k])
        out.append(np.asarray(simulate_windows(result.params, [window], dt, options)[0], dtype=np.float64))
    return out


def _draw_table(
    ax: Any, result: IdentificationResult, current: PlantParams | None, indices: Sequence[PendulumIndices | None]
) -> None:
    ax.axis("off")
    params = ax.table(
        cellText=[list(row) for row in parameter_rows(result, current)],
        colLabels=["", "identified", "std err", "current", "unit"],
        bbox=(0.0, 0.55, 1.0, 0.42),
    )
    params.auto_set_font_size(False)
    params.set_fontsize(8)
    ax.text(
        0.0,
        0.5,
        f"scale: {result.scale_source}; {result.n_samples} samples in {result.n_segments} segments",
        transform=ax.transAxes,
        fontsize=8,
    )
    rows = [index_row(k, ix) for k, ix in enumerate(indices)]
    if rows:
        table = ax.table(
            cellText=rows,
            colLabels=["trial", "R2", "R2n", "rev.", "T1 (s)", "settle (s)", "rest (rad)"],
            bbox=(0.0, 0.45 - 0.06 * (len(rows) + 1), 1.0, 0.06 * (len(rows) + 1)),
        )
        table.auto_set_font_size(False)
        table.set_fontsize(8)


def index_row(k: int, ix: PendulumIndices | None) -> list[str]:
    """Text cells of one trial's indices (dashes when they are not available)."""
    if ix is None:
        return [str(k + 1), *(["-"] * 6)]
    period = "-" if ix.first_period_s is None else f"{ix.first_period_s:.2f}"
    return [
        str(k + 1),
        f"{ix.r2:.2f}",
        f"{ix.r2_normalised:.2f}",
        str(ix.oscillation_count),
        period,
        f"{ix.duration_s:.1f}",
        f"{ix.plateau_angle_rad:.3f}",
    ]


def parameter_rows(result: IdentificationResult, current: PlantParams | None) -> list[tuple[str, str, str, str, str]]:
    """(name, identified, std err, current, unit) text of every identified parameter."""
    from control_core.identification.model import PARAM_UNITS

    out = []
    for name, value in result.params.items():
        se = result.std_errors.get(name)
        field = _SYMBOL_FIELD.get(name)
        cur = "-" if current is None or field is None else f"{getattr(current, field):.4g}"
        se_text = "fixed" if se is None else f"{se:.2g}"
        out.append((name, f"{value:.4g}", se_text, cur, PARAM_UNITS[name]))
    return out
