"""The paper's claims case by case: in what share of a sweep's cases does each hold?

The claims, their sources and thresholds are those of
:mod:`paper.claims`; each is checked here on every case (the same
device and the same relative patient draw under every population) instead of on the
two nominal subjects. Differences from the reproduction are said in each check's text.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from paper import claims as paper_claims
from paper.experiments import PAPER_TABLE_II
from paper.metrics import SAFETY_DEADLINE_S, SMOOTH_OVERSHOOT_RAD
from sweeps.config import SweepConfig
from sweeps.frame import Frame, beats

KINDS = ("pid", "apid", "psmc", "apsmc")
Verdicts = np.ndarray | None


def _col(f: Frame, pop: str, law: str, name: str) -> np.ndarray:
    return np.asarray(f[(pop, law)][name], dtype=np.float64)


def _pops(config: SweepConfig) -> list[str]:
    return [p.name for p in config.populations]


def _paper_pops(config: SweepConfig) -> list[tuple[str, str]]:
    """(population, subject code) of the populations around the paper's subjects A and B."""
    return [(p.name, p.subject.code) for p in config.populations if p.subject.code in PAPER_TABLE_II]


def _all(parts: list[np.ndarray]) -> Verdicts:
    return np.logical_and.reduce(parts) if parts else None


def _needs(config: SweepConfig, laws: tuple[str, ...], test: str) -> bool:
    return test in config.tests and all(k in config.laws for k in laws)


def _beats(config: SweepConfig, f: Frame, a: str, b: str) -> Verdicts:
    if not _needs(config, (a, b), "tracking"):
        return None
    return _all([beats(f, p, a, b) for p in _pops(config)])


def _like_pid(config: SweepConfig, f: Frame) -> Verdicts:
    if not _needs(config, ("psmc", "pid"), "tracking"):
        return None
    parts = []
    for p in _pops(config):
        ps, pi = _col(f, p, "psmc", "tracking.rmse_rad"), _col(f, p, "pid", "tracking.rmse_rad")
        parts.append(np.abs(ps - pi) <= paper_claims.LIKE_PID_TOLERANCE * pi)
    return _all(parts)


def _maintains(config: SweepConfig, f: Frame) -> Verdicts:
    pops = dict((code, name) for name, code in _paper_pops(config))
    if "A" not in pops or "B" not in pops or not _needs(config, ("pid", "psmc", "apsmc"), "tracking"):
        return None
    ratio = {k: _col(f, pops["B"], k, "tracking.rmse_rad") / _col(f, pops["A"], k, "tracking.rmse_rad")
             for k in ("pid", "psmc", "apsmc")}  # fmt: skip
    return np.asarray(
        (ratio["apsmc"] <= paper_claims.MAINTAIN_RATIO)
        & (ratio["pid"] > ratio["apsmc"])
        & (ratio["psmc"] > ratio["apsmc"])
    )


def _rmse_matrix(f: Frame, pop: str) -> np.ndarray:
    return np.stack([_col(f, pop, k, "tracking.rmse_rad") for k in KINDS], axis=1)


def _best_on_b(config: SweepConfig, f: Frame) -> Verdicts:
    pops = [name for name, code in _paper_pops(config) if code == "B"]
    if not pops or not _needs(config, KINDS, "tracking"):
        return None
    return _all([np.argmin(_rmse_matrix(f, p), axis=1) == KINDS.index("apsmc") for p in pops])


def ranking_holds(config: SweepConfig, f: Frame) -> Verdicts:
    """Per case: the laws' order by RMSE is Table II's, on every population around A or B."""
    if not _paper_pops(config) or not _needs(config, KINDS, "tracking"):
        return None
    parts = []
    for name, code in _paper_pops(config):
        order = np.argsort(_rmse_matrix(f, name), axis=1)
        paper_order = [KINDS.index(k) for k in sorted(PAPER_TABLE_II[code], key=lambda k: PAPER_TABLE_II[code][k])]
        parts.append(np.all(order == np.asarray(paper_order), axis=1))
    return _all(parts)


def magnitude_holds(config: SweepConfig, f: Frame) -> Verdicts:
    """Per case: every RMSE within the claims' factor of Table II's, on every population around A or B."""
    if not _paper_pops(config) or not _needs(config, KINDS, "tracking"):
        return None
    parts = []
    for name, code in _paper_pops(config):
        ratio = _rmse_matrix(f, name) / np.asarray([PAPER_TABLE_II[code][k] for k in KINDS])
        parts.append(np.all(np.maximum(ratio, 1.0 / ratio) <= paper_claims.MAGNITUDE_FACTOR, axis=1))
    return _all(parts)


