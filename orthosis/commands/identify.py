"""``orthosis identify SESSION_ID --db PATH [--out FIG.png]``: fit eq. 1 to a recorded test.

Reads a recorded pendulum session from the SQLite store, splits it into trials by the
phase bits of its ``flags`` (:mod:`control_core.pendulum.marking`), prints the clinical
indices of every trial and the identified model next to the session's current model
(the subject stored in the session's configuration), and optionally writes a report
figure (:func:`sessions.reports.identification.plot_fit`). ``--tracking`` identifies from a tracking session instead.

Identification needs scipy (the ``identify`` extra); it and matplotlib are imported
only when the command runs, so the rest of the command line starts as fast as before
and works without scipy.

Exit status: 0 done, 1 the data cannot be identified (the reason is printed), 2 a bad
argument, a missing database or session.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from control_core.pendulum.indices import PendulumIndexError, PendulumIndices, pendulum_indices
from control_core.pendulum.protocol import PendulumProtocol
from control_core.plant import PlantParams
from control_core.subject import SubjectParams
from control_core.validation import ParameterError

if TYPE_CHECKING:
    from control_core.identification import IdentificationOptions, IdentificationResult
    from control_core.pendulum.recorded import PendulumTrialData, Segment

    SubParsers = argparse._SubParsersAction[argparse.ArgumentParser]

EXIT_OK = 0
EXIT_UNIDENTIFIABLE = 1
EXIT_ERROR = 2

SCALE_CHOICES = ("hold", "anthropometric")
"""``--scale`` values: the known-torque hold before each release, or the subject's J."""


