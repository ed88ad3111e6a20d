"""Wall time of ``orthosis reproduce``, and where it goes.

Runs ``python -m orthosis reproduce --out TMP --quiet`` ``--repeats`` times (after one
unmeasured run, so numba's on-disk cache of the batch kernel and of the CSV formatter
is warm, as it is after the first use), and reports each wall time, the minimum and the
median. Then, in fresh interpreters, the parts one after the other, in one process and
in the same run (the baseline the command's parallel layout is judged against):

- ``python``: the interpreter starting and exiting;
- ``cli_import``: ``import orthosis.cli`` (every command's parser);
- ``numba_load``: importing numba and the batch kernel and making its first call
  (cache load), which imports scipy.linalg for numba's BLAS check;
- ``runs``: the 48 runs on the batch simulator once loaded;
- ``csv_compiled`` / ``csv_percent_g``: the 48 CSVs through the compiled formatter and
  through Python's ``%`` (``np.savetxt``'s way), same bytes;
- ``matplotlib_import`` and ``figures``: the five figures drawn one after the other.

Target: the command under 2 s on a 2-core machine. The 1-minute load average before and
after is printed: other processes change the figures a lot. The last line is one JSON
object.

Usage: ``python benchmarks/reproduce_time.py [--repeats 5]``
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent

_PARTS = r"""
import json, sys, time, tempfile
from pathlib import Path
t0 = time.perf_counter()
import orthosis.cli
t1 = time.perf_counter()
from paper.experiments import ReproductionConfig, run_all, run_batch, plan_runs, write_csv
from paper.summary import summarise
cfg = ReproductionConfig()
import numba
from control_core.batch import nb_kernel
run_batch(plan_runs(cfg)[:1])
t2 = time.perf_counter()
runs = run_all(cfg)
results = summarise(cfg, runs)
t3 = time.perf_counter()
out = Path(tempfile.mkdtemp())
for run in runs:
    write_csv(out / f"{run.spec.stem}.csv", run.result)
t4 = time.perf_counter()
import numpy as np
from paper.experiments import CSV_COLUMNS
for run in runs:
    data = np.column_stack([run.result.series[c] for c in CSV_COLUMNS])
    np.savetxt(out / "p.csv", data, delimiter=",", fmt="%.10g", header=",".join(CSV_COLUMNS), comments="")
t5 = time.perf_counter()
import matplotlib.figure, matplotlib.backends.backend_agg
t6 = time.perf_counter()
from orthosis.reproduce.figures import make_figures
make_figures(runs, results, out)
t7 = time.perf_counter()
json.dump({"cli_import": t1 - t0, "numba_load": t2 - t1, "runs": t3 - t2, "csv_compiled": t4 - t3,
           "csv_percent_g": t5 - t4, "matplotlib_import": t6 - t5, "figures": t7 - t6}, sys.stdout)
"""


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if not k.startswith("ORTHOSIS_")}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH", "")) if p)
    return env


def command_wall_s(out: Path) -> float:
    """Wall time of one ``orthosis reproduce`` run."""
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "orthosis", "reproduce", "--out", str(out), "--quiet"], cwd=ROOT,
                   env=_env(), check=True, stdout=subprocess.DEVNULL)  # fmt: skip
    return time.perf_counter() - t


def parts_s() -> dict[str, float]:
    """The parts of the command run one after the other in a fresh interpreter."""
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", "pass"], check=True)
    python_s = time.perf_counter() - t
    done = subprocess.run([sys.executable, "-c", _PARTS], cwd=ROOT, env=_env(), check=True, capture_output=True)
    parts: dict[str, float] = json.loads(done.stdout)
    return {"python": python_s, **parts}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeats", type=int, default=5, help="measured runs of the command")
    args = p.parse_args(argv)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "repro"
        command_wall_s(out)  # warms numba's cache (compiled on first use) and the page cache
        walls = [command_wall_s(out) for _ in range(args.repeats)]
    parts = parts_s()
    serial = sum(parts.values()) - parts["csv_percent_g"]
    summary: dict[str, Any] = {
        "cpu_count": os.cpu_count(),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg()[0],
        "wall_s": walls,
        "wall_min_s": min(walls),
        "wall_median_s": statistics.median(walls),
        "parts_s": parts,
        "parts_one_after_another_s": serial,
        "target_s": 2.0,
        "target_met": statistics.median(walls) < 2.0,
    }
    print("orthosis reproduce, wall s: " + ", ".join(f"{w:.2f}" for w in walls))
    print(f"min {summary['wall_min_s']:.2f} s, median {summary['wall_median_s']:.2f} s (target < 2 s)")
    for name, value in parts.items():
        print(f"  {name:<18} {value:6.2f} s")
    print(f"  the parts one after another (compiled CSVs): {serial:.2f} s")
    print(f"cores {os.cpu_count()}, load average {load_before:.2f} before, {summary['load_average_after']:.2f} after")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