def _gains_visible(config: SweepConfig, f: Frame) -> Verdicts:
    kinds = tuple(k for k in ("apid", "apsmc") if k in config.laws)
    if not kinds or "tracking" not in config.tests:
        return None
    parts = []
    for p in _pops(config):
        for k in kinds:
            for g in ("kp", "ki", "kd"):
                initial = _col(f, p, k, f"controller.{g}")
                change = np.abs(_col(f, p, k, f"tracking.final_{g}") - initial) / np.where(initial > 0, initial, 1.0)
                parts.append(change >= paper_claims.VISIBLE_GAIN_CHANGE)
    return _all(parts)


def _disturbance(config: SweepConfig, f: Frame, robust: bool) -> Verdicts:
    if not _needs(config, ("psmc", "apsmc") if robust else ("apsmc",), "disturbance"):
        return None
    parts = []
    for p in _pops(config):
        if robust:
            name = "disturbance.max_abs_deviation_in_window_rad"
            parts.append(_col(f, p, "apsmc", name) < _col(f, p, "psmc", name))
        else:
            parts.append(
                _col(f, p, "apsmc", "disturbance.max_abs_error_in_window_rad") <= paper_claims.DISTURBANCE_ERROR_RAD
            )
    return _all(parts)


def _safety(config: SweepConfig, f: Frame, which: str) -> Verdicts:
    if not _needs(config, KINDS if which != "smooth" else ("psmc", "apsmc"), "safety"):
        return None
    parts = []
    for p in _pops(config):
        over = {k: _col(f, p, k, "safety.overshoot_rad") for k in config.laws}
        if which == "smooth":
            for k in ("psmc", "apsmc"):
                reach = _col(f, p, k, "safety.reach_time_s")
                parts.append((over[k] < SMOOTH_OVERSHOOT_RAD) & np.isfinite(reach) & (reach <= SAFETY_DEADLINE_S))
        elif which == "pid_overshoots":
            smooth = np.maximum(np.maximum(over["psmc"], over["apsmc"]), SMOOTH_OVERSHOOT_RAD)
            parts += [over["pid"] > smooth, over["apid"] > smooth]
        else:
            speed = {k: _col(f, p, k, "safety.peak_speed_towards_target_rad_s") for k in KINDS}
            parts.append(np.maximum(speed["psmc"], speed["apsmc"]) < np.minimum(speed["pid"], speed["apid"]))
    return _all(parts)


SWEEP_CHECKS: dict[str, tuple[str, Any]] = {
    "apsmc_beats_psmc": ("RMSE(APSMC) < RMSE(PSMC) on every population (a run that tripped loses)",
                         lambda c, f: _beats(c, f, "apsmc", "psmc")),
    "apid_beats_pid": ("RMSE(APID) < RMSE(PID) on every population (a run that tripped loses)",
                       lambda c, f: _beats(c, f, "apid", "pid")),
    "psmc_like_pid": ("|RMSE(PSMC) - RMSE(PID)| <= 10 % of RMSE(PID) on every population", _like_pid),
    "apsmc_maintains": ("RMSE_B/RMSE_A <= 1.1 for APSMC and larger for PID and PSMC (same case drawn around A and B)",
                        _maintains),
    "apsmc_best_on_b": ("argmin of RMSE over the four laws is APSMC, on the population around B", _best_on_b),
    "table_ii_ranking": ("order of the four laws by RMSE equals Table II's, on the populations around A and B",
                         ranking_holds),
    "table_ii_magnitude": ("every RMSE within a factor 2 of Table II's, on the populations around A and B",
                           magnitude_holds),
    "gains_adapt_visibly": ("each gain of APID and APSMC changes by >= 5 % during tracking, every population",
                            _gains_visible),
    "disturbance_small_error": ("APSMC max |error| during the bursts <= 0.2 rad, push against the motion only",
                                lambda c, f: _disturbance(c, f, robust=False)),
    "apsmc_more_robust": ("error caused by the push (vs the same case relaxed): APSMC < PSMC, push against the motion",
                          lambda c, f: _disturbance(c, f, robust=True)),
    "safety_proxy_smooth": ("PSMC and APSMC: overshoot < 0.02 rad, in the 0.05 rad band within 3.5 s, all populations",
                            lambda c, f: _safety(c, f, "smooth")),
    "safety_pid_overshoots": ("overshoot of PID and APID > 0.02 rad and > PSMC's and APSMC's, every population",
                              lambda c, f: _safety(c, f, "pid_overshoots")),
    "safety_gentler": ("peak speed towards the target: max(PSMC, APSMC) < min(PID, APID), every population",
                       lambda c, f: _safety(c, f, "gentler")),
}  # fmt: skip
"""Claim id -> (per-case check, function of (config, frame) giving per-case verdicts or None)."""


