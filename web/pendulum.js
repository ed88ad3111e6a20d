// The pendulum-test page (#/pendulum, #/pendulum/ID): start a test, watch its phases,
// see each trial's swing with its indices, identify the shank's dynamics, overlay the
// fit, compare it with the current model and accept it.
//
// Self-contained: it builds its own content inside <section id="view-pendulum">, and
// uses only the public API (docs/api.md, "Pendulum tests").

import { ApiError, get, post } from "./api.js";
import { clearErrors, showErrors } from "./errors.js";
import { acceptable, acceptIdentification, fitSummary, parameterTable, waitForIdentification } from "./identification.js";
import { loadPlotly } from "./plots.js";
import { progressCard, showProgress } from "./passive-dynamics.js";
import { lastPatient, rememberPatient } from "./patient-choice.js";
import { $, $$, el, field, flexionDeg, fmt, fmtAngle, readInput } from "./util.js";
import { exerciseName } from "./vocabulary.js";

const PHASES = ["—", "lift", "hold", "release", "return", "done"];
const COLORS = ["#1f5fa8", "#c05a00", "#2e7d32", "#6a1b9a", "#ad1457", "#00838f"];

const EXPLANATION =
  "The Wartenberg pendulum test measures the passive dynamics of the knee and its spasticity. " +
  "The orthosis lifts the relaxed shank to the start angle near extension at a bounded speed, holds it, " +
  "then releases it (zero torque) and records the free swing at 1 kHz until it settles; then it returns the " +
  "leg to rest, and repeats for each trial. The relaxation index R2 (first flexion swing over the " +
  "start-to-rest amplitude) is about 1.6 or more in unimpaired legs and lower with spasticity. " +
  "The identification fits the model of the leg (J, τg, A, B, K, q_r, and a stretch reflex when the swing " +
  "needs one) to the swings; accepting it makes it the subject's model. The patient must be relaxed; " +
  "E-STOP and Stop work as in every session (a stop during a free swing damps the leg, then releases it).";

const NO_TEST = "No pendulum test of this patient yet: check the fields, then press Start test.";
const START_FLEXION_DEG = 10; // near extension; the swing starts here

// The test's numbers: request path, label, default (in the field's unit), options.
const TEST_FIELDS = [
  ["trials", "Trials", 3, { step: "1", hint: "3–5 drops are usual" }],
  ["start_angle_rad", "Start angle (° flexion)", (-START_FLEXION_DEG * Math.PI) / 180, { unit: "flexion", hint: "near extension (0° is a straight knee)" }],
  ["hold_s", "Hold before release (s)", 1],
  ["max_release_s", "Longest release (s)", 10],
];
const SAFETY_FIELDS = [
  ["safety.max_stall_s", "Longest computer stall ridden through (s)", null],
  ["safety.feedback_timeout_s", "Feedback timeout (s)", null],
  ["safety.tracking_error_limit_rad", "Tracking error limit (°)", null, { unit: "deg" }],
];

/** A field of this page: its test id is ``pd-<last part of the path>``. */
function testField([path, label, value, options = {}]) {
  return field(path, label, value, { ...options, testid: `pd-${path.split(".").pop()}` });
}

function selectField(id, label, select, hint) {
  return el("div", { class: "field" }, el("label", { for: id, text: label }), select, hint ? el("small", { class: "hint", text: hint }) : null);
}

export class PendulumView {
  constructor({ notify }) {
    this.notify = notify;
    this.built = false;
    this.sessionId = null;
    this.trials = [];
    this.identification = null;
    this.phaseShift = 11;
    this.timer = null;
    this.shownSubject = null; // the patient whose test (or absence of one) is shown
    this.progressOf = null; // the patient whose "Over time" card is drawn
    this.livePolls = 0;
  }

