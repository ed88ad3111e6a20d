// What the pendulum page and a session's record page share about an identification
// of the leg (docs/api.md, "Pendulum tests" and "Identification from a tracking
// session"): waiting for it, its parameters next to a model, accepting it.

import { get, post } from "./api.js";
import { el, fmt } from "./util.js";

/** The parameters of eq. 1 (and the stretch reflex) in the order shown, with their units. */
export const SYMBOLS = [
  ["J", "kg m²"],
  ["tau_g", "N m"],
  ["A", "N m"],
  ["B", "N m s/rad"],
  ["K", "N m/rad"],
  ["q_r", "rad"],
  ["reflex_gain", "N m s/rad"],
  ["reflex_threshold", "rad/s"],
];

/** Poll an identification until it is no longer running; `stillWanted()` false stops early (null). */
export async function waitForIdentification(runId, stillWanted = () => true) {
  for (;;) {
    const run = await get(`/api/identifications/${runId}`);
    if (run.status !== "running") return run;
    await new Promise((r) => setTimeout(r, 300));
    if (!stillWanted()) return null;
  }
}

/** "Fit: VAF 99.998 %, scale from the tracking session — accepted." of a done identification. */
export function fitSummary(run) {
  const id = run.result.identification;
  const reflex = run.result.reflex_fitted ? ", with a stretch reflex" : "";
  const accepted = run.accepted_model_id !== null ? " — accepted" : "";
  const leftOut = (run.result.left_out || []).map((r) => ` Left out: ${r}.`).join("");
  const delay = id.delay_estimated ? ` The torque acted ${id.actuator_delay_ticks} ms after it was written (estimated).` : "";
  return `Fit: VAF ${fmt(id.vaf_percent, 3)} %, scale from the ${id.scale_source}${reflex}${accepted}.${leftOut}${delay}`;
}

/** "± 0.12" of a standard error (the 95 % interval's half-width), "fixed" for a value held. */
function interval(stdError) {
  if (stdError === null || stdError === undefined) return "fixed";
  const half = 1.96 * Number(stdError);
  return Number.isFinite(half) ? `± ${half.toPrecision(2)}` : "not determined";
}

/**
 * The table's caption, head and body: each identified value, its 95 % interval, the model
 * it is compared with (`current`: paper symbols, or null) and the unit. A value the
 * recording does not pin down is marked, and the caption says why (the server's flags).
 */
export function parameterTable(run, current, { testid, currentLabel = "current" }) {
  const id = run.result.identification;
  const flags = id.flags || [];
  const caption = flags.length
    ? el("caption", { class: "warning", "data-testid": `${testid}-flags`, text: `Not pinned down by this recording: ${flags.join("; ")}.` })
    : null;
  const flagged = (s) => flags.some((f) => f.startsWith(`${s} `));
  const head = el("tr", {}, ...["", "identified", "± (95 %)", currentLabel, "unit"].map((h) => el("th", { text: h })));
  const rows = SYMBOLS.filter(([s]) => s in id.params).map(([s, unit]) =>
    el(
      "tr",
      { class: flagged(s) ? "uncertain" : null },
      el("th", { text: flagged(s) ? `${s} ⚠` : s }),
      el("td", { text: fmt(id.params[s], 4), "data-testid": `${testid}-${s}` }),
      el("td", { text: interval(id.std_errors[s]), "data-testid": `${testid}-interval-${s}` }),
      el("td", { text: current && s in current ? fmt(current[s], 4) : "—", "data-testid": `${testid}-current-${s}` }),
      el("td", { text: unit }),
    ),
  );
  return [caption, el("thead", {}, head), el("tbody", {}, ...rows)].filter(Boolean);
}

/** Whether Accept applies: done, not accepted yet, every value within what a subject may have. */
export function acceptable(run) {
  return run?.status === "done" && run.accepted_model_id === null && (run.result.out_of_range || []).length === 0;
}

/** Accept it: the server's answer `{model, subject}` and the sentence that reports it. */
export async function acceptIdentification(runId) {
  const res = await post(`/api/identifications/${runId}/accept`);
  return { res, text: `Accepted: the model of ${res.subject.code} is now version ${res.model.version}, ${res.model.provenance}.` };
}
