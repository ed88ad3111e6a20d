"""Distribution figures of a sweep (matplotlib's object API on the Agg canvas, no pyplot)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from paper.experiments import PAPER_TABLE_II
from sessions.reports.literal_text import literal_text
from sweeps.config import SweepConfig
from sweeps.frame import Frame, frame

LABELS = {"pid": "PID", "apid": "APID", "psmc": "PSMC", "apsmc": "APSMC"}
COLOURS = {"pid": "tab:blue", "apid": "tab:orange", "psmc": "tab:green", "apsmc": "tab:red"}


def _save(fig: Figure, path: Path) -> str:
    FigureCanvasAgg(fig)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return path.name


def _finite(v: np.ndarray) -> np.ndarray:
    a: np.ndarray = np.asarray(v, dtype=np.float64)
    kept: np.ndarray = a[np.isfinite(a)]
    return kept


def _boxes(config: SweepConfig, f: Frame, column: str, ylabel: str, title: str, path: Path) -> str:
    pops = config.populations
    fig = Figure(figsize=(4.5 * len(pops), 4))
    axes = fig.subplots(1, len(pops), squeeze=False)[0]
    for ax, pop in zip(axes, pops, strict=True):
        data = [_finite(f[(pop.name, k)][column]) for k in config.laws]
        ax.boxplot(data, tick_labels=[LABELS[k] for k in config.laws], showfliers=False)
        if column == "tracking.rmse_rad" and pop.subject.code in PAPER_TABLE_II:
            paper = [PAPER_TABLE_II[pop.subject.code][k] for k in config.laws]
            ax.plot(range(1, len(paper) + 1), paper, "k*", ms=9, label="paper Table II")
            ax.legend(fontsize=8)
        ax.set_title(f"{title}, {pop.name}")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
    return _save(fig, path)


def _scatter(config: SweepConfig, f: Frame, path: Path) -> str:
    pops = config.populations
    fig = Figure(figsize=(4.5 * len(pops), 4.2))
    axes = fig.subplots(1, len(pops), squeeze=False)[0]
    for ax, pop in zip(axes, pops, strict=True):
        x, y = f[(pop.name, "psmc")]["tracking.rmse_rad"], f[(pop.name, "apsmc")]["tracking.rmse_rad"]
        ax.scatter(x, y, s=6, alpha=0.5, color="tab:red")
        top = float(np.nanmax(np.concatenate([x, y]))) * 1.05
        ax.plot([0, top], [0, top], "k--", lw=0.8, label="equal")
        ax.set_xlabel("RMSE PSMC (rad)")
        ax.set_ylabel("RMSE APSMC (rad)")
        ax.set_title(f"Same case under both laws, {pop.name}")
        ax.legend(fontsize=8)
        ax.grid(alpha=0.3)
    return _save(fig, path)


def _terciles(summary: dict[str, Any], path: Path) -> str | None:
    t2 = summary["table_ii"]
    if not t2.get("evaluated") or not t2["by_factor"]:
        return None
    factors = [n for n, t in t2["by_factor"].items() if all(t[b] is not None for b in ("low", "mid", "high"))]
    fig = Figure(figsize=(max(6.0, 0.6 * len(factors) + 2), 6.0))
    axes = fig.subplots(2, 1, sharex=True)
    x = np.arange(len(factors))
    titles = {"order_score": "Table II pairwise orders holding", "magnitude_score": "Table II RMSEs within a factor 2"}
    for ax, (score, title) in zip(axes, titles.items(), strict=True):
        for j, label in enumerate(("low", "mid", "high")):
            ax.bar(x + (j - 1) * 0.27, [t2["by_factor"][n][label][score] for n in factors], width=0.27,
                   label=f"{label} third of the factor")  # fmt: skip
        ax.set_ylabel("mean share per case")
        ax.set_ylim(0.0, 1.2)
        ax.set_title(title)
        ax.grid(alpha=0.3, axis="y")
    axes[0].legend(fontsize=8, loc="upper center", ncol=3)
    axes[1].set_xticks(x, [n.split(".", 1)[1] for n in factors], rotation=60, ha="right", fontsize=8)
    return _save(fig, path)


def _sobol(summary: dict[str, Any], path: Path) -> str | None:
    sob = summary.get("sobol")
    if not sob:
        return None
    metrics = [(n, m) for n, m in sob["metrics"].items() if "skipped" not in m]
    preferred = [nm for nm in metrics if nm[0].startswith(("RMSE APSMC - PSMC", "Table II", "any safe stop"))]
    metrics = (preferred or metrics)[:6]
    if not metrics:
        return None
    factors = sob["factors"]
    fig = Figure(figsize=(max(6.0, 0.6 * len(factors) + 2), 2.6 * len(metrics)))
    axes = fig.subplots(len(metrics), 1, squeeze=False)[:, 0]
    for ax, (name, m) in zip(axes, metrics, strict=True):
        st = [m[n]["ST"] for n in factors]
        err = [m[n]["ST_conf"] for n in factors]
        ax.bar(range(len(factors)), st, yerr=err, color="tab:purple", alpha=0.8)
        ax.set_xticks(range(len(factors)), [n.split(".", 1)[1] for n in factors], rotation=60, ha="right", fontsize=7)
        ax.set_ylabel("total Sobol index")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    return _save(fig, path)


@literal_text
def make_figures(config: SweepConfig, table: pa.Table, summary: dict[str, Any], out: Path) -> list[str]:
    """Draw the sweep's figures into ``out``; returns their file names."""
    f = frame(config, table)
    names: list[str | None] = []
    if "tracking" in config.tests:
        names.append(_boxes(config, f, "tracking.rmse_rad", "RMSE (rad)", "Tracking RMSE", out / "rmse_by_law.png"))
        if "apsmc" in config.laws and "psmc" in config.laws:
            names.append(_scatter(config, f, out / "apsmc_vs_psmc.png"))
    if "safety" in config.tests:
        names.append(
            _boxes(config, f, "safety.overshoot_rad", "overshoot (rad)", "Safety step", out / "safety_overshoot.png")
        )
        names.append(
            _boxes(config, f, "safety.peak_speed_towards_target_rad_s", "peak speed (rad/s)", "Safety step",
                   out / "safety_peak_speed.png")
        )  # fmt: skip
    names.append(_terciles(summary, out / "table_ii_by_factor.png"))
    names.append(_sobol(summary, out / "sobol.png"))
    return [n for n in names if n is not None]
