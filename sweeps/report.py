"""The Markdown report of a sweep, written from its summary alone."""

from __future__ import annotations

from typing import Any

from paper.experiments import PAPER_TABLE_II
from sweeps.config import SweepConfig

LABELS = {"pid": "PID", "apid": "APID", "psmc": "PSMC", "apsmc": "APSMC"}


def _f(value: Any, fmt: str = ".4f") -> str:
    return "-" if value is None else format(value, fmt)


def _pct(value: Any) -> str:
    return "-" if value is None else f"{100 * value:.1f} %"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return out + ["| " + " | ".join(r) + " |" for r in rows] + [""]


def _setup(config: SweepConfig, s: dict[str, Any]) -> list[str]:
    m = s["meta"]
    mode = f"Saltelli design, base sample {m['base_samples']}" if m["sensitivity"] else "Monte Carlo"
    lines = [
        "## What was swept", "",
        f"- {m['cases']} cases per population ({mode}), seed {m['seed']}, {m['chunks']} chunks, {m['rows']} rows "
        "(one per case, population and law).",
        f"- Laws: {', '.join(LABELS[k] for k in m['laws'])} (`{m['preset']}` preset); tests: "
        + ", ".join(f"{t} ({m['durations_s'][t]:g} s)" for t in m["tests"])
        + f"; plant friction `{m['friction']}`; safety supervisor {'on' if m['supervisor'] else 'off'}.",
        "- Every run starts on its trajectory. Metrics cover the session's ticks: all of them, or those up to the "
        "supervisor's trip (after it the leg is in the safe stop).", "",
    ]  # fmt: skip
    for pop in config.populations:
        dists = m["distributions"][pop.name]
        lines.append(f"Population **{pop.name}** (around subject {pop.subject.code}), varied:")
        lines += [f"- `{k}`: {v}" for k, v in dists.items()]
        fixed = [
            f"`{k}` = {d.a:g}"
            for k, d in pop.distributions.items()
            if not d.varies and k.startswith(("nonideal", "encoder"))
        ]
        lines += [f"- fixed: {', '.join(fixed)}", ""]
    return lines


def _tracking(config: SweepConfig, s: dict[str, Any]) -> list[str]:
    if "tracking" not in config.tests:
        return []
    rows = []
    for pop in config.populations:
        for k in config.laws:
            r = s["by_law"][pop.name][k]["rmse_rad"]
            paper = PAPER_TABLE_II.get(pop.subject.code, {}).get(k)
            rows.append(
                [pop.name, LABELS[k], _f(r["median"]), f"{_f(r['p05'])} - {_f(r['p95'])}", _f(r["mean"]), _f(paper)]
            )
    lines = ["## Tracking RMSE per law", ""]
    lines += _table(["population", "law", "median (rad)", "5-95 % (rad)", "mean (rad)", "paper Table II"], rows)
    rows = [[p, _pct(v.get("apsmc_beats_psmc")), _pct(v.get("apid_beats_pid"))] for p, v in s["p_beats"].items()]
    lines += ["Share of cases in which one law tracks better than the other on the same case:", ""]
    lines += _table(["population", "P(APSMC beats PSMC)", "P(APID beats PID)"], rows)
    rows = []
    for pop in config.populations:
        for k in config.laws:
            b = s["by_law"][pop.name][k]
            hits = b["gain_limit_hits"]
            rows.append([pop.name, LABELS[k], _pct(b["saturated_fraction"]["mean"]),
                         *(f"{hits[g]['mean']:.1f} ({_pct(hits[g]['cases_with_hits'])})" for g in ("kp", "ki", "kd")),
                         *(_f(b["final_gains"][g]["median"], ".4g") for g in ("kp", "ki", "kd"))])  # fmt: skip
    lines += ["Torque saturation (share of ticks at the limit) and gain-limit hits during tracking (mean ticks per "
              "case, share of cases with any), median final gains:", ""]  # fmt: skip
    header = ["population", "law", "saturation", "Kp hits", "Ki hits", "Kd hits", "Kp final", "Ki final", "Kd final"]
    return lines + _table(header, rows)


def _safety(config: SweepConfig, s: dict[str, Any]) -> list[str]:
    lines = []
    if "safety" in config.tests:
        rows = []
        for pop in config.populations:
            for k in config.laws:
                b = s["by_law"][pop.name][k]
                o, v = b["safety_overshoot_rad"], b["safety_peak_speed_rad_s"]
                rows.append(
                    [pop.name, LABELS[k], _f(o["median"]), _f(o["p95"]), _f(v["median"], ".2f"), _f(v["p95"], ".2f")]
                )
        lines += ["## Safety test: overshoot and peak speed after the 0.6 rad jump", ""]
        lines += _table(["population", "law", "overshoot median (rad)", "overshoot p95", "peak speed median (rad/s)",
                         "peak speed p95"], rows)  # fmt: skip
    rows = []
    for pop in config.populations:
        for k in config.laws:
            b = s["by_law"][pop.name][k]
            cells = [_pct(b["trip_fraction"][t]) for t in config.tests]
            reasons = sorted({r for t in config.tests for r in b["trip_reasons"][t]})
            rows.append([pop.name, LABELS[k], *cells, ", ".join(reasons) or "-"])
    lines += ["## Safe stops", "", "Share of cases in which the supervisor tripped (then the one safe stop ran):", ""]
    lines += _table(["population", "law", *config.tests, "reasons"], rows)
    return lines


