"""Robustness sweeps of the four laws over patients and devices (application layer).

``orthosis sweep`` (:mod:`orthosis.commands.sweep`) and :func:`~orthosis.sweep.runner.run_sweep`
sample cases from a TOML configuration (:mod:`orthosis.sweep.config`), simulate them in
chunks with the batch simulator (:mod:`control_core.batch`), locally or on a Dask
cluster, and write a Parquet dataset, figures and a Markdown report.
"""

from orthosis.sweep.config import SweepConfig, load_config, parse_config
from orthosis.sweep.runner import SweepResult, run_sweep

__all__ = ["SweepConfig", "SweepResult", "load_config", "parse_config", "run_sweep"]
