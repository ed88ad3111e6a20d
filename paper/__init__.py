"""The paper's experiments in simulation, their metrics and claims, and the CSV text of their series.

- :mod:`paper.experiments`: the subjects, presets and runs of Table II and Figs. 4-8, run
  on the batch or the scalar simulator, and each run's series as CSV;
- :mod:`paper.metrics`: what each run is judged by (tracking error, settling, overshoot);
- :mod:`paper.claims`: the paper's claims and their thresholds, checked on the runs;
- :mod:`paper.csv_text`: ``%.10g`` CSV text, compiled with numba when installed.

Used by the reproduction (:mod:`orthosis.reproduce`) and by the population sweeps
(:mod:`sweeps`), which check the same claims case by case. Imports only ``control_core``.
"""
