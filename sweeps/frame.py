"""A sweep's dataset by population and law, and the paired comparison of two laws on it."""

from __future__ import annotations

import numpy as np
import pyarrow as pa

from sweeps.config import SweepConfig

Frame = dict[tuple[str, str], dict[str, np.ndarray]]
"""(population, law) -> column -> values ordered by case index."""


def frame(config: SweepConfig, table: pa.Table) -> Frame:
    """The dataset split by population and law, each part ordered by case."""
    subject = np.asarray(table.column("subject").to_pylist())
    law = np.asarray(table.column("law").to_pylist())
    case = table.column("case").to_numpy()
    numeric = [n for n in table.column_names if n not in ("subject", "law")]
    cols = {n: table.column(n).to_numpy(zero_copy_only=False) for n in numeric}
    out: Frame = {}
    for pop in config.populations:
        for kind in config.laws:
            rows = np.flatnonzero((subject == pop.name) & (law == kind))
            rows = rows[np.argsort(case[rows], kind="stable")]
            out[(pop.name, kind)] = {n: np.asarray(v[rows]) for n, v in cols.items()}
    return out


def beats(f: Frame, pop: str, a: str, b: str, test: str = "tracking") -> np.ndarray:
    """Per case: law ``a`` tracks better than ``b`` (a tripped run loses to one that did not trip)."""
    ra, rb = f[(pop, a)][f"{test}.rmse_rad"], f[(pop, b)][f"{test}.rmse_rad"]
    ta, tb = f[(pop, a)][f"{test}.tripped"].astype(bool), f[(pop, b)][f"{test}.tripped"].astype(bool)
    return np.asarray((~ta & tb) | ((ta == tb) & (ra < rb)))
