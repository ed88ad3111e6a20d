"""``orthosis simulate``: one configurable closed-loop case, written as CSV.

The case is planned like a session (:mod:`control_core.planner`): the same controller
presets and changes, the same trajectory kinds and parameters, the same check against
the subject's range of motion and velocity limit.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Any

from control_core.validation import ParameterError

if TYPE_CHECKING:
    SubParsers = argparse._SubParsersAction[argparse.ArgumentParser]

TRAJECTORY_OPTIONS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "centre": ("--centre", "centre_rad", ("sine", "safety_step")),
    "amplitude": ("--amplitude", "amplitude_rad", ("sine", "safety_step")),
    "period": ("--period", "period_s", ("sine", "safety_step")),
    "duration": ("--duration", "duration_s", ("sine", "safety_step", "hold", "min_jerk")),
    "final": ("--final", "final_rad", ("safety_step",)),
    "switch_time": ("--switch-time", "switch_time_s", ("safety_step",)),
    "angle": ("--angle", "angle_rad", ("hold",)),
    "start": ("--start", "start_rad", ("min_jerk",)),
    "end": ("--end", "end_rad", ("min_jerk",)),
    "move_time": ("--move-time", "move_time_s", ("min_jerk",)),
    "start_time": ("--start-time", "start_time_s", ("min_jerk",)),
}
"""argparse dest -> (option, trajectory field, kinds it applies to)."""

CONTROLLER_OPTIONS: dict[str, tuple[str, str]] = {
    "kp": ("kp", "Kp (N m/rad)"),
    "ki": ("ki", "Ki (N m/(rad s))"),
    "kd": ("kd", "Kd (N m s/rad)"),
    "h": ("h_s", "H of the sliding surface (s)"),
    "force_limit": ("force_limit_nm", "F of PSMC/APSMC (N m)"),
}
"""argparse dest -> (controller field, help)."""

GAIN_LIMIT_OPTIONS: tuple[str, ...] = tuple(
    f"{g}_{what}" for g in ("kp", "ki", "kd") for what in ("min", "max", "rate_max_per_s")
)


class UsageError(ParameterError):
    """A command-line value is wrong; printed as ``error: <option>: <reason>``."""


def _option_names() -> dict[str, str]:
    """The planner's field path -> the option that sets it."""
    names = {f"controller.{field}": f"--{dest.replace('_', '-')}" for dest, (field, _) in CONTROLLER_OPTIONS.items()}
    names["controller.torque_limit_nm"] = "--torque-limit"
    names.update({f"controller.adaptation.{g}": f"--lambda-{g}" for g in ("kp", "ki", "kd")})
    for name in GAIN_LIMIT_OPTIONS:
        names[f"controller.gain_limits.{name}"] = f"--{name.replace('_per_s', '').replace('_', '-')}"
    names.update({f"trajectory.{field}": option for option, field, _ in TRAJECTORY_OPTIONS.values()})
    return names


OPTION_OF_FIELD = _option_names()
"""Where a planner error is shown: the option to change."""


@contextmanager
def options_named() -> Iterator[None]:
    """Re-raise a planner error under the name of the option that sets the value."""
    try:
        yield
    except ParameterError as exc:
        option = OPTION_OF_FIELD.get(exc.field)
        if option is None:
            raise
        raise UsageError(option, exc.reason) from None


