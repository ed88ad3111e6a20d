// Plotly figures: exercise preview, the session plots (with zoom-to-full-resolution) and
// the progress plots. Angles are shown as knee flexion in degrees.
//
// plotly.js (4.8 MB, from the installed plotly package at /vendor/plotly.min.js) is loaded
// after the page is ready (`loadPlotly`), never before: parsing it would hold up the page.
// Evaluating it holds the page's thread for 0.7-1.8 s, in which a press on E-STOP (or its
// key) is not handled, so it is never loaded while a session may be moving the leg: only
// once the page knows that none is (`setSessionLive(false)`), and plots asked for meanwhile
// are drawn when the session has ended.

import { plotText, RAD2DEG } from "./util.js";

const CONFIG = { responsive: true, displaylogo: false, modeBarButtonsToRemove: ["select2d", "lasso2d"] };
const FONT = { family: "system-ui, sans-serif", size: 12 };
let loading = null;
let sessionLive = null; // null: not known yet (treated as live)
let whenNoSession = [];

export function plotlyReady() {
  return typeof window.Plotly !== "undefined";
}

/** Whether a session is running or stopping; plotly.js waits while it is (or while unknown). */
export function setSessionLive(live) {
  sessionLive = Boolean(live);
  if (!sessionLive) {
    const waiting = whenNoSession;
    whenNoSession = [];
    waiting.forEach((resolve) => resolve());
  }
}

function noSessionLive() {
  if (sessionLive === false) return Promise.resolve();
  return new Promise((resolve) => whenNoSession.push(resolve));
}

const PLOTLY_URL = "/vendor/plotly.min.js";
const RETRY_MS = 2000;

/** Load plotly.js once (a classic script tag) when no session is live; resolves true when it is there.
 *
 * A download cut because the server went away (killed, restarting, the network dropped) is
 * tried again once the server answers, so the plots asked for meanwhile are drawn after it
 * comes back; only a server that answers and still does not serve the file gives up.
 */
export function loadPlotly() {
  if (plotlyReady()) return Promise.resolve(true);
  if (!loading) {
    loading = loadUntilAnswered().then((ok) => {
      if (!ok) loading = null;
      return ok;
    });
  }
  return loading;
}

async function loadUntilAnswered() {
  let failedWhileServerUp = 0;
  for (;;) {
    await noSessionLive();
    if (await scriptLoads()) return plotlyReady();
    if (await serverAnswers()) {
      failedWhileServerUp += 1;
      if (failedWhileServerUp >= 2) return false;
    } else {
      await new Promise((resolve) => setTimeout(resolve, RETRY_MS));
    }
  }
}

function scriptLoads() {
  return new Promise((resolve) => {
    const tag = document.createElement("script");
    tag.src = PLOTLY_URL;
    tag.async = true;
    tag.onload = () => resolve(true);
    tag.onerror = () => {
      tag.remove();
      resolve(false);
    };
    document.head.append(tag);
  });
}

async function serverAnswers() {
  try {
    await fetch("/api/health", { cache: "no-store" });
    return true;
  } catch {
    return false;
  }
}

const flex = (values) => (values || []).map((v) => (v === null || v === undefined ? null : -v * RAD2DEG));
const deg = (values) => (values || []).map((v) => (v === null || v === undefined ? null : v * RAD2DEG));

function missing(node) {
  node.textContent = "Plot library not available (the server should serve /vendor/plotly.min.js).";
  node.classList.add("plot-missing");
}

