"""Reproduction of the paper's experiments in simulation (Table II, Figs. 4-8).

:func:`run_reproduction` runs every experiment and writes ``results.json``, one CSV per
run, the figures and a Markdown report of which claims hold.
"""

from orthosis.reproduce.run import run_reproduction
from paper.experiments import PAPER_TABLE_II, ReproductionConfig

__all__ = ["PAPER_TABLE_II", "ReproductionConfig", "run_reproduction"]