  build() {
    const root = $("#view-pendulum");
    const subject = el("select", { id: "pd-subject_id", "data-testid": "pd-subject", onchange: () => this.patientChanged() });
    const wearer = el("select", { id: "pd-wearer", "data-testid": "pd-wearer" }, el("option", { value: "relaxed", text: "relaxed" }), el("option", { value: "spastic", text: "spastic (stretch reflex)" }));
    const scale = el("select", { id: "pd-scale", "data-testid": "pd-scale" }, el("option", { value: "hold", text: "known torque of the hold" }), el("option", { value: "anthropometric", text: "anthropometric J" }));
    const reflex = el("select", { id: "pd-reflex", "data-testid": "pd-reflex" }, el("option", { value: "auto", text: "auto (when needed)" }), el("option", { value: "yes", text: "yes" }), el("option", { value: "no", text: "no" }));
    root.replaceChildren(
      el("h1", { id: "pendulum-h", "data-exercise": "pendulum", text: exerciseName("pendulum") }),
      el("p", { class: "hint", "data-testid": "pd-explanation", text: EXPLANATION }),
      el(
        "section",
        { class: "card" },
        el("h2", { text: "Test" }),
        el(
          "div",
          { class: "grid3" },
          selectField("pd-subject_id", "Patient", subject),
          ...TEST_FIELDS.map(testField),
          selectField("pd-wearer", "Simulated wearer", wearer, "simulated legs only"),
        ),
        el(
          "details",
          {},
          el("summary", { text: "Safety limits of the test" }),
          el("p", { class: "hint", text: "Range of motion and velocity during the test are the swing's (the protocol's); the other limits are the session defaults unless changed here." }),
          el("div", { class: "grid3" }, ...SAFETY_FIELDS.map(testField)),
        ),
        el("div", { class: "field-error", "data-error-for": "_general" }),
        el("div", { class: "actions" }, el("button", { type: "button", id: "pd-start", class: "btn-primary", "data-testid": "pd-start", text: "Start test", onclick: () => this.start() })),
        el("p", { id: "pd-status", class: "hint", "data-testid": "pd-status", "aria-live": "polite", text: NO_TEST }),
      ),
      el(
        "section",
        { class: "card" },
        el("h2", { text: "Swings" }),
        el("div", { id: "pd-plot", class: "plot", style: "height: 380px", "data-testid": "pd-plot" }),
        el("table", { id: "pd-indices", class: "table", "data-testid": "pd-indices" }),
      ),
      el(
        "section",
        { class: "card" },
        el("h2", { text: "Identified model" }),
        el("div", { class: "grid3" }, selectField("pd-scale", "Scale (J) from", scale), selectField("pd-reflex", "Fit a stretch reflex", reflex)),
        el(
          "div",
          { class: "actions" },
          el("button", { type: "button", id: "pd-identify", "data-testid": "pd-identify", text: "Identify", disabled: true, onclick: () => this.identify() }),
          el("button", { type: "button", id: "pd-accept", "data-testid": "pd-accept", text: "Accept as the subject's model", disabled: true, onclick: () => this.accept() }),
        ),
        el("p", { id: "pd-fit-status", class: "hint", "data-testid": "pd-fit-status", "aria-live": "polite" }),
        el("table", { id: "pd-params", class: "table", "data-testid": "pd-params" }),
      ),
      progressCard(),
    );
    this.built = true;
  }

  async show(id) {
    if (!this.built) this.build();
    try {
      const contract = await get("/api/contract");
      this.phaseShift = contract.protocol_phase?.shift ?? 11;
    } catch {
      /* keep the default */
    }
    const subjects = await get("/api/subjects?limit=1000");
    const list = Array.isArray(subjects) ? subjects : subjects.items || [];
    const sel = $("#pd-subject_id");
    // The patient on this page, else the one chosen last on any page (the Run form's).
    const keep = sel.value || lastPatient();
    sel.replaceChildren(...list.map((s) => el("option", { value: s.id, text: s.code })));
    if (keep && list.some((s) => String(s.id) === String(keep))) sel.value = String(keep);
    if (id) await this.load(Number(id));
    else if (this.sessionId === null || this.shownSubject !== sel.value) await this.showLatest();
  }

  /** The chosen patient changed: remembered for the other pages; their latest test shown. */
  async patientChanged() {
    rememberPatient($("#pd-subject_id").value);
    await this.showLatest();
  }

  /** The chosen patient's latest pendulum test, or none yet; their progress either way. */
  async showLatest() {
    const series = await this.refreshProgress();
    const latest = series?.length ? series[series.length - 1].session_id : null;
    if (latest) {
      history.replaceState(null, "", `#/pendulum/${latest}`);
      await this.load(latest);
      return;
    }
    clearTimeout(this.timer);
    this.sessionId = null;
    this.shownSubject = $("#pd-subject_id").value;
    this.trials = [];
    this.identification = null;
    $("#pd-status").textContent = NO_TEST;
    $("#pd-indices").replaceChildren();
    $("#pd-params").replaceChildren();
    $("#pd-fit-status").textContent = "";
    $("#pd-identify").disabled = true;
    $("#pd-accept").disabled = true;
    this.draw();
  }

