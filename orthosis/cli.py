"""The ``orthosis`` console script.

Subcommands: ``reproduce`` (the paper's experiments in simulation), ``simulate`` (one
configurable closed-loop case to CSV) and ``demo``. Other packages add their own
subcommands through a hook ``add_<name>_commands(subparsers)`` listed in
:data:`COMMAND_PROVIDERS`; a provider that is missing or broken does not stop the rest
of the CLI from working.

Every subcommand's handler takes the parsed arguments and returns an exit code. Bad
parameters print ``error: <field>: <reason>`` on stderr and exit with status 2; no
traceback is shown for them.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn, TextIO

from control_core.validation import ParameterError

EXIT_OK = 0
EXIT_FAILURE = 1
EXIT_USAGE = 2

COMMAND_PROVIDERS: tuple[tuple[str, str], ...] = (
    ("sessions.cli", "add_sessions_commands"),
    ("server.cli", "add_server_commands"),
    ("orthosis.identify", "add_identify_command"),
)
"""(module, function) pairs called with the subparsers action to add subcommands."""

Handler = Callable[[argparse.Namespace], int]


class UsageError(Exception):
    """A command-line value is wrong; printed as ``error: <field>: <reason>``."""

    def __init__(self, field: str, reason: str) -> None:
        super().__init__(f"{field}: {reason}")
        self.field = field
        self.reason = reason


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors read ``error: <field>: <reason>`` (exit status 2)."""

    def error(self, message: str) -> NoReturn:
        match = re.match(r"argument ([^:]+): (.*)", message, re.DOTALL)
        if match:
            field, reason = match.group(1).split("/")[-1], match.group(2)
        else:
            field, reason = self.prog, message
        self.exit(EXIT_USAGE, f"error: {field}: {reason}\n(see '{self.prog} --help')\n")


def _print_error(field: str, reason: str) -> None:
    print(f"error: {field}: {reason}", file=sys.stderr)


class ProgressBar:
    """A textual progress bar on a stream (stderr): redrawn in place on a terminal,
    one line per step otherwise.
    """

    def __init__(self, stream: TextIO | None = None, width: int = 30) -> None:
        self.stream = stream if stream is not None else sys.stderr
        self.width = width
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())

    def __call__(self, done: int, total: int, label: str) -> None:
        frac = done / total if total else 1.0
        filled = round(self.width * frac)
        bar = "#" * filled + "-" * (self.width - filled)
        text = f"[{bar}] {done:>3}/{total} {label}"
        if self.tty:
            end = "\n" if done >= total else ""
            self.stream.write(f"\r{text:<80}{end}")
        else:
            self.stream.write(text + "\n")
        self.stream.flush()


def _run_reproduction(out_dir: str, tracking_duration_s: float | None, quiet: bool) -> int:
    from control_core.reproduce import ReproductionConfig, run_reproduction
    from control_core.reproduce.report import rmse_table_text, safety_table_text

    config = (
        ReproductionConfig()
        if tracking_duration_s is None
        else ReproductionConfig(tracking_duration_s=tracking_duration_s)
    )
    results = run_reproduction(out_dir, progress=None if quiet else ProgressBar(), config=config)
    print(rmse_table_text(results))
    print()
    print(safety_table_text(results))
    claims = results["claims"]
    for preset in ("default", "paper"):
        held = sum(1 for c in claims if c["verdicts"][preset]["held"])
        print(f"claims holding ({preset} preset): {held} of {len(claims)}")
    print(f"report: {Path(out_dir) / 'report.md'}")
    return EXIT_OK


def cmd_reproduce(args: argparse.Namespace) -> int:
    """``orthosis reproduce --out DIR``."""
    return _run_reproduction(args.out, args.tracking_duration, args.quiet)


def cmd_demo(args: argparse.Namespace) -> int:
    """``orthosis demo``: the dashboard server on the simulated leg (``server.cli.run_demo``)."""
    from server.cli import run_demo

    return run_demo(args)


