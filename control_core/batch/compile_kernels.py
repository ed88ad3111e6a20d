"""Compile the batch simulator's numba kernel into its on-disk cache, once, in one process.

``python -m control_core.batch.compile_kernels`` runs the kernel on one short case, so
that ``@njit(cache=True)`` writes the compiled machine code beside the source. A fresh
checkout has no such cache: without this step, every pytest-xdist worker that reaches a
batch test first compiles the same kernel at the same time (about 50 s of CPU each on
this project's 2-core reference machine), and a fresh-clone test run paid it up to three
times over. ``make test`` runs it before the workers start; afterwards each process
loads the cache.
"""

from __future__ import annotations

import time

from control_core.batch.simulate import simulate_batch
from control_core.batch.spec import BatchCase
from control_core.controllers import controller_preset
from control_core.subject import subject_preset
from control_core.trajectories import Sine


def compile_kernels() -> float:
    """Run the numba kernel once (compiling it unless cached); seconds it took."""
    began = time.perf_counter()
    case = BatchCase(subject_preset("A").plant(), controller_preset("apsmc", "default"), Sine(duration_s=0.01))
    simulate_batch([case], duration_s=0.01, record=[0], backend="numba")
    return time.perf_counter() - began


if __name__ == "__main__":
    print(f"batch kernel ready in {compile_kernels():.1f} s")
