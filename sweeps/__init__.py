"""Robustness sweeps of the four laws over patients and devices, a library below the server.

A sweep (:func:`~sweeps.runner.run_sweep`, run by ``orthosis sweep`` in
:mod:`orthosis.commands.sweep` and by the server) samples cases from a TOML
configuration (:mod:`sweeps.config`), simulates them in chunks with the batch
simulator (:mod:`control_core.batch`), locally or on a Dask cluster, and writes a
Parquet dataset, figures and a Markdown report. The server runs them in a worker
process of their own (:mod:`sweeps.worker`).

It imports ``control_core``, ``paper`` and ``sessions`` only. The names below are
imported on first use: checking a configuration (:mod:`sweeps.config`) does not load
pyarrow.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sweeps.config import SweepConfig, load_config, parse_config
    from sweeps.runner import SweepResult, run_sweep

__all__ = ["SweepConfig", "SweepResult", "load_config", "parse_config", "run_sweep"]

_HOMES = {
    "SweepConfig": "sweeps.config",
    "load_config": "sweeps.config",
    "parse_config": "sweeps.config",
    "SweepResult": "sweeps.runner",
    "run_sweep": "sweeps.runner",
}


def __getattr__(name: str) -> Any:
    import importlib

    if name not in _HOMES:
        raise AttributeError(f"module 'sweeps' has no attribute {name!r}")
    return getattr(importlib.import_module(_HOMES[name]), name)