/** The planned knee flexion against the patient's range of motion. */
export async function drawPreview(node, res, romMinRad, romMaxRad) {
  if (!(await loadPlotly())) return missing(node);
  const t = res.t_s || [];
  const q = flex(res.q_des_rad);
  // Flexion: the range of motion's minimum angle is its largest flexion.
  const romMin = -romMaxRad * RAD2DEG;
  const romMax = -romMinRad * RAD2DEG;
  const t1 = t.length ? t[t.length - 1] : 1;
  const band = (y0, y1) => ({ type: "rect", xref: "paper", x0: 0, x1: 1, y0, y1, fillcolor: "rgba(200,30,30,0.10)", line: { width: 0 }, layer: "below" });
  const line = (y) => ({ type: "line", xref: "paper", x0: 0, x1: 1, y0: y, y1: y, line: { color: "#b3261e", width: 1.5, dash: "dash" } });
  const lo = Math.min(romMin, ...q) - 10;
  const hi = Math.max(romMax, ...q) + 10;
  const shapes = [];
  if (Number.isFinite(romMin) && Number.isFinite(romMax)) {
    shapes.push(band(lo, romMin), band(romMax, hi), line(romMin), line(romMax));
  }
  const data = [
    { x: t, y: q, type: "scatter", mode: "lines", name: "planned angle", line: { color: res.ok === false ? "#b3261e" : "#1f5fa8", width: 2 } },
  ];
  const layout = {
    font: FONT,
    margin: { l: 55, r: 15, t: 10, b: 40 },
    xaxis: { title: { text: "time (s)" }, range: [0, t1] },
    yaxis: { title: { text: "knee flexion (°)" }, range: [lo, hi], zeroline: false },
    shapes,
    showlegend: false,
    annotations: Number.isFinite(romMin) ? [
      { xref: "paper", x: 1, y: romMax, yanchor: "bottom", xanchor: "right", text: `largest flexion ${romMax.toFixed(0)}°`, showarrow: false, font: { color: "#b3261e", size: 11 } },
      { xref: "paper", x: 1, y: romMin, yanchor: "top", xanchor: "right", text: `extension limit ${romMin.toFixed(0)}°`, showarrow: false, font: { color: "#b3261e", size: 11 } },
    ] : [],
  };
  window.Plotly.react(node, data, layout, CONFIG);
}

const ROWS = [
  { key: "angle", title: "flexion (°)" },
  { key: "error", title: "error (°)" },
  { key: "torque", title: "assistance (N·m)" },
];
/** The controller's gains: an engineer's panel, drawn on request under the others. */
const GAINS_ROW = { key: "gains", title: "Kp" };

function errorOf(s) {
  if (Array.isArray(s.error_rad)) return s.error_rad;
  const qd = s.q_des_rad || [];
  const q = s.q_rad || [];
  return qd.map((v, i) => v - q[i]);
}

function traces(s, { label, dash, colors, gains }) {
  const t = s.t_s || [];
  const mk = (y, name, axis, color, extra = {}) => ({
    x: t, y, name: plotText(`${label}${name}`), type: "scatter", mode: "lines", yaxis: axis,
    line: { color, width: 1.4, dash }, legendgroup: label, ...extra,
  });
  const clinical = [
    mk(flex(s.q_des_rad), "target", "y", colors.des),
    mk(flex(s.q_rad), "knee", "y", colors.q),
    mk(deg(errorOf(s)), "error", "y2", colors.err),
    mk(s.tau_nm || [], "torque", "y3", colors.tau),
  ];
  if (!gains) return clinical;
  return [
    ...clinical,
    mk(s.kp || [], "Kp", "y4", colors.kp),
    mk(s.ki || [], "Ki", "y5", colors.ki),
    mk(s.kd || [], "Kd", "y5", colors.kd),
  ];
}

const MAIN = { des: "#7a7a7a", q: "#1f5fa8", err: "#b3261e", tau: "#2e7d32", kp: "#6a1b9a", ki: "#ef6c00", kd: "#00838f" };
const OTHER = { des: "#9e9e9e", q: "#ff6f00", err: "#6d4c41", tau: "#c2185b", kp: "#283593", ki: "#9e9d24", kd: "#4e342e" };

/**
 * The session figure: the knee against its target, the error and the assistance, stacked
 * on one time axis; with `gains`, the controller's gains in a fourth panel below them.
 */
