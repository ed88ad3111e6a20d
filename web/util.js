// Small DOM and formatting helpers shared by the views.

export const $ = (sel, root = document) => root.querySelector(sel);
export const $$ = (sel, root = document) => Array.from(root.querySelectorAll(sel));

/** Create an element: el("td", {class: "x", text: "..."}, child, ...). */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "text") node.textContent = v;
    else if (k === "class") node.className = v;
    else if (k === "dataset") Object.assign(node.dataset, v);
    else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children) {
    if (c === null || c === undefined) continue;
    node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return node;
}

/**
 * Text for a Plotly label (trace name, title, legend): Plotly reads a small HTML subset
 * there (links, bold, colours), so user text is escaped and shown as it was typed.
 */
export function plotText(s) {
  return String(s ?? "").replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;");
}

export function isNum(x) {
  return typeof x === "number" && Number.isFinite(x);
}

export function fmt(x, digits = 3) {
  return isNum(x) ? x.toFixed(digits) : "—";
}

export const RAD2DEG = 180 / Math.PI;

/** "0.123 rad (7.0°)" */
export function fmtRad(x, digits = 3) {
  return isNum(x) ? `${x.toFixed(digits)} rad (${(x * RAD2DEG).toFixed(1)}°)` : "—";
}

/** Knee flexion in degrees of the plant's angle (0 = full extension, -pi/2 rad = 90° flexion). */
export function flexionDeg(qRad) {
  return -qRad * RAD2DEG;
}

/** "46° flexion", "3° hyperextension", "0° (full extension)". */
export function fmtAngle(qRad) {
  if (!isNum(qRad)) return "—";
  const deg = flexionDeg(qRad);
  if (Math.abs(deg) < 0.5) return "0° (full extension)";
  return deg > 0 ? `${deg.toFixed(0)}° flexion` : `${(-deg).toFixed(0)}° hyperextension`;
}

/** A knee angle as people read it, with the radians a motor or a script uses: "69° flexion (-1.200 rad)". */
export function fmtAngleRad(qRad) {
  return isNum(qRad) ? `${fmtAngle(qRad)} (${qRad.toFixed(3)} rad)` : "—";
}

/** An angle difference (error, range) in degrees. */
export function fmtDeg(rad, digits = 1) {
  return isNum(rad) ? `${(rad * RAD2DEG).toFixed(digits)}°` : "—";
}

/** "1:05" (minutes:seconds). */
export function fmtClock(s) {
  if (!isNum(s)) return "—";
  const total = Math.max(0, Math.round(s));
  return `${Math.floor(total / 60)}:${String(total % 60).padStart(2, "0")}`;
}

export function fmtDuration(s) {
  if (!isNum(s)) return "—";
  if (s < 60) return `${s.toFixed(1)} s`;
  const m = Math.floor(s / 60);
  return `${m} min ${(s - 60 * m).toFixed(0).padStart(2, "0")} s`;
}

/** Dates may come as ISO strings or epoch seconds. */
export function parseDate(v) {
  if (v === null || v === undefined || v === "") return null;
  if (typeof v === "number") return new Date(v > 1e12 ? v : v * 1000);
  const d = new Date(v);
  return Number.isNaN(d.getTime()) ? null : d;
}

export function fmtDate(v) {
  const d = parseDate(v);
  if (!d) return v ? String(v) : "—";
  const pad = (n) => String(n).padStart(2, "0");
  return `${d.getFullYear()}-${pad(d.getMonth() + 1)}-${pad(d.getDate())} ${pad(d.getHours())}:${pad(d.getMinutes())}:${pad(d.getSeconds())}`;
}

export function debounce(fn, ms) {
  let timer = null;
  const call = (...args) => {
    clearTimeout(timer);
    timer = setTimeout(() => fn(...args), ms);
  };
  call.cancel = () => clearTimeout(timer);
  return call;
}

/** Human label of a parameter name: "amplitude_rad" -> "Amplitude (rad)". */
const LABELS = {
  kp: "Kp (N·m/rad)",
  ki: "Ki (N·m/(rad·s))",
  kd: "Kd (N·m·s/rad)",
  h_s: "H (s)",
  force_limit_nm: "F, force limit (N·m)",
  torque_limit_nm: "Torque limit (N·m)",
  centre_rad: "Centre (rad)",
  amplitude_rad: "Amplitude (rad)",
  period_s: "Period (s)",
  duration_s: "Duration (s)",
  switch_time_s: "Switch time (s)",
  final_rad: "Final angle (rad)",
  angle_rad: "Angle (rad)",
  start_rad: "Start angle (rad)",
  end_rad: "End angle (rad)",
  move_time_s: "Move time (s)",
  start_time_s: "Start time (s)",
  rom_min_rad: "ROM min (rad)",
  rom_max_rad: "ROM max (rad)",
  rom_margin_rad: "ROM margin (rad)",
  velocity_limit_rad_s: "Velocity limit (rad/s)",
  tracking_error_limit_rad: "Tracking error limit (rad)",
  feedback_timeout_s: "Feedback timeout (s)",
  max_stall_s: "Longest computer stall ridden through (s)",
  damping_nm_s_rad: "Safe-stop damping (N·m·s/rad)",
  damping_torque_max_nm: "Safe-stop damping torque max (N·m)",
  ramp_s: "Safe-stop ramp (s)",
  damping_s: "Safe-stop damping hold (s)",
  estop_damping_s: "E-stop damping hold (s)",
  estop_ramp_s: "E-stop ramp (s)",
  kp_min: "Kp min",
  kp_max: "Kp max",
  ki_min: "Ki min",
  ki_max: "Ki max",
  kd_min: "Kd min",
  kd_max: "Kd max",
  kp_rate_max_per_s: "Kp max rate (/s)",
  ki_rate_max_per_s: "Ki max rate (/s)",
  kd_rate_max_per_s: "Kd max rate (/s)",
};

