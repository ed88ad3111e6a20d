"""A sweep's configuration: TOML in, a validated :class:`SweepConfig` out.

Every mistake is reported before anything runs, as a
:class:`~control_core.validation.ParameterError` naming the field (``sweep.cases``,
``parameters.plant.J``, ``subjects.B.spread``...). See ``docs/sweep.md`` for the format.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
import unicodedata
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from control_core.controllers import CONTROLLER_KINDS
from control_core.safety import SafetyLimits
from control_core.subject import SUBJECT_PRESETS, SubjectParams
from control_core.validation import ParameterError
from sweeps.distributions import Distribution, parse_distribution
from sweeps.parameters import PLANT_FIELDS, defaults, domains

TESTS: tuple[str, ...] = ("tracking", "safety", "disturbance")
SWEEP_KEYS: dict[str, object] = {
    "cases": 100,
    "seed": 0,
    "chunk_size": 50,
    "laws": list(CONTROLLER_KINDS),
    "preset": "default",
    "tests": list(TESTS),
    "friction": "tanh",
    "sensitivity": False,
    "supervisor": True,
    "tracking_duration_s": 10.0,
    "safety_duration_s": 6.0,
    "disturbance_duration_s": 5.0,
}
"""Keys of the ``[sweep]`` table and their defaults."""
POPULATION_KEYS: tuple[str, ...] = ("around", "plant", "spread", "limits", "parameters")
"""Keys of a ``[subjects.<name>]`` table."""

MAX_NAME_CHARS = 40
"""Longest name of a population (it labels the charts)."""

MIN_DURATION_S = 0.1
"""Shortest run of a test (a hundred ticks)."""
SUBJECT_LIMITS: tuple[str, ...] = ("rom_min_rad", "rom_max_rad", "velocity_limit_rad_s", "torque_limit_nm")
"""Keys of a population's ``limits`` (the patient's, instead of the subject preset's)."""


@dataclass(frozen=True)
class Population:
    """The cases around one subject: a name, its limits and a distribution per parameter."""

    name: str
    subject: SubjectParams
    distributions: dict[str, Distribution]
    limits: dict[str, float] = field(default_factory=dict)