def _add_reproduce(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("reproduce", help="run the paper's experiments in simulation and write a report")
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--tracking-duration",
        type=float,
        default=None,
        metavar="S",
        help="length of each tracking run in s (default 10)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_reproduce)


def _add_demo(sub: argparse._SubParsersAction[_Parser]) -> None:
    p = sub.add_parser("demo", help="run the dashboard on the simulated leg (subjects A and B ready)")
    p.add_argument("--out", default="out/demo", metavar="DIR", help="folder of the demo database (default out/demo)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    from server.cli import add_demo_options

    add_demo_options(p)
    p.set_defaults(func=cmd_demo)


def _add_providers(sub: argparse._SubParsersAction[_Parser]) -> None:
    for module_name, func_name in COMMAND_PROVIDERS:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name in (module_name, module_name.rpartition(".")[0]):
                continue
            print(f"warning: {module_name} commands unavailable: {exc}", file=sys.stderr)
            continue
        except Exception as exc:  # a broken provider must not break the whole CLI
            print(f"warning: {module_name} commands unavailable: {exc}", file=sys.stderr)
            continue
        add = getattr(module, func_name, None)
        if add is None:
            continue
        try:
            add(sub)
        except Exception as exc:
            print(f"warning: {module_name} commands unavailable: {exc}", file=sys.stderr)


# --- simulate -------------------------------------------------------------------------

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

CONTROLLER_OPTIONS: dict[str, str] = {
    "kp": "kp",
    "ki": "ki",
    "kd": "kd",
    "h": "h_s",
    "force_limit": "force_limit_nm",
    "torque_limit": "torque_limit_nm",
}
GAIN_LIMIT_OPTIONS: tuple[str, ...] = tuple(
    f"{g}_{what}" for g in ("kp", "ki", "kd") for what in ("min", "max", "rate_max_per_s")
)


def _add_simulate(sub: argparse._SubParsersAction[_Parser]) -> None:
    from control_core.controllers import CONTROLLER_KINDS
    from control_core.trajectories import TRAJECTORY_KINDS
    from control_core.wearer import WEARER_PRESETS

    p = sub.add_parser("simulate", help="simulate one closed-loop case and write its time series as CSV")
    g = p.add_argument_group("subject")
    g.add_argument("--subject", default="A", choices=("A", "B"), help="subject preset (default A)")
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
    for dest, label in (
        ("kp", "Kp (N m/rad)"),
        ("ki", "Ki (N m/(rad s))"),
        ("kd", "Kd (N m s/rad)"),
        ("h", "H of the sliding surface (s)"),
        ("force_limit", "F of PSMC/APSMC (N m)"),
        ("torque_limit", "controller output limit (N m)"),
    ):
        g.add_argument(f"--{dest.replace('_', '-')}", dest=dest, type=float, default=None, help=label)
    g.add_argument("--lambda", dest="lambda_all", type=float, default=None, help="adaptation rate of all gains")
    for gain in ("kp", "ki", "kd"):
        g.add_argument(
            f"--lambda-{gain}",
            dest=f"lambda_{gain}",
            type=float,
            default=None,
            help=f"adaptation rate of {gain.capitalize()}",
        )
    for name in GAIN_LIMIT_OPTIONS:
        g.add_argument(
            f"--{name.replace('_per_s', '').replace('_', '-')}",
            dest=name,
            type=float,
            default=None,
            help=f"gain limit {name}",
        )
    g = p.add_argument_group("trajectory")
    g.add_argument("--trajectory", default="sine", choices=sorted(TRAJECTORY_KINDS), help="kind (default sine)")
    for dest, (option, field, kinds) in TRAJECTORY_OPTIONS.items():
        g.add_argument(option, dest=dest, type=float, default=None, help=f"{field} ({', '.join(kinds)})")
    g.add_argument("--fade-in", type=float, default=None, metavar="S", help="fade in from the initial angle over S s")
    g.add_argument(
        "--initial-angle",
        type=float,
        default=None,
        metavar="RAD",
        help="starting angle (default: the trajectory's start)",
    )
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


def _parse_override(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep or not name.strip():
        raise UsageError("--subject-param", f"expected NAME=VALUE, got {text!r}")
    try:
        return name.strip(), float(value)
    except ValueError:
        raise UsageError(f"--subject-param {name.strip()}", f"not a number: {value!r}") from None


def _build_trajectory(args: argparse.Namespace) -> Any:
    from control_core.trajectories import make_trajectory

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
    return make_trajectory(kind, **params)


def _build_controller(args: argparse.Namespace) -> Any:
    from dataclasses import replace

    from control_core.controllers import AdaptationRates, controller_preset

    ctrl = controller_preset(args.controller, args.preset)
    changes: dict[str, Any] = {
        field: getattr(args, dest) for dest, field in CONTROLLER_OPTIONS.items() if getattr(args, dest) is not None
    }
    rates = {g: getattr(ctrl.adaptation, g) if args.lambda_all is None else args.lambda_all for g in ("kp", "ki", "kd")}
    rates.update(
        {g: getattr(args, f"lambda_{g}") for g in ("kp", "ki", "kd") if getattr(args, f"lambda_{g}") is not None}
    )
    changes["adaptation"] = AdaptationRates(**rates)
    limits = {n: getattr(args, n) for n in GAIN_LIMIT_OPTIONS if getattr(args, n) is not None}
    if limits:
        changes["gain_limits"] = replace(ctrl.gain_limits, **limits)
    return replace(ctrl, **changes)


def cmd_simulate(args: argparse.Namespace) -> int:
    """``orthosis simulate``: one configurable case, written as CSV."""

    from control_core.plant import EncoderParams
    from control_core.reproduce.experiments import write_csv
    from control_core.simulate import simulate
    from control_core.subject import subject_preset
    from control_core.trajectories import FadeIn, check_trajectory
    from control_core.validation import require_positive
    from control_core.wearer import WEARER_PRESETS

    require_positive("--dt", args.dt)
    subject = subject_preset(args.subject)
    overrides = dict(_parse_override(t) for t in args.subject_param)
    if overrides:
        subject = subject.with_overrides(**overrides)
    plant = subject.plant(stick_slip=True) if args.stick_slip else subject.plant()
    controller = _build_controller(args)
    inner = _build_trajectory(args)
    start = inner.position(0.0) if args.initial_angle is None else args.initial_angle
    traj = inner if args.fade_in is None else FadeIn(inner, start_angle_rad=start, fade_s=args.fade_in)
    if not args.no_check:
        check_trajectory(traj, subject.rom_min_rad, subject.rom_max_rad, subject.velocity_limit_rad_s)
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
    return EXIT_OK


def build_parser() -> argparse.ArgumentParser:
    """The parser with every subcommand; each sets ``func`` (args -> exit code)."""
    parser = _Parser(prog="orthosis", description="Powered knee orthosis: controller, simulation and dashboard.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    _add_reproduce(sub)
    _add_simulate(sub)
    _add_demo(sub)
    _add_providers(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse ``argv`` (default ``sys.argv[1:]``), run the subcommand, return its exit code."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, or a usage error already printed by the parser
        return exc.code if isinstance(exc.code, int) else EXIT_USAGE
    func: Handler | None = getattr(args, "func", None)
    if func is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE
    try:
        return func(args)
    except (ParameterError, UsageError) as exc:
        _print_error(exc.field, exc.reason)
        return EXIT_USAGE
    except ValueError as exc:
        _print_error("value", str(exc))
        return EXIT_USAGE
    except FloatingPointError as exc:
        _print_error("simulation", str(exc))
        return EXIT_FAILURE
    except OSError as exc:
        _print_error(str(exc.filename or "file"), exc.strerror or str(exc))
        return EXIT_FAILURE
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
