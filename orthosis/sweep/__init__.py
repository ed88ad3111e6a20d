"""Robustness sweeps of the four laws over patients and devices (application layer).

``orthosis sweep`` (:mod:`orthosis.commands.sweep`) and :func:`~orthosis.sweep.runner.run_sweep`
sample cases from a TOML configuration (:mod:`orthosis.sweep.config`), simulate them in
chunks with the batch simulator (:mod:`control_core.batch`), locally or on a Dask
cluster, and write a Parquet dataset, figures and a Markdown report. The server runs
them in a worker process of their own (:mod:`orthosis.sweep.worker`).

The names below are imported on first use: checking a configuration
(:mod:`orthosis.sweep.config`) does not load pyarrow.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from orthosis.sweep.config import SweepConfig, load_config, parse_config
    from orthosis.sweep.runner import SweepResult, run_sweep

__all__ = ["SweepConfig", "SweepResult", "load_config", "parse_config", "run_sweep"]

_HOMES = {
    "SweepConfig": "orthosis.sweep.config",
    "load_config": "orthosis.sweep.config",
    "parse_config": "orthosis.sweep.config",
    "SweepResult": "orthosis.sweep.runner",
    "run_sweep": "orthosis.sweep.runner",
}


def __getattr__(name: str) -> Any:
    import importlib

    if name not in _HOMES:
        raise AttributeError(f"module 'orthosis.sweep' has no attribute {name!r}")
    return getattr(importlib.import_module(_HOMES[name]), name)
