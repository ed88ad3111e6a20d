"""The applications above the core: the ``orthosis`` command line and the paper's reproduction.

- :mod:`orthosis.cli`: the parser and ``main``; one module per command in
  :mod:`orthosis.commands` (``serve``, ``demo``, ``sessions``, ``reproduce``,
  ``simulate``, ``sweep``...);
- :mod:`orthosis.reproduce`: the paper's reproduction: every experiment of :mod:`paper`
  run, its figures and its report.

Nothing in ``control_core``, ``sessions`` or ``server`` imports this package.
"""