def add_parser(subparsers: SubParsers) -> argparse.ArgumentParser:
    """Add ``identify SESSION_ID --db PATH [--out FIG.png]`` to an argparse sub-parser set."""
    p = subparsers.add_parser("identify", help="fit the shank's dynamics (eq. 1) to a recorded pendulum test")
    p.add_argument("session_id", type=int, metavar="SESSION_ID")
    p.add_argument("--db", type=Path, default=None, help="session database (default: $ORTHOSIS_DB or the data folder)")
    p.add_argument("--out", default=None, metavar="FIG.png", help="write the report figure here")
    p.add_argument(
        "--trial", type=int, action="append", default=None, metavar="N", help="use trial N only (repeatable)"
    )
    p.add_argument("--scale", choices=SCALE_CHOICES, default="hold", help="where the scale (J) comes from")
    p.add_argument("--inertia", type=float, default=None, metavar="KGM2", help="J for --scale anthropometric")
    p.add_argument("--reflex", action="store_true", help="also fit a stretch reflex (gain and threshold)")
    p.add_argument(
        "--delay-ticks",
        type=int,
        default=None,
        metavar="N",
        help="actuator delay in loop ticks (a tracking session: estimated when not given; a pendulum test: 0)",
    )
    p.add_argument("--tracking", action="store_true", help="the session is a tracking session (torque known)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.set_defaults(func=run_identify)
    return p


def _error(message: str, status: int = EXIT_ERROR) -> int:
    print(f"orthosis identify: error: {message}", file=sys.stderr)
    return status


def run_identify(args: argparse.Namespace) -> int:
    """Handler of ``orthosis identify``."""
    try:
        from control_core.identification import IdentificationError
    except ModuleNotFoundError as exc:
        return _error(f"{exc.name} is missing: install the 'identify' extra (pip install 'knee-orthosis[identify]')")
    from sessions.errors import StoreError

    try:
        config, columns = _read_session(args)
        report = _identify(args, config, columns)
    except IdentificationError as exc:
        return _error(str(exc), EXIT_UNIDENTIFIABLE)
    except (StoreError, ParameterError) as exc:
        return _error(str(exc))
    if args.json:
        print(json.dumps(report["json"], indent=2))
    else:
        print("\n".join(report["text"]))
    return EXIT_OK


def _read_session(args: argparse.Namespace) -> tuple[dict[str, Any], dict[str, Any]]:
    from sessions.paths import default_db_path
    from sessions.store import SessionStore

    db = Path(args.db).expanduser() if args.db else default_db_path()
    if not db.exists():
        raise ParameterError("--db", f"no database at {db}")
    with SessionStore(db, create=False) as store:
        info = store.queries.get_session(args.session_id)
        samples = store.queries.get_samples_window(args.session_id, -math.inf, math.inf)
    if len(samples) == 0:
        raise ParameterError("session", f"session {args.session_id} has no samples")
    return dict(info.config), dict(samples.columns)


def _current_model(config: dict[str, Any]) -> PlantParams | None:
    """The plant of the subject stored in the session's configuration, if any."""
    raw = config.get("subject")
    return SubjectParams(**raw).plant() if isinstance(raw, dict) else None


def _identify(args: argparse.Namespace, config: dict[str, Any], columns: dict[str, Any]) -> dict[str, Any]:
    from control_core.identification import IdentificationOptions, identify_pendulum, identify_tracking
    from control_core.pendulum.recorded import pendulum_trials

    current = _current_model(config)
    raw_protocol = config.get("pendulum")
    protocol = PendulumProtocol(**raw_protocol) if isinstance(raw_protocol, dict) else None
    options = IdentificationOptions(
        fit_reflex=args.reflex,
        rom_min_rad=None if protocol is None else protocol.swing_min_rad,
        rom_max_rad=None if protocol is None else protocol.swing_max_rad,
    )
    if args.tracking:
        result = identify_tracking(columns, actuator_delay_ticks=args.delay_ticks, options=options)
        return _report(args, result, [], [], current, options)
    trials = _select(pendulum_trials(columns, actuator_delay_ticks=args.delay_ticks or 0), args.trial)
    inertia = None
    if args.scale == "anthropometric":
        inertia = args.inertia if args.inertia is not None else (current.inertia_kgm2 if current else None)
        if inertia is None:
            raise ParameterError("--inertia", "no subject in the session: give J with --inertia")
    result = identify_pendulum(trials, inertia_kgm2=inertia, options=options)
    indices = [_indices(t.release) for t in trials]
    return _report(args, result, trials, indices, current, options)


def _select(trials: list[PendulumTrialData], wanted: list[int] | None) -> list[PendulumTrialData]:
    if not wanted:
        return trials
    known = {t.trial + 1: t for t in trials}
    missing = [n for n in wanted if n not in known]
    if missing:
        raise ParameterError("--trial", f"no trial {missing[0]} (trials: {', '.join(map(str, sorted(known)))})")
    return [known[n] for n in wanted]


def _indices(release: Segment) -> PendulumIndices | None:
    try:
        return pendulum_indices(release.t_s, release.angle_rad, release.velocity_rad_s)
    except PendulumIndexError:
        return None


def _report(
    args: argparse.Namespace,
    result: IdentificationResult,
    trials: Sequence[PendulumTrialData],
    indices: Sequence[PendulumIndices | None],
    current: PlantParams | None,
    options: IdentificationOptions,
) -> dict[str, Any]:
    from sessions.reports.identification import parameter_rows, plot_fit

    text = [f"session {args.session_id}: {len(trials)} pendulum trial(s)" if trials else f"session {args.session_id}"]
    for t, ix in zip(trials, indices, strict=True):
        if ix is None:
            text.append(f"  trial {t.trial + 1}: indices not available (the swing did not settle)")
            continue
        period = "-" if ix.first_period_s is None else f"{ix.first_period_s:.3f} s"
        text.append(
            f"  trial {t.trial + 1}: start {ix.start_angle_rad:.3f} rad, plateau {ix.plateau_angle_rad:.3f} rad, "
            f"R2 {ix.r2:.3f} (R2n {ix.r2_normalised:.3f}), {ix.oscillation_count} reversals, first swing "
            f"{ix.a1_rad:.3f} rad, period {period}, settles in {ix.duration_s:.2f} s"
        )
    text.append(
        f"identified model (scale: {result.scale_source}; VAF {result.vaf_percent:.3f} %; "
        f"{result.n_samples} samples; fit {result.fit_time_s:.2f} s)"
    )
    text.append(f"  {'':<17}{'identified':>12}{'std err':>10}{'current':>10}  unit")
    for name, value, se, cur, unit in parameter_rows(result, current):
        text.append(f"  {name:<17}{value:>12}{se:>10}{cur:>10}  {unit}")
    text.extend(f"  flag: {flag}" for flag in result.flags)
    if args.out and trials:
        plot_fit(
            result,
            [t.release for t in trials],
            args.out,
            current_model=current,
            indices=indices,
            options=options,
            title=f"session {args.session_id}: pendulum test",
        )
        text.append(f"wrote {args.out}")
    elif args.out:
        text.append("no figure: the report figure draws pendulum swings, and this is a tracking session")
    payload = {"session_id": args.session_id, "identification": result.to_dict()}
    payload["indices"] = [None if ix is None else ix.to_dict() for ix in indices]
    return {"text": text, "json": payload}