def _claims(s: dict[str, Any]) -> list[str]:
    rows = [[c["id"], c["source"], c["statement"], c["check"], _pct(c["share"])] for c in s["claims"]]
    lines = ["## The paper's claims, case by case", "",
             "Share of cases in which each claim of the paper holds (checked as in `orthosis reproduce`, on each "
             "case instead of the nominal subjects):", ""]  # fmt: skip
    return lines + _table(["claim", "source", "statement", "check per case", "holds in"], rows)


def _agreement(rows: dict[str, Any]) -> float:
    return float(rows["order_score"] + rows["magnitude_score"])


def _table_ii(s: dict[str, Any]) -> list[str]:
    t2 = s["table_ii"]
    if not t2.get("evaluated"):
        return [
            "## Table II",
            "",
            "Not evaluated: it needs the four laws, the tracking test and a population around A or B.",
            "",
        ]
    lines = [
        "## Under which non-idealities do Table II's ranking and magnitudes appear?", "",
        f"Table II's full ranking (the order of the four laws, on every population around A and B) holds in "
        f"{_pct(t2['ranking'])} of the cases, its magnitudes (every RMSE within a factor 2 of the paper's) in "
        f"{_pct(t2['magnitude'])}, both in {_pct(t2['both'])}. On average a case reproduces "
        f"{_pct(t2['order_score'])} of Table II's pairwise orders and {_pct(t2['magnitude_score'])} of its RMSEs "
        "within the factor.", "",
    ]  # fmt: skip
    rows = [[pop, name, _pct(share)] for pop, parts in t2["parts"].items() for name, share in parts.items()]
    lines += ["Each part of Table II, share of cases in which it holds:", ""]
    lines += _table(["population", "part of Table II", "holds in"], rows)
    ranked = []
    for factor, terciles in t2["by_factor"].items():
        if any(terciles[b] is None for b in ("low", "mid", "high")):
            continue
        values = [_agreement(terciles[b]) for b in ("low", "mid", "high")]
        ranked.append((max(values) - min(values), factor, terciles))
    ranked.sort(key=lambda r: r[0], reverse=True)
    rows = []
    for _, factor, t in ranked:
        cells = [f"{_pct(t[b]['order_score'])} / {_pct(t[b]['magnitude_score'])}" for b in ("low", "mid", "high")]
        rows.append([f"`{factor}`", *cells, f"{t['low']['range'][0]:.4g} .. {t['high']['range'][1]:.4g}"])
    lines += [
        "Per factor: mean share of Table II's pairwise orders / of its RMSEs within x2, in the factor's lower, middle "
        f"and upper third (values of population {t2['factor_population']}); the factors that move it most first:", "",
    ]  # fmt: skip
    lines += _table(["factor", "low third", "middle third", "high third", "range"], rows)
    if ranked and ranked[0][0] > 0:
        parts = []
        for _, factor, t in ranked[:3]:
            best = max(("low", "mid", "high"), key=lambda b: _agreement(t[b]))
            lo, hi = t[best]["range"]
            parts.append(f"`{factor}` in {lo:.4g} .. {hi:.4g} ({_pct(t[best]['order_score'])} of the orders, "
                         f"{_pct(t[best]['magnitude_score'])} of the magnitudes)")  # fmt: skip
        verdict = "in none of the cases" if t2["both"] == 0 else f"together in {_pct(t2['both'])} of the cases"
        lines += [f"Answer: Table II's ranking and magnitudes appear {verdict}; the agreement is highest with "
                  + "; ".join(parts) + ".", ""]  # fmt: skip
    return lines


def _sobol(s: dict[str, Any]) -> list[str]:
    sob = s.get("sobol")
    if not sob:
        return [
            "## Sensitivity",
            "",
            "No Sobol indices: set `sensitivity = true` in `[sweep]` to sample a Saltelli design.",
            "",
        ]
    rows = []
    for name, m in sob["metrics"].items():
        if "skipped" in m:
            rows.append([name, f"skipped: {m['skipped']}", "", ""])
            continue
        top = sorted(m.items(), key=lambda kv: kv[1]["ST"], reverse=True)[:3]
        cells = [f"`{f}` ST {v['ST']:.2f}±{v['ST_conf']:.2f}, S1 {v['S1']:.2f}" for f, v in top]
        rows.append([name, *cells])
    lines = ["## Which factor drives each metric (Sobol indices)", "",
             f"SALib Sobol analysis of the Saltelli design (base sample {sob['base_samples']}, {len(sob['factors'])} "
             "factors; ± is the 95 % confidence half-width, wide at this sample size). The three factors with the "
             "largest total index per metric:", ""]  # fmt: skip
    return lines + _table(["metric", "first", "second", "third"], rows)


def render_report(config: SweepConfig, summary: dict[str, Any], figures: list[str]) -> str:
    """The report (``report.md``)."""
    lines = ["# Robustness sweep of the four laws", "",
             "Generated by `orthosis sweep` from the dataset in `cases/` (Parquet, one row per case, population and "
             "law); every number below is computed from it.", ""]  # fmt: skip
    lines += _setup(config, summary) + _tracking(config, summary) + _safety(config, summary)
    lines += _claims(summary) + _table_ii(summary) + _sobol(summary)
    lines += ["## Figures", ""] + [f"![{name}]({name})" for name in figures] + [""]
    return "\n".join(lines)
