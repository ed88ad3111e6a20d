"""The applications above the core: the ``orthosis`` command line and the paper's reproduction.

- :mod:`orthosis.cli`: the parser and ``main``; one module per command in
  :mod:`orthosis.commands` (``serve``, ``demo``, ``sessions``, ``reproduce``,
  ``simulate``, ``sweep``...);
- :mod:`orthosis.reproduce`: the paper's reproduction: every experiment of :mod:`paper`
  run, its figures and its report.

Nothing in ``control_core``, ``sessions`` or ``server`` imports this package.
"""

import os

# One BLAS thread in every process this command line starts, set before numpy loads
# OpenBLAS: the identification's fit runs BLAS on a thread of the server, and a fork of
# a process whose OpenBLAS threads were busy hung in OpenBLAS's fork handler (seen in
# the tests: pg_ctl started while a fit ran). The fits are small (a few tens of
# columns); one thread costs them nothing measurable. An explicit setting is kept.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