  async refreshProgress() {
    const subject = $("#pd-subject_id").value;
    try {
      const series = await showProgress(Number(subject) || null);
      this.progressOf = subject;
      return series;
    } catch (err) {
      $("#pd-status").textContent = err.message;
      return null;
    }
  }

  async start() {
    const root = $("#view-pendulum");
    clearErrors(root);
    const body = { subject_id: Number($("#pd-subject_id").value), wearer: $("#pd-wearer").value };
    const safety = {};
    const notNumbers = [];
    for (const input of $$("input[data-path]", root)) {
      const path = input.dataset.path;
      const v = readInput(input);
      if (Number.isNaN(v)) notNumbers.push({ loc: path.split("."), msg: "is not a number" });
      else if (v !== undefined) (path.startsWith("safety.") ? safety : body)[path.split(".").pop()] = v;
    }
    if (notNumbers.length) {
      showErrors(root, notNumbers);
      $("#pd-status").textContent = "Not started: correct the fields marked in red.";
      return;
    }
    if (Object.keys(safety).length) body.safety = safety;
    try {
      const session = await post("/api/pendulum-tests", body);
      this.notify(`Pendulum test started (session ${session.id}).`);
      history.replaceState(null, "", `#/pendulum/${session.id}`);
      await this.load(session.id);
    } catch (err) {
      this.showError(err);
    }
  }

  showError(err) {
    if (err instanceof ApiError && err.fieldErrors.length) {
      showErrors($("#view-pendulum"), err.fieldErrors);
      $("#pd-status").textContent = "Not started: correct the fields marked in red.";
      return;
    }
    $("#pd-status").textContent = err.message;
  }

  async load(id) {
    this.sessionId = id;
    this.shownSubject = null; // until the session names its patient
    this.livePolls = 0;
    this.trials = [];
    this.identification = null;
    $("#pd-params").replaceChildren();
    $("#pd-fit-status").textContent = "";
    $("#pd-accept").disabled = true;
    clearTimeout(this.timer);
    await this.poll();
  }

  async poll() {
    const id = this.sessionId;
    const session = await get(`/api/sessions/${id}`);
    if (id !== this.sessionId) return;
    if (session.status === "starting" || session.status === "running") {
      const st = await get("/api/status");
      const phase = PHASES[(st.flags >> this.phaseShift) & 7] || "—";
      $("#pd-status").textContent = session.status === "starting" ? `Session ${id} starting…` : `Session ${id} running: ${phase}.`;
      $("#pd-identify").disabled = true;
      this.livePolls += 1;
      if (this.livePolls % 4 === 0) await this.drawSoFar(id); // the swings recorded so far, once a second
      this.timer = setTimeout(() => this.poll().catch((e) => this.showError(e)), 250);
      return;
    }
    $("#pd-status").textContent = `Session ${id} ${session.status}${session.reason ? ` — ${session.reason}` : ""}.`;
    if (session.subject_id) $("#pd-subject_id").value = String(session.subject_id);
    this.shownSubject = $("#pd-subject_id").value;
    // A test watched to its end adds a point; another patient's test needs their card.
    if (this.livePolls > 0 || this.progressOf !== this.shownSubject) await this.refreshProgress();
    const res = await get(`/api/pendulum-tests/${id}/trials`);
    this.trials = res.trials;
    this.draw();
    this.drawIndices();
    $("#pd-identify").disabled = false;
    const runs = await get(`/api/pendulum-tests/${id}/identifications`);
    if (runs.length) this.showIdentification(runs[runs.length - 1]);
  }

  /** The trials recorded so far of a running test (curves only: indices once it has ended). */
  async drawSoFar(id) {
    try {
      const res = await get(`/api/pendulum-tests/${id}/trials?points=200`);
      if (id !== this.sessionId) return;
      this.trials = res.trials;
      await this.draw();
    } catch {
      /* the next poll tries again; the record is complete once the test ends */
    }
  }