export async function drawSession(node, main, compare, { mainId, compareId, range, gains = false } = {}) {
  if (!(await loadPlotly())) return missing(node);
  const data = traces(main, { label: compare ? `#${mainId} ` : "", colors: MAIN, gains });
  if (compare) data.push(...traces(compare, { label: `#${compareId} `, dash: "dash", colors: OTHER, gains }));
  const rows = gains ? [...ROWS, GAINS_ROW] : ROWS;
  const gap = 0.04;
  const h = (1 - gap * (rows.length - 1)) / rows.length;
  const domain = (i) => {
    const top = 1 - i * (h + gap);
    return [Math.max(0, top - h), top];
  };
  const layout = {
    font: FONT,
    margin: { l: 60, r: 60, t: 10, b: 40 },
    height: 180 * rows.length,
    uirevision: "session",
    hovermode: "x unified",
    legend: { orientation: "h", y: -0.08 },
    xaxis: { title: { text: "time (s)" }, anchor: `y${rows.length}`, ...(range ? { range, autorange: false } : { autorange: true }) },
  };
  rows.forEach((row, i) => {
    layout[i === 0 ? "yaxis" : `yaxis${i + 1}`] = { domain: domain(i), title: { text: row.title } };
  });
  if (gains) layout.yaxis5 = { overlaying: "y4", side: "right", title: { text: "Ki, Kd" } };
  node._drawing = true;
  return Promise.resolve(window.Plotly.react(node, data, layout, CONFIG)).finally(() => {
    node._drawing = false;
  });
}

/** Small plot of values over dates (progress): `series` = [{name, x (ISO dates), y}]. */
const DAY_MS = 86_400_000;

/**
 * A time axis of sessions over days and weeks: dates on the ticks, the time of day on
 * hover. Points less than a day apart get a day either side, so one session never reads as
 * a scale of milliseconds.
 */
export function dateAxis(times) {
  const ms = times.map((t) => Date.parse(t)).filter(Number.isFinite);
  const axis = { type: "date", tickformat: "%e %b %Y", hoverformat: "%e %b %Y, %H:%M" };
  if (!ms.length) return axis;
  let [lo, hi] = [Math.min(...ms), Math.max(...ms)];
  if (hi - lo < DAY_MS) {
    [lo, hi] = [lo - DAY_MS, hi + DAY_MS];
    axis.range = [new Date(lo).toISOString(), new Date(hi).toISOString()];
  }
  // Over a fortnight or less, a tick a day: plotly's half-day ticks read "25 Dec 2026" twice.
  if (hi - lo <= 14 * DAY_MS) axis.dtick = DAY_MS;
  return axis;
}

/** Plotly's error bars for 95 % half-widths (a value without one gets no bar, never a bar of 0). */
export function intervalBars(halfWidths) {
  return { type: "data", array: halfWidths.map((h) => (h === null || h === undefined ? NaN : h)), visible: true, thickness: 1.2, width: 4 };
}

export async function drawSeries(node, series, title) {
  if (!(await loadPlotly())) return missing(node);
  const data = series.map((s) => ({
    x: s.x,
    y: s.y,
    name: plotText(s.name),
    type: "scatter",
    mode: "lines+markers",
    connectgaps: true,
    ...(s.marker ? { marker: s.marker } : {}),
    ...(s.text ? { text: s.text.map(plotText), hoverinfo: "x+y+text" } : {}),
    ...(s.errors ? { error_y: intervalBars(s.errors) } : {}),
  }));
  const layout = {
    font: FONT,
    title: { text: plotText(title), font: { size: 13 }, x: 0, xanchor: "left" },
    margin: { l: 50, r: 10, t: 34, b: 40 },
    xaxis: dateAxis(series.flatMap((s) => s.x)),
    showlegend: series.length > 1,
    legend: { orientation: "h", y: -0.25 },
  };
  return window.Plotly.react(node, data, layout, { ...CONFIG, displayModeBar: false });
}

/**
 * Call `onZoom([t0, t1])` when the user zooms the time axis, `onZoom(null)` when the
 * view is reset (autorange).
 */
export function onTimeZoom(node, onZoom) {
  if (!plotlyReady() || node._zoomBound) return;
  node._zoomBound = true;
  node.on("plotly_relayout", (ev) => {
    if (!ev || node._drawing) return;
    if (ev["xaxis.autorange"] === true) {
      onZoom(null);
      return;
    }
    const r0 = ev["xaxis.range[0]"] ?? (Array.isArray(ev["xaxis.range"]) ? ev["xaxis.range"][0] : undefined);
    const r1 = ev["xaxis.range[1]"] ?? (Array.isArray(ev["xaxis.range"]) ? ev["xaxis.range"][1] : undefined);
    if (r0 !== undefined && r1 !== undefined) onZoom([Number(r0), Number(r1)]);
  });
}
