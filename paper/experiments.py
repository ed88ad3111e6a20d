"""The paper's experiments, in simulation (their results dictionary: :mod:`paper.summary`).

Experiments (each run for the ``default`` and the ``paper`` controller preset, see
:mod:`control_core.controllers.presets`):

- ``tracking``: q_d = -0.8 + 0.6 sin(2 pi t / 1 s) with all four laws on subjects A and
  B, wearer relaxed (paper Figs. 4-6, Table II).
- ``safety``: the same sine until 2.5 s, then -0.2 rad, all four laws on subject A
  (paper Fig. 8). Run for 6 s so the reach criterion of
  :mod:`paper.metrics` (0.05 rad within 3.5 s) can be judged.
- ``disturbance``: the tracking sine with the paper's EMG bursts near 2 s and 3 s
  (:data:`~control_core.wearer.PAPER_DISTURBANCE`), subject A (paper Fig. 7 shows
  APSMC; the other laws are run too, for comparison).
- ``tracking-h<H>``: PSMC and APSMC tracking on subject A with other values of H, to
  check the paper's statement that H hardly matters while tracking.

Every run starts on the trajectory (angle q_d(0), velocity q_d'(0)): a leg starting at
rest would add a start transient that dominates the RMSE and is not what Table II
measures. Fixed-gain PID and PSMC use Kp 300, Ki 2, Kd 7, H 0.5 and F = 18 N m, the
actuator limit, in both presets; the presets differ only in the adaptation rates and
gain limits of APID and APSMC.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from control_core.batch import BatchCase, numba_available, simulate_batch
from control_core.controllers import CONTROLLER_KINDS, ControllerParams, controller_preset
from control_core.plant import EncoderParams
from control_core.simulate import SERIES_COLUMNS, SimulationResult, simulate
from control_core.subject import SubjectParams, subject_preset
from control_core.trajectories import BaseTrajectory, SafetyStep, Sine, check_trajectory
from control_core.validation import ParameterError, require_positive
from control_core.wearer import PAPER_DISTURBANCE, RELAXED, WearerParams
from paper import metrics
from paper.csv_text import format_rows

ProgressCallback = Callable[[int, int, str], None]
"""``progress(done, total, label)``: called after each unit of work."""

SUBJECTS: tuple[str, ...] = ("A", "B")
PRESETS: tuple[str, ...] = ("default", "paper")
PAPER_TABLE_II: dict[str, dict[str, float]] = {
    "A": {"apsmc": 0.0375, "psmc": 0.0483, "apid": 0.0318, "pid": 0.0453},
    "B": {"apsmc": 0.0322, "psmc": 0.0505, "apid": 0.0440, "pid": 0.1380},
}
"""RMSE (rad) of the paper's Table II."""

CSV_COLUMNS: tuple[str, ...] = SERIES_COLUMNS
"""Column order of every run's CSV: the sample row of a session (``q_rad`` and ``qd_rad_s``
measured), then the true angle and velocity and the wearer's EMG."""

PLANT_UNITS: dict[str, str] = {
    "J": "kg m^2",
    "tau_g": "N m",
    "A": "N m",
    "B": "N m s/rad",
    "K": "N m/rad",
    "q_r": "rad",
}


@dataclass(frozen=True, slots=True)
class ReproductionConfig:
    """Durations and criteria of the reproduction.

    Attributes:
        tracking_duration_s: Length of each tracking run.
        safety_duration_s: Length of each safety run (must cover switch + deadline).
        disturbance_duration_s: Length of each disturbance run (bursts near 2 s and 3 s).
        dt_s: Control period.
        safety_tolerance_rad: Band around -0.2 rad counted as reached.
        safety_deadline_s: Time after the switch to reach and keep the band.
        h_values_s: Other values of H for the H-sensitivity runs.
        safety_subject: Subject of the safety test (paper: A).
        disturbance_subject: Subject of the disturbance test (paper: A).
        subjects: Subjects that replace the presets of the same name (``(name,
            subject)`` pairs): e.g. a stored subject with its identified model as "A".
    """

    tracking_duration_s: float = 10.0
    safety_duration_s: float = 6.0
    disturbance_duration_s: float = 5.0
    dt_s: float = 0.001
    safety_tolerance_rad: float = metrics.SAFETY_TOLERANCE_RAD
    safety_deadline_s: float = metrics.SAFETY_DEADLINE_S
    h_values_s: tuple[float, ...] = (0.25, 1.0)
    safety_subject: str = "A"
    disturbance_subject: str = "A"
    safety_trajectory: SafetyStep = field(default_factory=SafetyStep)
    subjects: tuple[tuple[str, SubjectParams], ...] = ()

    def subject(self, name: str) -> SubjectParams:
        """Subject ``name``: the one given in :attr:`subjects`, else the preset."""
        return dict(self.subjects).get(name) or subject_preset(name)

    def __post_init__(self) -> None:
        require_positive("tracking_duration_s", self.tracking_duration_s)
        require_positive("disturbance_duration_s", self.disturbance_duration_s)
        require_positive("dt_s", self.dt_s)
        require_positive("safety_tolerance_rad", self.safety_tolerance_rad)
        require_positive("safety_deadline_s", self.safety_deadline_s)
        for h in self.h_values_s:
            require_positive("h_values_s", h)
        needed = self.safety_trajectory.switch_time_s + self.safety_deadline_s
        if self.safety_duration_s < needed:
            raise ParameterError("safety_duration_s", f"must cover the switch plus the deadline ({needed:g} s)")