export function labelFor(name) {
  if (LABELS[name]) return LABELS[name];
  const m = name.match(/^(.*?)_(rad_s|rad|s|nm|kg|m|kgm2|nm_s_rad|nm_rad|hz|us)$/);
  const units = { rad_s: "rad/s", rad: "rad", s: "s", nm: "N·m", kg: "kg", m: "m", kgm2: "kg·m²", nm_s_rad: "N·m·s/rad", nm_rad: "N·m/rad", hz: "Hz", us: "µs" };
  const base = (m ? m[1] : name).replace(/_/g, " ");
  const nice = base.charAt(0).toUpperCase() + base.slice(1);
  return m ? `${nice} (${units[m[2]]})` : nice;
}

let idCounter = 0;

/**
 * A labelled number (or text/checkbox) input with its own error slot.
 * `path` is the dotted request path (e.g. "trajectory.amplitude_rad") used to map
 * the server's 422 `loc` back to this input.
 */
export function field(path, label, value, { type, step = "any", hint, testid, unit } = {}) {
  const id = `f-${path.replace(/[^a-z0-9]+/gi, "-")}-${++idCounter}`;
  const kind = type || (typeof value === "boolean" ? "checkbox" : typeof value === "number" || value === null ? "number" : "text");
  const input = el("input", { id, type: kind === "number" ? "text" : kind, "data-path": path, "data-testid": testid || `in-${path}` });
  if (unit) input.dataset.unit = unit;
  if (kind === "number") {
    input.inputMode = step === "1" ? "numeric" : "decimal";
    input.autocomplete = "off";
    if (isNum(value)) setInput(input, value);
  } else if (kind === "checkbox") {
    input.checked = Boolean(value);
  } else if (value !== undefined && value !== null) {
    input.value = String(value);
  }
  const wrap = el(
    "div",
    { class: "field" },
    el("label", { for: id, text: label }),
    input,
    hint ? el("small", { class: "hint", text: hint }) : null,
    el("div", { class: "field-error", "data-error-for": path, id: `${id}-err` }),
  );
  input.setAttribute("aria-describedby", `${id}-err`);
  return wrap;
}

// Inputs shown in clinical units (data-unit) hold SI values in the requests:
// "flexion": a knee angle typed as degrees of flexion; "deg": an angle difference in degrees.
const TO_SI = { flexion: (v) => -v / RAD2DEG, deg: (v) => v / RAD2DEG };
const FROM_SI = { flexion: (v) => flexionDeg(v), deg: (v) => v * RAD2DEG };

/** A number rounded to 5 significant digits (other values as they are), for a field's value. */
export function round5(v) {
  return typeof v === "number" && Number.isFinite(v) ? Number(v.toPrecision(5)) : v;
}

const NUMBER = /^[+-]?(\d+([.,]\d*)?|[.,]\d+)(e[+-]?\d+)?$/i;

/**
 * A number as people type it: "4,5" and "4.5" are 4.5 (a decimal comma or point, not
 * both, no digit grouping); "" is undefined; anything else is NaN (refused at its field,
 * never read as another number: a number input drops the comma and reads 45).
 */
export function parseNumber(text) {
  const t = String(text ?? "").trim().replace(/\s/g, "");
  if (t === "") return undefined;
  if (!NUMBER.test(t)) return NaN;
  return Number(t.replace(",", "."));
}

/** Whether an input holds a number (text inputs with a decimal keyboard: see `parseNumber`). */
export const isNumberInput = (input) => input.inputMode === "decimal" || input.inputMode === "numeric";

const BOUND_WORDS = { ge: "at least", gt: "above", le: "at most", lt: "below" };
const FLIPPED = { ge: "le", gt: "lt", le: "ge", lt: "gt" };

/**
 * A refused number's bounds (SI, from a 422 item's `ctx`) said in the input's own unit:
 * "must be at most 180°" for a flexion field, never a bound in radians. Null when the
 * input has no unit or the item no bounds.
 */
export function boundsInUnit(input, ctx) {
  const convert = FROM_SI[input?.dataset?.unit];
  if (!convert || !ctx) return null;
  const flips = convert(1) < convert(0); // flexion: a lower bound on the angle is an upper one on flexion
  const words = Object.entries(ctx)
    .filter(([kind, v]) => kind in BOUND_WORDS && Number.isFinite(v))
    .map(([kind, v]) => `${BOUND_WORDS[flips ? FLIPPED[kind] : kind]} ${Number(convert(v).toFixed(1))}°`);
  return words.length ? `must be ${words.join(" and ")}` : null;
}

/** Read an input created by `field`: number (SI), boolean, string, or undefined when empty. */
export function readInput(input) {
  if (input.type === "checkbox") return input.checked;
  if (isNumberInput(input)) {
    const v = parseNumber(input.value);
    if (v === undefined || Number.isNaN(v)) return v;
    const convert = TO_SI[input.dataset.unit];
    return convert ? convert(v) : v;
  }
  return input.value;
}

/** Show an SI value in an input (converted to its clinical unit, if it has one). */
export function setInput(input, value) {
  if (input.type === "checkbox") {
    input.checked = Boolean(value);
    return;
  }
  const convert = FROM_SI[input.dataset.unit];
  if (convert && isNum(value)) {
    input.value = String(Number(convert(value).toFixed(1)));
    return;
  }
  input.value = value === null || value === undefined ? "" : String(value);
}
