"""The paper's claims as checks on the reproduction's numbers.

Each claim names what the paper says, how it is checked here (a plain comparison of
numbers from the results dictionary), the figure that shows it, and the verdict for
each controller preset. Nothing is hard-coded: change the plant or a preset and the
verdicts follow.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from control_core.controllers import CONTROLLER_KINDS
from paper.experiments import PAPER_TABLE_II, PRESETS, SUBJECTS
from paper.metrics import SMOOTH_OVERSHOOT_RAD

NAMES = {"pid": "PID", "apid": "APID", "psmc": "PSMC", "apsmc": "APSMC"}
LIKE_PID_TOLERANCE = 0.10
"""PSMC counts as "like PID" when their RMSEs differ by at most this fraction."""
MAINTAIN_RATIO = 1.10
"""A law "maintains" its tracking from A to B when RMSE_B / RMSE_A is at most this."""
MAGNITUDE_FACTOR = 2.0
"""A simulated RMSE is "of the paper's order" within this factor of Table II."""
VISIBLE_GAIN_CHANGE = 0.05
"""A gain "visibly" adapts when it changes by at least this fraction of its initial value."""
DISTURBANCE_ERROR_RAD = 0.2
"""The paper's bound on the error the wearer's push causes under APSMC (Fig. 7)."""
H_INSENSITIVE = 0.05
"""Tracking RMSE "hardly" depends on H when it moves by at most this fraction."""


@dataclass(frozen=True, slots=True)
class Verdict:
    """Outcome of one check on one preset."""

    held: bool
    detail: str


@dataclass(frozen=True, slots=True)
class Claim:
    """One claim of the paper and its verdict per preset."""

    id: str
    source: str
    statement: str
    check: str
    figure: str
    verdicts: dict[str, Verdict]

    def to_dict(self) -> dict[str, Any]:
        """Plain-JSON form."""
        return asdict(self)


View = dict[str, Any]
Checker = Callable[[View], Verdict]


def preset_view(results: dict[str, Any], preset: str) -> View:
    """The tracking, safety, disturbance and H-sensitivity results of one preset."""
    key = "" if preset == "default" else f"_{preset}_preset"
    return {name: results[f"{name}{key}"] for name in ("tracking", "safety", "disturbance", "h_sensitivity")}


def _rmse(v: View, s: str, k: str) -> float:
    return float(v["tracking"][s][k]["rmse_rad"])


def _better(a: str, b: str) -> Checker:
    def check(v: View) -> Verdict:
        parts = [f"{s}: {_rmse(v, s, a):.4f} vs {_rmse(v, s, b):.4f}" for s in SUBJECTS]
        held = all(_rmse(v, s, a) < _rmse(v, s, b) for s in SUBJECTS)
        return Verdict(held, f"RMSE {NAMES[a]} vs {NAMES[b]}: " + "; ".join(parts))

    return check


def _psmc_like_pid(v: View) -> Verdict:
    rel = {s: abs(_rmse(v, s, "psmc") - _rmse(v, s, "pid")) / _rmse(v, s, "pid") for s in SUBJECTS}
    return Verdict(
        all(r <= LIKE_PID_TOLERANCE for r in rel.values()),
        "; ".join(
            f"{s}: PSMC {_rmse(v, s, 'psmc'):.4f}, PID {_rmse(v, s, 'pid'):.4f} ({rel[s]:.1%})" for s in SUBJECTS
        ),
    )


def _maintains(v: View) -> Verdict:
    ratio = {k: _rmse(v, "B", k) / _rmse(v, "A", k) for k in CONTROLLER_KINDS}
    held = ratio["apsmc"] <= MAINTAIN_RATIO and ratio["pid"] > ratio["apsmc"] and ratio["psmc"] > ratio["apsmc"]
    return Verdict(held, "RMSE B/A: " + ", ".join(f"{NAMES[k]} {ratio[k]:.2f}" for k in CONTROLLER_KINDS))


def _ranking(kinds: dict[str, float]) -> list[str]:
    return sorted(kinds, key=lambda k: kinds[k])


def _best_on_b(v: View) -> Verdict:
    rm = {k: _rmse(v, "B", k) for k in CONTROLLER_KINDS}
    best = min(rm, key=lambda k: rm[k])
    return Verdict(best == "apsmc", f"lowest on B: {NAMES[best]} ({rm[best]:.4f}); APSMC {rm['apsmc']:.4f}")


def _table_ranking(v: View) -> Verdict:
    parts = []
    held = True
    for s in SUBJECTS:
        sim = _ranking({k: _rmse(v, s, k) for k in CONTROLLER_KINDS})
        paper = _ranking(PAPER_TABLE_II[s])
        held = held and sim == paper
        parts.append(f"{s}: sim {' < '.join(NAMES[k] for k in sim)}; paper {' < '.join(NAMES[k] for k in paper)}")
    return Verdict(held, "; ".join(parts))


def _magnitude(v: View) -> Verdict:
    worst = ("", "", 1.0)
    for s in SUBJECTS:
        for k in CONTROLLER_KINDS:
            f = _rmse(v, s, k) / PAPER_TABLE_II[s][k]
            factor = max(f, 1.0 / f)
            if factor > worst[2]:
                worst = (s, k, factor)
    s, k, factor = worst
    return Verdict(
        factor <= MAGNITUDE_FACTOR,
        f"largest ratio: {NAMES[k]} on {s}, sim {_rmse(v, s, k):.4f} vs paper {PAPER_TABLE_II[s][k]:.4f} "
        f"(factor {factor:.1f})",
    )


def _gains_visible(v: View) -> Verdict:
    smallest = {
        g: min(abs(v["tracking"][s][k]["gains"][g]["relative_change"]) for s in SUBJECTS for k in ("apid", "apsmc"))
        for g in ("kp", "ki", "kd")
    }
    return Verdict(
        all(c >= VISIBLE_GAIN_CHANGE for c in smallest.values()),
        "smallest relative change over the run: " + ", ".join(f"{g.upper()} {c:.2%}" for g, c in smallest.items()),
    )


SCENARIOS = (("extensor push (paper wearer preset)", None), ("push against the motion", "against_motion"))


def _scenarios(v: View) -> list[tuple[str, dict[str, Any]]]:
    d = v["disturbance"]
    return [(label, d["by_controller"] if key is None else d[key]["by_controller"]) for label, key in SCENARIOS]


def _disturbance_small(v: View) -> Verdict:
    parts = []
    held = True
    for label, by in _scenarios(v):
        r = by["apsmc"]
        err = r["max_abs_error_in_bursts_rad"]
        held = held and err <= DISTURBANCE_ERROR_RAD
        parts.append(
            f"{label}: max |error| {err:.4f} rad, of which the push caused {r['error_caused_by_wearer_rad']:.4f} rad"
        )
    wearer = v["disturbance"]["max_abs_wearer_torque_nm"]
    return Verdict(held, "APSMC during the bursts, " + "; ".join(parts) + f" (wearer torque up to {wearer:.1f} N m)")


def _robust_vs_psmc(v: View) -> Verdict:
    parts = []
    held = True
    for label, by in _scenarios(v):
        a, p = by["apsmc"]["error_caused_by_wearer_rad"], by["psmc"]["error_caused_by_wearer_rad"]
        held = held and a < p
        parts.append(f"{label}: APSMC {a:.4f} rad, PSMC {p:.4f} rad")
    return Verdict(held, "error caused by the push: " + "; ".join(parts))


def _safety_smooth(v: View) -> Verdict:
    sf = v["safety"]
    parts = []
    held = True
    for k in ("psmc", "apsmc"):
        r = sf[k]
        ok = r["overshoot_rad"] < SMOOTH_OVERSHOOT_RAD and bool(r["reached"])
        held = held and ok
        reach = "never" if r["reach_time_s"] is None else f"{r['reach_time_s']:.2f} s"
        parts.append(f"{NAMES[k]}: overshoot {r['overshoot_rad']:.4f} rad, in band after {reach}")
    return Verdict(held, "; ".join(parts))


def _safety_pid_overshoots(v: View) -> Verdict:
    sf = v["safety"]
    smooth = max(sf["psmc"]["overshoot_rad"], sf["apsmc"]["overshoot_rad"])
    held = all(sf[k]["overshoot_rad"] > max(smooth, SMOOTH_OVERSHOOT_RAD) for k in ("pid", "apid"))
    return Verdict(held, ", ".join(f"{NAMES[k]} {sf[k]['overshoot_rad']:.4f} rad" for k in CONTROLLER_KINDS))


def _safety_gentler(v: View) -> Verdict:
    sf = v["safety"]
    speed = {k: sf[k]["peak_speed_towards_target_rad_s"] for k in CONTROLLER_KINDS}
    held = max(speed["psmc"], speed["apsmc"]) < min(speed["pid"], speed["apid"])
    return Verdict(
        held, "peak speed towards the target: " + ", ".join(f"{NAMES[k]} {speed[k]:.2f} rad/s" for k in speed)
    )


def _h_insensitive(v: View) -> Verdict:
    parts = []
    held = True
    for k in ("psmc", "apsmc"):
        by_h = v["h_sensitivity"][k]["rmse_rad_by_h_s"]
        ref = by_h["0.5"] if "0.5" in by_h else next(iter(by_h.values()))
        spread = max(abs(x - ref) / ref for x in by_h.values())
        held = held and spread <= H_INSENSITIVE
        parts.append(f"{NAMES[k]}: " + ", ".join(f"H {h} -> {x:.4f}" for h, x in by_h.items()) + f" ({spread:.1%})")
    return Verdict(held, "; ".join(parts))


CLAIMS: tuple[tuple[str, str, str, str, str, Checker], ...] = (
    (
        "apsmc_beats_psmc",
        "Table II, Sec. IV-B",
        "APSMC tracks more accurately than PSMC on both subjects.",
        "RMSE(APSMC) < RMSE(PSMC) on A and on B",
        "fig4, fig5",
        _better("apsmc", "psmc"),
    ),
    (
        "apid_beats_pid",
        "Table II, Sec. IV-B",
        "APID tracks more accurately than PID on both subjects.",
        "RMSE(APID) < RMSE(PID) on A and on B",
        "fig4, fig5",
        _better("apid", "pid"),
    ),
    (
        "psmc_like_pid",
        "Sec. I (citing [11])",
        "The best tracking PSMC achieves is like PID's.",
        f"|RMSE(PSMC) - RMSE(PID)| <= {LIKE_PID_TOLERANCE:.0%} of RMSE(PID) on A and on B",
        "fig4, fig5",
        _psmc_like_pid,
    ),
    (
        "apsmc_maintains",
        "Sec. IV-B",
        "With the same parameters APSMC keeps its accuracy from subject A to subject B, while PID and PSMC decline.",
        f"RMSE_B/RMSE_A <= {MAINTAIN_RATIO} for APSMC and larger for PID and for PSMC",
        "fig4, fig5",
        _maintains,
    ),
    (
        "apsmc_best_on_b",
        "Table II",
        "APSMC has the lowest RMSE of the four laws on subject B.",
        "argmin of RMSE on B is APSMC",
        "fig5",
        _best_on_b,
    ),
    (
        "table_ii_ranking",
        "Table II",
        "The order of the four laws by RMSE, per subject.",
        "simulated order equals Table II's on A and on B",
        "fig4, fig5",
        _table_ranking,
    ),
    (
        "table_ii_magnitude",
        "Table II",
        "RMSE values of 0.03-0.14 rad.",
        f"every simulated RMSE within a factor {MAGNITUDE_FACTOR:g} of Table II's",
        "fig4, fig5",
        _magnitude,
    ),
    (
        "gains_adapt_visibly",
        "Fig. 6",
        "The adaptive laws visibly retune Kp, Ki and Kd during tracking.",
        f"each gain of APID and APSMC changes by >= {VISIBLE_GAIN_CHANGE:.0%} of its initial value, both subjects",
        "fig6",
        _gains_visible,
    ),
    (
        "disturbance_small_error",
        "Sec. IV-B, Fig. 7",
        "With the wearer pushing against the orthosis, APSMC's error stays small (about 0.2 rad).",
        f"APSMC max |error| during the bursts <= {DISTURBANCE_ERROR_RAD} rad, both push directions",
        "fig7",
        _disturbance_small,
    ),
    (
        "apsmc_more_robust",
        "Abstract, Sec. V",
        "APSMC is more robust to external disturbance than PSMC.",
        "error caused by the push (vs the relaxed run): APSMC < PSMC, both push directions",
        "fig7",
        _robust_vs_psmc,
    ),
    (
        "safety_proxy_smooth",
        "Sec. IV-C, Fig. 8",
        "After the jump PSMC and APSMC reach the target smoothly, without overshoot.",
        f"overshoot < {SMOOTH_OVERSHOOT_RAD} rad and the target band reached in time (see definitions)",
        "fig8",
        _safety_smooth,
    ),
    (
        "safety_pid_overshoots",
        "Sec. IV-C, Fig. 8",
        "PID and APID overshoot after the jump.",
        f"overshoot of PID and of APID > {SMOOTH_OVERSHOOT_RAD} rad and > PSMC's and APSMC's",
        "fig8",
        _safety_pid_overshoots,
    ),
    (
        "safety_gentler",
        "Sec. IV-C",
        "The proxy-based laws respond more gently (safer) to the large error.",
        "peak speed towards the target: max(PSMC, APSMC) < min(PID, APID)",
        "fig8",
        _safety_gentler,
    ),
    (
        "h_insensitive_tracking",
        "Sec. IV-C",
        "While tracking (proxy on the sliding surface) H hardly changes the performance.",
        f"PSMC/APSMC RMSE on A with other H within {H_INSENSITIVE:.0%} of H = 0.5",
        "fig4",
        _h_insensitive,
    ),
)


def evaluate_claims(results: dict[str, Any]) -> list[Claim]:
    """Check every claim on every preset's results."""
    views = {p: preset_view(results, p) for p in PRESETS}
    return [
        Claim(cid, source, statement, check, figure, {p: fn(views[p]) for p in PRESETS})
        for cid, source, statement, check, figure, fn in CLAIMS
    ]