@dataclass(frozen=True)
class SweepConfig:
    """A validated sweep.

    Attributes:
        cases: Cases per population (with ``sensitivity``, the Saltelli design's size).
        seed: Master seed; every chunk's draws derive from it and the chunk index.
        chunk_size: Cases per chunk (one Parquet file, one task).
        laws: Laws compared on every case.
        preset: Controller preset of the laws.
        tests: Tests run on every case and law.
        friction: Plant friction model, ``tanh`` or ``stick_slip``.
        sensitivity: Sample a Saltelli design and compute Sobol indices.
        supervisor: Run the safety supervisor (trips recorded per case).
        durations_s: Duration of each test.
        populations: One per ``[subjects.<name>]`` table.
        factors: Names of the parameters that vary, in design order.
        base_samples: Saltelli base sample N (0 without sensitivity).
        limits: Supervisor limits given in ``[supervisor]`` (the rest: the defaults of
            :class:`~control_core.safety.SafetyLimits`, range of motion from the subject).
        source: The TOML text.
    """

    cases: int
    seed: int
    chunk_size: int
    laws: tuple[str, ...]
    preset: str
    tests: tuple[str, ...]
    friction: str
    sensitivity: bool
    supervisor: bool
    durations_s: dict[str, float]
    populations: tuple[Population, ...]
    factors: tuple[str, ...]
    base_samples: int = 0
    limits: dict[str, float] = field(default_factory=dict)
    source: str = field(default="", compare=False)

    @property
    def n_chunks(self) -> int:
        """Chunks of the sweep."""
        return math.ceil(self.cases / self.chunk_size)

    def digest(self) -> str:
        """Hash of everything that determines the results (for ``--resume``)."""
        payload = {
            "sweep": [self.cases, self.seed, self.chunk_size, self.laws, self.preset, self.tests, self.friction],
            "flags": [self.sensitivity, self.supervisor, sorted(self.durations_s.items()), sorted(self.limits.items())],
            "populations": [
                [p.name, p.subject.code, sorted((k, d.kind, d.a, d.b) for k, d in p.distributions.items())]
                + ([sorted(p.limits.items())] if p.limits else [])
                for p in self.populations
            ],
        }
        return hashlib.sha256(json.dumps(payload, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _flatten(prefix: str, table: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in table.items():
        name = f"{prefix}.{key}" if prefix else key
        if isinstance(value, dict) and "dist" not in value:
            out.update(_flatten(name, value))
        else:
            out[name] = value
    return out


def _parameters(where: str, table: Any, known: dict[str, Any], preset: str) -> dict[str, Distribution]:
    if not isinstance(table, dict):
        raise ParameterError(where, "must be a table of parameter = distribution")
    doms = domains(preset)
    out = {}
    for name, spec in _flatten("", table).items():
        if name not in known:
            raise ParameterError(f"{where}.{name}", f"unknown parameter; known: {', '.join(known)}")
        out[name] = parse_distribution(f"{where}.{name}", spec, doms[name])
    return out


def _sweep_table(table: Any) -> dict[str, Any]:
    if not isinstance(table, dict):
        raise ParameterError("sweep", "must be a table")
    unknown = sorted(set(table) - set(SWEEP_KEYS))
    if unknown:
        raise ParameterError(f"sweep.{unknown[0]}", f"unknown key; known: {', '.join(SWEEP_KEYS)}")
    out = {**SWEEP_KEYS, **table}
    for key in ("cases", "seed", "chunk_size"):
        value = out[key]
        if isinstance(value, bool) or not isinstance(value, int) or value < (0 if key == "seed" else 1):
            raise ParameterError(
                f"sweep.{key}", f"must be a {'non-negative' if key == 'seed' else 'positive'} integer, got {value!r}"
            )
    for key, choices in (("laws", CONTROLLER_KINDS), ("tests", TESTS)):
        values = out[key]
        if not isinstance(values, list) or not values or any(v not in choices for v in values):
            raise ParameterError(f"sweep.{key}", f"must be a non-empty list of {', '.join(choices)}, got {values!r}")
    for key, choices in (("preset", ("default", "paper")), ("friction", ("tanh", "stick_slip"))):
        if out[key] not in choices:
            raise ParameterError(f"sweep.{key}", f"must be one of {', '.join(choices)}, got {out[key]!r}")
    for key in ("sensitivity", "supervisor"):
        if not isinstance(out[key], bool):
            raise ParameterError(f"sweep.{key}", f"must be true or false, got {out[key]!r}")
    for test in TESTS:
        value = out[f"{test}_duration_s"]
        if isinstance(value, bool) or not isinstance(value, int | float) or not MIN_DURATION_S <= value <= 600:
            raise ParameterError(f"sweep.{test}_duration_s", f"must be within [{MIN_DURATION_S}, 600] s, got {value!r}")
    if "safety" in out["tests"] and out["safety_duration_s"] <= 2.5:
        raise ParameterError("sweep.safety_duration_s", "must last past the safety step's switch at 2.5 s")
    return out


def _population(
    name: str, table: Any, known: dict[str, Any], preset: str, common: dict[str, Distribution]
) -> Population:
    where = f"subjects.{name}"
    if not name.strip() or len(name) > MAX_NAME_CHARS or any(unicodedata.category(c) in ("Cc", "Cs") for c in name):
        raise ParameterError(where, f"a population's name must be 1 to {MAX_NAME_CHARS} characters of text")
    if not isinstance(table, dict):
        raise ParameterError(where, "must be a table with 'around' or 'plant'")
    unknown = sorted(set(table) - set(POPULATION_KEYS))
    if unknown:
        raise ParameterError(f"{where}.{unknown[0]}", f"unknown key; known: {', '.join(POPULATION_KEYS)}")
    around = table.get("around")
    if around is not None and around not in SUBJECT_PRESETS:
        raise ParameterError(f"{where}.around", f"unknown subject {around!r}; known: {', '.join(SUBJECT_PRESETS)}")
    subject = (
        SUBJECT_PRESETS[around] if around is not None else SubjectParams(code=name, body_mass_kg=60.0, height_m=1.75)
    )
    limits = table.get("limits", {})
    subject = _subject_limits(f"{where}.limits", subject, limits)
    base = subject.plant().paper_symbols()
    plant = table.get("plant", {})
    if not isinstance(plant, dict) or sorted(set(plant) - set(PLANT_FIELDS)):
        raise ParameterError(f"{where}.plant", f"must be a table of {', '.join(PLANT_FIELDS)}")
    if around is None and set(plant) != set(PLANT_FIELDS):
        raise ParameterError(f"{where}.plant", f"without 'around' it needs every one of {', '.join(PLANT_FIELDS)}")
    base.update(plant)
    spread = table.get("spread", 0.0)
    if isinstance(spread, bool) or not isinstance(spread, int | float) or not 0.0 <= spread < 1.0:
        raise ParameterError(f"{where}.spread", f"must be a fraction within [0, 1), got {spread!r}")
    around_spec: dict[str, Any] = {}
    for symbol, value in base.items():
        half = spread * abs(float(value))
        spec = {"dist": "uniform", "min": value - half, "max": value + half} if half > 0 else value
        around_spec[f"plant.{symbol}"] = spec
    dists = _parameters(f"{where}.plant", around_spec, known, preset)
    dists.update(common)
    dists.update(_parameters(f"{where}.parameters", table.get("parameters", {}), known, preset))
    for param, value in defaults(preset).items():
        dists.setdefault(param, Distribution("constant", value))
    return Population(name, subject, dists, {k: float(v) for k, v in limits.items()})


def _subject_limits(where: str, subject: SubjectParams, table: Any) -> SubjectParams:
    """The subject with the range of motion, speed and torque limits of ``table``."""
    if not isinstance(table, dict) or sorted(set(table) - set(SUBJECT_LIMITS)):
        raise ParameterError(where, f"must be a table of {', '.join(SUBJECT_LIMITS)}")
    for key, value in table.items():
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ParameterError(f"{where}.{key}", f"must be a finite number, got {value!r}")
    values: dict[str, Any] = {k: float(v) for k, v in table.items()}
    try:
        return dataclasses.replace(subject, **values)
    except ParameterError as exc:
        key = "rom_min_rad" if exc.field == "rom" else exc.field
        raise ParameterError(f"{where}.{key}", exc.reason) from None


def _limits(table: Any) -> dict[str, float]:
    """Supervisor limits of ``[supervisor]``, checked by :class:`SafetyLimits` itself."""
    if not isinstance(table, dict):
        raise ParameterError("supervisor", "must be a table of safety limits")
    known = [f.name for f in fields(SafetyLimits)]
    for key in table:
        if key not in known:
            raise ParameterError(f"supervisor.{key}", f"unknown limit; known: {', '.join(known)}")
    try:
        SafetyLimits(**table)
    except ParameterError as exc:
        raise ParameterError(f"supervisor.{exc.field}", exc.reason) from None
    except TypeError as exc:
        raise ParameterError("supervisor", str(exc)) from None
    return dict(table)


def parse_config(text: str) -> SweepConfig:
    """Parse and validate a sweep's TOML text."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("config", f"not valid TOML: {exc}") from None
    unknown = sorted(set(doc) - {"sweep", "subjects", "parameters", "supervisor"})
    if unknown:
        raise ParameterError(unknown[0], "unknown table; known: sweep, subjects, parameters, supervisor")
    sw = _sweep_table(doc.get("sweep", {}))
    known = domains(sw["preset"])
    common = _parameters("parameters", doc.get("parameters", {}), known, sw["preset"])
    subjects = doc.get("subjects")
    if not isinstance(subjects, dict) or not subjects:
        raise ParameterError("subjects", 'needs at least one [subjects.<name>] table (e.g. around = "A")')
    pops = tuple(_population(n, t, known, sw["preset"], common) for n, t in subjects.items())
    factors = tuple(n for n in known if any(p.distributions[n].varies for p in pops))
    cases, base = int(sw["cases"]), 0
    if sw["sensitivity"]:
        if not factors:
            raise ParameterError("sweep.sensitivity", "needs at least one parameter that varies")
        per = len(factors) + 2
        if cases < 2 * per:
            raise ParameterError(
                "sweep.cases", f"a Saltelli design of {len(factors)} factors needs at least {2 * per} cases"
            )
        base = 2 ** int(math.log2(cases / per))
        cases = base * per
    return SweepConfig(
        cases=cases, seed=int(sw["seed"]), chunk_size=int(sw["chunk_size"]), laws=tuple(sw["laws"]),
        preset=str(sw["preset"]), tests=tuple(sw["tests"]), friction=str(sw["friction"]),
        sensitivity=bool(sw["sensitivity"]), supervisor=bool(sw["supervisor"]),
        durations_s={t: float(sw[f"{t}_duration_s"]) for t in TESTS}, populations=pops, factors=factors,
        base_samples=base, limits=_limits(doc.get("supervisor", {})), source=text,
    )  # fmt: skip


def load_config(path: str | Path) -> SweepConfig:
    """Read and validate a sweep's TOML file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError("--config", f"cannot read {p}: {exc.strerror or exc}") from None
    return parse_config(text)
