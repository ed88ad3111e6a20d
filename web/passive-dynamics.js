// The subject's passive dynamics over time, on the pendulum-test page: R2, stiffness,
// damping and the reflex threshold of each test (GET /api/subjects/{id}/passive-dynamics,
// in SI) and the versions of the subject's model with their provenance
// (GET /api/subjects/{id}/models), both shown in a clinician's units (degrees).

import { get } from "./api.js";
import { dateAxis, intervalBars, loadPlotly } from "./plots.js";
import { el, fmt, fmtDate, flexionDeg, isNum, RAD2DEG } from "./util.js";

/** A value per radian as the same value per degree (N·m/rad → N·m/°). */
const perDeg = (v) => (isNum(v) ? v / RAD2DEG : null);

const perSecondDeg = (v) => (isNum(v) ? v * RAD2DEG : null);

/** Each row: key, label, unit, the value shown, its 95 % interval's half-width (none for R2). */
const SERIES = [
  ["r2", "R2", "", (e) => e.r2, () => null],
  ["stiffness", "stiffness", "N·m/°", (e) => perDeg(e.K), (e) => perDeg(e.half_widths_95?.K)],
  ["damping", "damping", "N·m·s/°", (e) => perDeg(e.B), (e) => perDeg(e.half_widths_95?.B)],
  ["reflex", "reflex threshold", "°/s", (e) => perSecondDeg(e.reflex_threshold_rad_s), (e) => perSecondDeg(e.half_widths_95?.reflex_threshold_rad_s)],
];

/** The model versions' columns: heading and the value shown from the plant (SI, paper symbols). */
const MODEL_COLUMNS = [
  ["leg inertia (kg·m²)", (p) => fmt(p.J, 3)],
  ["stiffness (N·m/°)", (p) => fmt(perDeg(p.K), 3)],
  ["damping (N·m·s/°)", (p) => fmt(perDeg(p.B), 4)],
  ["rest angle (° flexion)", (p) => (isNum(p.q_r) ? fmt(flexionDeg(p.q_r), 1) : "—")],
];

/** The card's content: the plot node and the model-versions table. */
export function progressCard() {
  return el(
    "section",
    { class: "card" },
    el("h2", { text: "Over time" }),
    el("p", { class: "hint", text: "One point per pendulum test of the subject (completed or stopped); stiffness, damping and the reflex threshold come from the test's accepted identification, else its latest one, with their 95 % intervals as bars." }),
    el("div", { id: "pd-progress-plot", class: "plot", style: "height: 420px", "data-testid": "pd-progress-plot" }),
    el("h3", { text: "Model versions" }),
    el("table", { id: "pd-models", class: "table", "data-testid": "pd-models" }),
  );
}

async function drawSeries(node, series) {
  if (!(await loadPlotly())) {
    node.textContent = "Plot library not available.";
    return;
  }
  const x = series.map((e) => e.started_at);
  const text = series.map((e) => `session ${e.session_id}`);
  const n = SERIES.length;
  const data = SERIES.map(([, label, , pick, half], i) => ({
    x,
    y: series.map((e) => pick(e) ?? null),
    ...(series.some((e) => isNum(half(e))) ? { error_y: intervalBars(series.map(half)) } : {}),
    text,
    type: "scatter",
    mode: "lines+markers",
    name: label,
    xaxis: "x",
    yaxis: i === 0 ? "y" : `y${i + 1}`,
  }));
  const layout = { margin: { l: 70, r: 15, t: 10, b: 40 }, showlegend: false, grid: { rows: n, columns: 1, pattern: "coupled" }, xaxis: dateAxis(x) };
  SERIES.forEach(([, label, unit], i) => {
    layout[i === 0 ? "yaxis" : `yaxis${i + 1}`] = { title: { text: unit ? `${label} (${unit})` : label } };
  });
  window.Plotly.react(node, data, layout, { responsive: true, displaylogo: false });
  node.dataset.points = String(series.filter((e) => e.r2 !== null).length);
}

function drawModels(table, models) {
  const head = el("tr", {}, ...["version", "provenance", "since", ...MODEL_COLUMNS.map(([h]) => h), ""].map((h) => el("th", { text: h })));
  const rows = models.map((m) =>
    el(
      "tr",
      { "data-testid": `pd-model-${m.version}` },
      el("td", { text: m.version }),
      el("td", { text: m.provenance }),
      el("td", { text: fmtDate(m.created_at) }),
      ...MODEL_COLUMNS.map(([, show]) => el("td", { text: m.plant ? show(m.plant) : "—" })),
      el("td", { text: m.current ? "current" : "" }),
    ),
  );
  table.replaceChildren(el("thead", {}, head), el("tbody", {}, ...rows));
}

/** Fetch and draw the subject's series and model versions into the card; the series (oldest first). */
export async function showProgress(subjectId) {
  const plot = document.getElementById("pd-progress-plot");
  const table = document.getElementById("pd-models");
  if (!subjectId) {
    plot.replaceChildren();
    table.replaceChildren();
    return [];
  }
  const [dynamics, models] = await Promise.all([get(`/api/subjects/${subjectId}/passive-dynamics`), get(`/api/subjects/${subjectId}/models`)]);
  drawSeries(plot, dynamics.series);
  drawModels(table, models);
  return dynamics.series;
}