@dataclass(frozen=True, slots=True)
class RunSpec:
    """One closed-loop run to do."""

    experiment: str
    subject: str
    controller: ControllerParams
    preset: str
    trajectory: BaseTrajectory
    wearer: WearerParams = RELAXED

    @property
    def stem(self) -> str:
        """File name stem ``<experiment>_<subject>_<controller>``."""
        return f"{self.experiment}_{self.subject}_{self.controller.kind}"


@dataclass(frozen=True)
class Run:
    """A finished run."""

    spec: RunSpec
    result: SimulationResult


def preset_suffix(preset: str) -> str:
    return "" if preset == "default" else f"-{preset}"


def burst_window_s(wearer: WearerParams) -> tuple[float, float]:
    """Interval over which the wearer's bursts (and their decay) act."""
    if not wearer.bursts:
        return (0.0, 0.0)
    start = min(b.centre_s - b.width_s / 2 for b in wearer.bursts)
    end = max(b.centre_s + b.width_s / 2 for b in wearer.bursts) + 5.0 * wearer.deactivation_time_s
    return (start, end)


def against_motion_wearer(wearer: WearerParams, trajectory: BaseTrajectory) -> WearerParams:
    """The same EMG bursts with the torque turned against the motion at the first burst.

    The paper's subject pushes "in the opposite direction with the movement of the
    orthosis". With the tracking sine starting at its centre, the bursts near 2 s and
    3 s fall where the leg is extending, so an extensor (vastus medialis, direction +1,
    :data:`~control_core.wearer.PAPER_DISTURBANCE`) assists the motion there; this
    variant pushes the other way so the disturbance really opposes the movement.
    """
    if not wearer.bursts:
        return wearer
    velocity = trajectory.velocity(wearer.bursts[0].centre_s)
    return dataclasses.replace(wearer, direction=-1.0 if velocity > 0 else 1.0)


PAPER_CENTRE_RAD = -0.8
PAPER_AMPLITUDE_RAD = 0.6
"""The paper's sine (centre and amplitude; the clinical defaults of :class:`Sine` are round degrees)."""


def plan_runs(config: ReproductionConfig) -> list[RunSpec]:
    """Every run of the reproduction, in order."""
    tracking = Sine(PAPER_CENTRE_RAD, PAPER_AMPLITUDE_RAD, duration_s=config.tracking_duration_s)
    disturbance = Sine(PAPER_CENTRE_RAD, PAPER_AMPLITUDE_RAD, duration_s=config.disturbance_duration_s)
    safety = dataclasses.replace(config.safety_trajectory, duration_s=config.safety_duration_s)
    against = against_motion_wearer(PAPER_DISTURBANCE, disturbance)
    specs: list[RunSpec] = []
    for preset in PRESETS:
        sfx = preset_suffix(preset)
        for subject in SUBJECTS:
            for kind in CONTROLLER_KINDS:
                specs.append(RunSpec(f"tracking{sfx}", subject, controller_preset(kind, preset), preset, tracking))
        for kind in CONTROLLER_KINDS:
            ctrl = controller_preset(kind, preset)
            specs.append(RunSpec(f"safety{sfx}", config.safety_subject, ctrl, preset, safety))
            for scenario, wearer in (("disturbance", PAPER_DISTURBANCE), ("disturbance-against", against)):
                specs.append(RunSpec(f"{scenario}{sfx}", config.disturbance_subject, ctrl, preset, disturbance, wearer))
            if config.tracking_duration_s < config.disturbance_duration_s:
                specs.append(
                    RunSpec(f"disturbance-relaxed{sfx}", config.disturbance_subject, ctrl, preset, disturbance)
                )
        for h in config.h_values_s:
            for kind in ("psmc", "apsmc"):
                ctrl = dataclasses.replace(controller_preset(kind, preset), h_s=h)
                specs.append(RunSpec(f"tracking-h{h:g}{sfx}", "A", ctrl, preset, tracking))
    return specs


