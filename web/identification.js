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
  return `Fit: VAF ${fmt(id.vaf_percent, 3)} %, scale from the ${id.scale_source}${reflex}${accepted}.`;
}

/**
 * The table's head and body: each identified value, its standard error, the model it is
 * compared with (`current`: paper symbols, or null) and the unit.
 */
export function parameterTable(run, current, { testid, currentLabel = "current" }) {
  const id = run.result.identification;
  const head = el("tr", {}, ...["", "identified", "std err", currentLabel, "unit"].map((h) => el("th", { text: h })));
  const rows = SYMBOLS.filter(([s]) => s in id.params).map(([s, unit]) =>
    el(
      "tr",
      {},
      el("th", { text: s }),
      el("td", { text: fmt(id.params[s], 4), "data-testid": `${testid}-${s}` }),
      el("td", { text: id.std_errors[s] === null ? "fixed" : Number(id.std_errors[s]).toPrecision(2) }),
      el("td", { text: current && s in current ? fmt(current[s], 4) : "—", "data-testid": `${testid}-current-${s}` }),
      el("td", { text: unit }),
    ),
  );
  return [el("thead", {}, head), el("tbody", {}, ...rows)];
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
