"""PNG figures corresponding to the paper's Figs. 4-8.

Matplotlib's object-oriented API on the Agg canvas (no pyplot, no global backend
state), so figures can be drawn from any thread and without a display. Matplotlib is
imported when the first figure is drawn, not with this module: the reproduction forks
its drawing processes before it loads the simulator, and only they pay for it
(:mod:`orthosis.reproduce.drawing`).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from control_core.controllers import CONTROLLER_KINDS
from paper.experiments import Run

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

COLOURS = {"pid": "tab:blue", "apid": "tab:orange", "psmc": "tab:green", "apsmc": "tab:red"}
LABELS = {"pid": "PID", "apid": "APID", "psmc": "PSMC", "apsmc": "APSMC"}

FIGURE_FILES: dict[str, str] = {
    "fig4": "fig4_tracking_A.png",
    "fig5": "fig5_tracking_B.png",
    "fig6": "fig6_gains.png",
    "fig7": "fig7_disturbance.png",
    "fig8": "fig8_safety.png",
}
"""File name of each figure, keyed by the paper's figure number."""


def _figure(figsize: tuple[float, float]) -> Figure:
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def _save(fig: Figure, path: Path, *, top_in: float = 0.4, right_in: float = 0.15, hspace: float = 0.2) -> Path:
    """Lay the figure out with fixed margins (inches) and write it.

    The margins are what ``tight_layout`` finds for these figures (their labels and
    titles are fixed; tick labels differ by a digit at most) plus a little room: it
    would cost a whole extra drawing pass per figure, 40 % of the figures' time.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    w_in, h_in = fig.get_size_inches()
    fig.subplots_adjust(
        left=0.85 / w_in, right=1.0 - right_in / w_in, bottom=0.6 / h_in, top=1.0 - top_in / h_in,
        hspace=hspace, wspace=0.2,
    )  # fmt: skip
    fig.savefig(path, dpi=110)
    return path


def _index(runs: list[Run], experiment: str) -> dict[tuple[str, str], Run]:
    return {(r.spec.subject, r.spec.controller.kind): r for r in runs if r.spec.experiment == experiment}


def tracking_figure(runs: list[Run], subject: str, path: Path) -> Path:
    """Figs. 4/5: tracking angle (a) and error (b) of the four laws on one subject."""
    by = _index(runs, "tracking")
    fig = _figure((9, 6))
    ax_q, ax_e = fig.subplots(2, 1, sharex=True)
    first = by[(subject, "pid")].result
    ax_q.plot(first["t_s"], first["q_des_rad"], "k--", lw=1.2, label="desired")
    for kind in CONTROLLER_KINDS:
        res = by[(subject, kind)].result
        rmse = res.rmse_rad()
        ax_q.plot(res["t_s"], res["q_true_rad"], color=COLOURS[kind], lw=0.9, label=LABELS[kind])
        ax_e.plot(
            res["t_s"], res.true_error_rad, color=COLOURS[kind], lw=0.9, label=f"{LABELS[kind]} (RMSE {rmse:.4f})"
        )
    ax_q.set_ylabel("knee angle (rad)")
    ax_q.set_title(f"(a) Tracking angle, subject {subject} (default preset)")
    ax_e.set_ylabel("error q_d - q (rad)")
    ax_e.set_xlabel("time (s)")
    ax_e.set_title("(b) Tracking error")
    for ax in (ax_q, ax_e):
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8, ncol=5 if ax is ax_q else 2)
    return _save(fig, path)


def gains_figure(runs: list[Run], path: Path) -> Path:
    """Fig. 6: Kp, Ki, Kd of APID and APSMC, both subjects, both presets."""
    default = _index(runs, "tracking")
    paper = _index(runs, "tracking-paper")
    fig = _figure((10, 8))
    fig.suptitle("Gain variation during tracking: (a) proportional, (b) integral, (c) derivative")
    axes = fig.subplots(3, 2, sharex=True)
    for col, subject in enumerate(("A", "B")):
        for row, (gain, unit) in enumerate((("kp", "N m/rad"), ("ki", "N m/(rad s)"), ("kd", "N m s/rad"))):
            ax: Axes = axes[row][col]
            for kind in ("apid", "apsmc"):
                d = default[(subject, kind)].result
                p = paper[(subject, kind)].result
                ax.plot(d["t_s"], d[gain], color=COLOURS[kind], lw=1.0, label=f"{LABELS[kind]} default")
                ax.plot(p["t_s"], p[gain], color=COLOURS[kind], lw=1.0, ls="--", label=f"{LABELS[kind]} paper (λ 30)")
            ax.set_ylabel(f"({'abc'[row]}) {gain.upper()[0]}{gain[1]} ({unit})")
            ax.grid(alpha=0.3)
            if row == 0:
                ax.set_title(f"Subject {subject}")
                ax.legend(fontsize=7)
            if row == 2:
                ax.set_xlabel("time (s)")
    return _save(fig, path, top_in=0.7, hspace=0.1)


def disturbance_figure(runs: list[Run], results: dict[str, Any], path: Path) -> Path:
    """Fig. 7: EMG (a), tracking angle (b) and error (c) with the wearer pushing, APSMC."""
    by = _index(runs, "disturbance")
    subject = results["disturbance"]["subject"]
    res = by[(subject, "apsmc")].result
    against = _index(runs, "disturbance-against")[(subject, "apsmc")].result
    t0, t1 = results["disturbance"]["burst_window_s"]
    fig = _figure((9, 7.5))
    ax_emg, ax_q, ax_e = fig.subplots(3, 1, sharex=True)
    ax_emg.plot(res["t_s"], res["emg_mv"], color="tab:purple", lw=1.0)
    ax_emg.set_ylabel("EMG envelope (mV)")
    ax_tau = ax_emg.twinx()
    ax_tau.plot(res["t_s"], res["tau_h_nm"], color="tab:gray", lw=0.8, ls=":")
    ax_tau.set_ylabel("wearer torque (N m)", color="tab:gray")
    ax_emg.set_title(f"(a) EMG of the vastus medialis (model), subject {subject}")
    ax_q.plot(res["t_s"], res["q_des_rad"], "k--", lw=1.2, label="desired")
    ax_q.plot(res["t_s"], res["q_true_rad"], color=COLOURS["apsmc"], lw=0.9, label="APSMC")
    ax_q.plot(
        against["t_s"], against["q_true_rad"], color="tab:brown", lw=0.7, alpha=0.8, label="APSMC, push against motion"
    )
    ax_q.set_ylabel("knee angle (rad)")
    ax_q.set_title("(b) Tracking result")
    ax_q.legend(loc="upper right", fontsize=8)
    ax_e.plot(res["t_s"], res.true_error_rad, color=COLOURS["apsmc"], lw=0.9, label="APSMC, extensor push (preset)")
    ax_e.plot(
        against["t_s"], against.true_error_rad, color="tab:brown", lw=0.7, alpha=0.8, label="APSMC, push against motion"
    )
    ax_e.set_ylabel("error q_d - q (rad)")
    ax_e.set_xlabel("time (s)")
    ax_e.set_title("(c) Tracking error")
    ax_e.legend(loc="upper right", fontsize=8)
    for ax in (ax_emg, ax_q, ax_e):
        ax.axvspan(t0, t1, color="tab:purple", alpha=0.06)
        ax.grid(alpha=0.3)
    return _save(fig, path, right_in=0.6, hspace=0.25)


def safety_figure(runs: list[Run], results: dict[str, Any], path: Path) -> Path:
    """Fig. 8: the safety test (sine, then a jump to -0.2 rad), four laws, subject A."""
    by = _index(runs, "safety")
    subject = results["meta"]["config"]["safety_subject"]
    cfg = results["meta"]["config"]
    switch = cfg["safety_trajectory"]["switch_time_s"]
    final = cfg["safety_trajectory"]["final_rad"]
    tol = cfg["safety_tolerance_rad"]
    fig = _figure((9, 6.5))
    ax_q, ax_t = fig.subplots(2, 1, sharex=True)
    first = by[(subject, "pid")].result
    ax_q.plot(first["t_s"], first["q_des_rad"], "k--", lw=1.2, label="desired")
    ax_q.axhspan(final - tol, final + tol, xmin=0, xmax=1, color="k", alpha=0.07, label=f"±{tol:g} rad band")
    ax_q.axvline(switch, color="k", lw=0.6)
    for kind in CONTROLLER_KINDS:
        res = by[(subject, kind)].result
        over = results["safety"][kind]["overshoot_rad"]
        ax_q.plot(
            res["t_s"], res["q_true_rad"], color=COLOURS[kind], lw=1.0, label=f"{LABELS[kind]} (overshoot {over:.3f})"
        )
        ax_t.plot(res["t_s"], res["tau_nm"], color=COLOURS[kind], lw=0.8, label=LABELS[kind])
    ax_q.set_ylabel("knee angle (rad)")
    ax_q.set_title(f"(a) Safety test, subject {subject}: target jumps to {final:g} rad at {switch:g} s")
    ax_q.legend(loc="lower left", fontsize=8)
    ax_t.set_ylabel("commanded torque (N m)")
    ax_t.set_xlabel("time (s)")
    ax_t.set_title("(b) Commanded torque")
    ax_t.legend(loc="lower left", fontsize=8, ncol=4)
    for ax in (ax_q, ax_t):
        ax.grid(alpha=0.3)
    return _save(fig, path)


FigureJob = tuple[str, Callable[..., Path], tuple[Any, ...]]
"""``(figure key, drawing function, its arguments)``."""


def _only(runs: list[Run], experiments: tuple[str, ...], subject: str | None = None) -> list[Run]:
    return [r for r in runs if r.spec.experiment in experiments and subject in (None, r.spec.subject)]


def figure_jobs(runs: list[Run], results: dict[str, Any], out_dir: Path) -> list[FigureJob]:
    """The figures to draw, each with only the runs it shows, the longest to draw first."""
    path = {key: out_dir / name for key, name in FIGURE_FILES.items()}
    return [
        ("fig6", gains_figure, (_only(runs, ("tracking", "tracking-paper")), path["fig6"])),
        ("fig7", disturbance_figure, (_only(runs, ("disturbance", "disturbance-against")), results, path["fig7"])),
        ("fig8", safety_figure, (_only(runs, ("safety",)), results, path["fig8"])),
        ("fig4", tracking_figure, (_only(runs, ("tracking",), "A"), "A", path["fig4"])),
        ("fig5", tracking_figure, (_only(runs, ("tracking",), "B"), "B", path["fig5"])),
    ]


def make_figures(runs: list[Run], results: dict[str, Any], out_dir: Path) -> dict[str, str]:
    """Draw Figs. 4-8 into ``out_dir`` in this process; returns figure key -> file name."""
    for _key, draw, args in figure_jobs(runs, results, out_dir):
        draw(*args)
    return dict(FIGURE_FILES)


def warm_up() -> None:
    """Import matplotlib and draw a small figure (fonts, the Agg canvas) ahead of the real ones."""
    import io

    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fig = _figure((1.0, 1.0))
    FigureCanvasAgg(fig)
    fig.subplots().set_title("λ (rad)")
    fig.savefig(io.BytesIO(), format="png")