def run_one(spec: RunSpec, dt_s: float = 0.001, encoder: EncoderParams | None = None) -> SimulationResult:
    """Check the trajectory against the subject's limits, then simulate it from on-trajectory."""
    return run_batch([spec], dt_s, encoder)[0]


def _batch_case(spec: RunSpec, encoder: EncoderParams | None, subjects: ReproductionConfig) -> BatchCase:
    subject = subjects.subject(spec.subject)
    check_trajectory(spec.trajectory, subject.rom_min_rad, subject.rom_max_rad, subject.velocity_limit_rad_s)
    return BatchCase(
        subject.plant(),
        spec.controller,
        spec.trajectory,
        wearer=spec.wearer,
        encoder=encoder or EncoderParams(),
        initial_velocity_rad_s=spec.trajectory.velocity(0.0),
    )


def run_batch(
    specs: list[RunSpec],
    dt_s: float = 0.001,
    encoder: EncoderParams | None = None,
    config: ReproductionConfig | None = None,
) -> list[SimulationResult]:
    """Simulate runs of one duration together (same series as :func:`simulate`).

    With numba the batch simulator's compiled kernel runs them all at once; without it the
    scalar :func:`simulate` runs them one by one (the batch simulator's numpy back end is
    slower than the scalar loop for a handful of cases).
    """
    subjects = config or ReproductionConfig()
    cases = [_batch_case(spec, encoder, subjects) for spec in specs]
    duration = specs[0].trajectory.duration_s
    if any(spec.trajectory.duration_s != duration for spec in specs):
        raise ValueError("runs of one batch must share their duration")
    if not numba_available():
        return [
            simulate(c.plant, c.controller, s.trajectory, dt_s=dt_s, wearer=c.wearer, encoder=c.encoder,
                     initial_velocity_rad_s=c.initial_velocity_rad_s)
            for c, s in zip(cases, specs, strict=True)
        ]  # fmt: skip
    batch = simulate_batch(cases, duration_s=duration, dt_s=dt_s, record=range(len(cases)))
    results = []
    for i, case in enumerate(cases):
        if batch.metrics["diverged"][i]:
            raise FloatingPointError(f"simulation of {specs[i].stem} diverged")
        series = {name: batch.series[i][name] for name in SERIES_COLUMNS}
        hits = {g: int(batch.metrics[f"{g}_limit_hits"][i]) for g in ("kp", "ki", "kd")}
        results.append(
            SimulationResult(
                series=series, dt_s=dt_s, controller=case.controller, plant=case.plant, gain_limit_hits=hits
            )
        )
    return results


def run_all(config: ReproductionConfig, progress: ProgressCallback | None = None, extra_steps: int = 0) -> list[Run]:
    """Run every planned run, the runs of each duration as one batch; progress per run.

    The runs are noise-free and independent, so batching changes no result (a batch is
    one call of the compiled kernel, its cases spread over the cores). The total passed
    to ``progress`` is the number of runs plus ``extra_steps``.
    """
    specs = plan_runs(config)
    total = len(specs) + extra_steps
    batches: dict[float, list[int]] = {}
    for i, spec in enumerate(specs):
        batches.setdefault(spec.trajectory.duration_s, []).append(i)
    results: dict[int, SimulationResult] = {}
    for indices in batches.values():
        for i, result in zip(indices, run_batch([specs[i] for i in indices], config.dt_s, config=config), strict=True):
            results[i] = result
            if progress is not None:
                progress(len(results), total, specs[i].stem)
    return [Run(spec, results[i]) for i, spec in enumerate(specs)]


def write_csv(path: Path, result: SimulationResult) -> None:
    """Write a run's series as CSV (columns :data:`CSV_COLUMNS`, header line first)."""
    data = np.column_stack([result.series[c] for c in CSV_COLUMNS])
    with path.open("wb") as f:
        f.write((",".join(CSV_COLUMNS) + "\n").encode("ascii"))
        f.write(format_rows(data))