def evaluate_claims(config: SweepConfig, f: Frame) -> list[dict[str, Any]]:
    """Each paper claim with the share of cases where it holds (None when not evaluable)."""
    out = []
    for cid, source, statement, _check, _figure, _fn in paper_claims.CLAIMS:
        entry: dict[str, Any] = {"id": cid, "source": source, "statement": statement}
        if cid not in SWEEP_CHECKS:
            entry.update(check="needs runs with other values of H: not part of a sweep case", share=None, cases=0)
        else:
            text, fn = SWEEP_CHECKS[cid]
            verdicts = fn(config, f)
            entry["check"] = text
            entry["share"] = None if verdicts is None else float(np.mean(verdicts))
            entry["cases"] = 0 if verdicts is None else int(np.size(verdicts))
        out.append(entry)
    return out


def _paper_order(code: str) -> list[str]:
    return sorted(PAPER_TABLE_II[code], key=lambda k: PAPER_TABLE_II[code][k])


def table_ii_parts(config: SweepConfig, f: Frame) -> dict[str, dict[str, np.ndarray]] | None:
    """Per case, each pairwise order of Table II and each RMSE within the factor, per population around A or B."""
    if not _paper_pops(config) or not _needs(config, KINDS, "tracking"):
        return None
    parts: dict[str, dict[str, np.ndarray]] = {}
    for name, code in _paper_pops(config):
        order = _paper_order(code)
        rmse = {k: _col(f, name, k, "tracking.rmse_rad") for k in KINDS}
        row = {}
        for i, a in enumerate(order):
            for b in order[i + 1 :]:
                row[f"{a.upper()} < {b.upper()}"] = rmse[a] < rmse[b]
        for k in KINDS:
            ratio = rmse[k] / PAPER_TABLE_II[code][k]
            row[f"{k.upper()} within x{paper_claims.MAGNITUDE_FACTOR:g}"] = (
                np.maximum(ratio, 1.0 / ratio) <= paper_claims.MAGNITUDE_FACTOR
            )
        parts[name] = row
    return parts


def table_ii_scores(config: SweepConfig, f: Frame) -> tuple[np.ndarray, np.ndarray] | None:
    """Per case, the share of Table II's pairwise orders that hold and of its RMSEs within the factor."""
    parts = table_ii_parts(config, f)
    if parts is None:
        return None
    orders = [v for row in parts.values() for k, v in row.items() if "<" in k]
    within = [v for row in parts.values() for k, v in row.items() if "within" in k]
    return np.mean(orders, axis=0), np.mean(within, axis=0)


def table_ii_conditions(config: SweepConfig, f: Frame) -> dict[str, Any]:
    """Table II's ranking and magnitudes: overall, per part, and per tercile of each factor."""
    ranking, magnitude = ranking_holds(config, f), magnitude_holds(config, f)
    parts, scores = table_ii_parts(config, f), table_ii_scores(config, f)
    if ranking is None or magnitude is None or parts is None or scores is None:
        return {"evaluated": False}
    both = ranking & magnitude
    order_score, size_score = scores
    key = next(iter(f))
    by_factor = {}
    for factor in config.factors:
        values = np.asarray(f[key][factor], dtype=np.float64)
        bins = np.digitize(values, np.quantile(values, [1 / 3, 2 / 3]))
        rows: dict[str, dict[str, Any] | None] = {}
        for b, label in enumerate(("low", "mid", "high")):
            sel = bins == b
            if not np.any(sel):
                rows[label] = None
                continue
            rows[label] = {
                "range": [float(values[sel].min()), float(values[sel].max())],
                "order_score": float(np.mean(order_score[sel])),
                "magnitude_score": float(np.mean(size_score[sel])),
                "both": float(np.mean(both[sel])),
            }
        by_factor[factor] = rows
    return {
        "evaluated": True,
        "ranking": float(np.mean(ranking)),
        "magnitude": float(np.mean(magnitude)),
        "both": float(np.mean(both)),
        "order_score": float(np.mean(order_score)),
        "magnitude_score": float(np.mean(size_score)),
        "parts": {pop: {name: float(np.mean(v)) for name, v in row.items()} for pop, row in parts.items()},
        "by_factor": by_factor,
        "factor_population": key[0],
    }