def add_parser(subparsers: SubParsers) -> argparse.ArgumentParser:
    """Add ``simulate`` to ``orthosis``'s sub-commands."""
    from control_core.controllers import CONTROLLER_KINDS
    from control_core.trajectories import TRAJECTORY_KINDS
    from control_core.wearer import WEARER_PRESETS

    p = subparsers.add_parser("simulate", help="simulate one closed-loop case and write its time series as CSV")
    g = p.add_argument_group("subject")
    g.add_argument(
        "--subject", default="A", metavar="CODE", help="subject preset A or B (default A), or a code in --subject-db"
    )
    g.add_argument(
        "--subject-db",
        type=Path,
        default=None,
        metavar="DB",
        help="session database holding --subject: its current model (an accepted identification's) is simulated",
    )
    g.add_argument(
        "--subject-param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a subject field, e.g. stiffness_nm_rad=5 (repeatable)",
    )
    g.add_argument("--stick-slip", action="store_true", help="stick-slip Coulomb friction instead of tanh")
    g.add_argument("--encoder-counts", type=int, default=None, metavar="N", help="encoder counts/rev (0: exact)")
    g.add_argument("--wearer", default="relaxed", choices=sorted(WEARER_PRESETS), help="wearer torque model")
    g = p.add_argument_group("controller")
    g.add_argument("--controller", default="apsmc", choices=CONTROLLER_KINDS, help="control law (default apsmc)")
    g.add_argument("--preset", default="default", choices=("default", "paper"), help="parameter preset")
    for dest, (_, label) in CONTROLLER_OPTIONS.items():
        g.add_argument(f"--{dest.replace('_', '-')}", dest=dest, type=float, default=None, help=label)
    g.add_argument("--torque-limit", type=float, default=None, help="controller output limit (N m)")
    g.add_argument("--lambda", dest="lambda_all", type=float, default=None, help="adaptation rate of all gains")
    for gain in ("kp", "ki", "kd"):
        g.add_argument(f"--lambda-{gain}", dest=f"lambda_{gain}", type=float, default=None, help=f"rate of {gain}")
    for name in GAIN_LIMIT_OPTIONS:
        option = f"--{name.replace('_per_s', '').replace('_', '-')}"
        g.add_argument(option, dest=name, type=float, default=None, help=f"gain limit {name}")
    g = p.add_argument_group("trajectory")
    g.add_argument("--trajectory", default="sine", choices=sorted(TRAJECTORY_KINDS), help="kind (default sine)")
    for dest, (option, field, kinds) in TRAJECTORY_OPTIONS.items():
        g.add_argument(option, dest=dest, type=float, default=None, help=f"{field} ({', '.join(kinds)})")
    g.add_argument("--fade-in", type=float, default=None, metavar="S", help="fade in from the initial angle over S s")
    g.add_argument("--initial-angle", type=float, default=None, metavar="RAD", help="starting angle")
    g.add_argument(
        "--initial-velocity",
        type=float,
        default=None,
        metavar="RAD_S",
        help="starting velocity (default: the trajectory's when starting on it, else 0)",
    )
    g.add_argument("--no-check", action="store_true", help="do not check the trajectory against the range of motion")
    g = p.add_argument_group("run")
    g.add_argument("--dt", type=float, default=0.001, metavar="S", help="control period (default 0.001)")
    g.add_argument("--out", default=None, metavar="FILE.csv", help="write the time series here")
    p.set_defaults(func=cmd_simulate)
    return p