  async draw() {
    const node = $("#pd-plot");
    if (!(await loadPlotly())) {
      node.replaceChildren(el("p", { class: "hint", text: "The swings cannot be drawn: the plot library did not load. The indices below are complete." }));
      return;
    }
    if (!node.classList.contains("js-plotly-plot")) node.replaceChildren(); // no message left beside the plot
    const flexion = (qs) => qs.map((q) => flexionDeg(q));
    const data = [];
    this.trials.forEach((t, i) => {
      data.push({ x: t.t_s, y: flexion(t.q_rad), type: "scatter", mode: "lines", name: `trial ${t.trial} measured`, line: { color: COLORS[i % COLORS.length], width: 2 } });
    });
    const fit = this.identification?.status === "done" ? this.identification.result.fit : [];
    fit.forEach((c) => {
      const i = this.trials.findIndex((t) => t.trial === c.trial);
      data.push({ x: c.t_s, y: flexion(c.q_rad), type: "scatter", mode: "lines", name: `trial ${c.trial} model`, line: { color: COLORS[Math.max(i, 0) % COLORS.length], width: 1.5, dash: "dash" } });
    });
    const layout = { margin: { l: 55, r: 15, t: 10, b: 40 }, xaxis: { title: { text: "time from release (s)" } }, yaxis: { title: { text: "knee flexion (°)" } }, legend: { orientation: "h" } };
    window.Plotly.react(node, data, layout, { responsive: true, displaylogo: false });
    node.dataset.traces = String(data.length);
  }

  drawIndices() {
    const head = el("tr", {}, ...["trial", "R2", "R2 / 1.6", "reversals", "first period (s)", "settles in (s)", "comes to rest at"].map((h) => el("th", { text: h })));
    const rows = this.trials.map((t) => {
      const ix = t.indices;
      if (!ix) return el("tr", {}, el("td", { text: t.trial }), el("td", { colspan: 6, text: t.indices_error || "not available" }));
      return el("tr", {}, el("td", { text: t.trial }), el("td", { text: fmt(ix.r2, 2), "data-testid": `pd-r2-${t.trial}` }), el("td", { text: fmt(ix.r2_normalised, 2) }), el("td", { text: ix.oscillation_count }), el("td", { text: fmt(ix.first_period_s, 2) }), el("td", { text: fmt(ix.duration_s, 1) }), el("td", { text: fmtAngle(ix.plateau_angle_rad) }));
    });
    $("#pd-indices").replaceChildren(el("thead", {}, head), el("tbody", {}, ...rows));
  }

  async identify() {
    $("#pd-identify").disabled = true;
    $("#pd-accept").disabled = true;
    const reflex = { auto: null, yes: true, no: false }[$("#pd-reflex").value];
    try {
      const run = await post(`/api/pendulum-tests/${this.sessionId}/identifications`, { scale: $("#pd-scale").value, reflex });
      $("#pd-fit-status").textContent = "Identifying…";
      const id = this.sessionId;
      const done = await waitForIdentification(run.id, () => id === this.sessionId);
      if (done) this.showIdentification(done);
    } catch (err) {
      $("#pd-fit-status").textContent = err.message;
    } finally {
      $("#pd-identify").disabled = false;
    }
  }

  showIdentification(run) {
    this.identification = run;
    const status = $("#pd-fit-status");
    if (run.status !== "done") {
      status.textContent = `Identification ${run.status}: ${run.reason}`;
      $("#pd-params").replaceChildren();
      this.draw();
      return;
    }
    status.textContent = fitSummary(run);
    $("#pd-params").replaceChildren(...parameterTable(run, run.result.current, { testid: "pd-id" }));
    $("#pd-accept").disabled = !acceptable(run);
    this.draw();
  }

  async accept() {
    const run = this.identification;
    if (!run) return;
    $("#pd-accept").disabled = true;
    try {
      const { res, text } = await acceptIdentification(run.id);
      $("#pd-fit-status").textContent = text;
      this.notify(`Model of ${res.subject.code}: ${res.model.provenance}.`);
      this.identification = { ...run, accepted_model_id: res.model.id };
      await this.refreshProgress();
    } catch (err) {
      $("#pd-fit-status").textContent = err.message;
      $("#pd-accept").disabled = false;
    }
  }
}