def _parse_override(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise UsageError("--subject-param", f"expected NAME=VALUE, got {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise UsageError(f"--subject-param {name.strip()}", f"not a number: {value!r}") from None


def _trajectory_params(args: argparse.Namespace) -> dict[str, float]:
    kind: str = args.trajectory
    params: dict[str, float] = {}
    for dest, (option, field, kinds) in TRAJECTORY_OPTIONS.items():
        value = getattr(args, dest)
        if value is None:
            continue
        if kind not in kinds:
            takes = ", ".join(o for o, _, k in TRAJECTORY_OPTIONS.values() if kind in k)
            raise UsageError(option, f"does not apply to trajectory {kind!r} (it takes {takes})")
        params[field] = value
    return params


def _controller(args: argparse.Namespace) -> Any:
    from control_core.controllers import controller_preset
    from control_core.planner import build_controller

    preset = controller_preset(args.controller, args.preset)
    changes = {field: getattr(args, dest) for dest, (field, _) in CONTROLLER_OPTIONS.items()}
    rates = {
        g: getattr(preset.adaptation, g) if args.lambda_all is None else args.lambda_all for g in ("kp", "ki", "kd")
    }
    rates.update(
        {g: getattr(args, f"lambda_{g}") for g in ("kp", "ki", "kd") if getattr(args, f"lambda_{g}") is not None}
    )
    return build_controller(
        args.controller,
        args.preset,
        changes={k: v for k, v in changes.items() if v is not None},
        adaptation=rates,
        gain_limits={n: getattr(args, n) for n in GAIN_LIMIT_OPTIONS if getattr(args, n) is not None},
        torque_limit_nm=args.torque_limit,
    )


def _subject(args: argparse.Namespace) -> Any:
    """The preset, or the stored subject with its current model (printed with its provenance)."""
    from control_core.subject import SUBJECT_PRESETS
    from orthosis.stored_subject import load_stored_subject

    if args.subject_db is None:
        if args.subject not in SUBJECT_PRESETS:
            raise UsageError("--subject", f"unknown preset {args.subject!r}; known: A, B (or give --subject-db)")
        return SUBJECT_PRESETS[args.subject]
    subject, provenance = load_stored_subject(args.subject_db, args.subject)
    print(f"subject {subject.code} from {args.subject_db}: model {provenance}")
    return subject


def cmd_simulate(args: argparse.Namespace) -> int:
    """Plan the case, simulate it, print its figures and write the CSV."""
    from control_core.planner import build_trajectory, check_trajectory_fits
    from control_core.plant import EncoderParams
    from control_core.simulate import simulate
    from control_core.trajectories import FadeIn, check_trajectory
    from control_core.validation import require_positive
    from control_core.wearer import WEARER_PRESETS, wearer_reflex
    from paper.experiments import write_csv

    require_positive("--dt", args.dt)
    subject = _subject(args)
    overrides = dict(_parse_override(t) for t in args.subject_param)
    if overrides:
        try:
            subject = subject.with_overrides(**overrides)
        except ParameterError as exc:
            raise UsageError(f"--subject-param {exc.field}", exc.reason) from None
    plant = subject.plant(stick_slip=True) if args.stick_slip else subject.plant()
    with options_named():
        controller = _controller(args)
        inner = build_trajectory(args.trajectory, _trajectory_params(args))
    start = inner.position(0.0) if args.initial_angle is None else args.initial_angle
    traj = inner if args.fade_in is None else FadeIn(inner, start_angle_rad=start, fade_s=args.fade_in)
    if not args.no_check:
        rom = (subject.rom_min_rad, subject.rom_max_rad)
        if isinstance(traj, FadeIn):
            check_trajectory(traj, rom[0], rom[1], subject.velocity_limit_rad_s)
        else:
            with options_named():
                check_trajectory_fits(traj, rom, subject.velocity_limit_rad_s)
    on_trajectory = args.initial_angle is None and args.fade_in is None
    velocity = args.initial_velocity
    if velocity is None:
        velocity = traj.velocity(0.0) if on_trajectory else 0.0
    encoder = None if args.encoder_counts is None else EncoderParams(counts_per_rev=args.encoder_counts)
    result = simulate(
        plant,
        controller,
        traj,
        dt_s=args.dt,
        wearer=WEARER_PRESETS[args.wearer],
        reflex=wearer_reflex(args.wearer),
        encoder=encoder,
        initial_angle_rad=start,
        initial_velocity_rad_s=velocity,
    )
    limit = min(controller.torque_limit_nm, plant.torque_limit_nm)
    print(f"subject {subject.code}, {controller.kind} ({args.preset} preset), {traj.kind} for {traj.duration_s:g} s")
    print(f"RMSE {result.rmse_rad():.4f} rad, max |torque| {result.max_abs_torque_nm():.2f} N m (limit {limit:g})")
    print(
        f"final gains Kp {result['kp'][-1]:.4g}, Ki {result['ki'][-1]:.4g}, Kd {result['kd'][-1]:.4g}; "
        f"gain-limit hits {result.gain_limit_hits}"
    )
    if args.out:
        out = Path(args.out)
        if out.parent != Path():
            out.parent.mkdir(parents=True, exist_ok=True)
        write_csv(out, result)
        print(f"wrote {out}")
    return 0
