// The pendulum-test page (#/pendulum, #/pendulum/ID): start a test, watch its phases,
// see each trial's swing with its indices, identify the shank's dynamics, overlay the
// fit, compare it with the current model and accept it.
//
// Self-contained: it builds its own content inside <section id="view-pendulum">, and
// uses only the public API (docs/api.md, "Pendulum tests").

import { ApiError, get, post } from "./api.js";
import { acceptable, acceptIdentification, fitSummary, parameterTable, waitForIdentification } from "./identification.js";
import { loadPlotly } from "./plots.js";
import { progressCard, showProgress } from "./passive-dynamics.js";
import { $, el, fmt, parseNumber } from "./util.js";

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

function field(id, label, input, hint) {
  return el("div", { class: "field" }, el("label", { for: id, text: label }), input, hint ? el("div", { class: "hint", text: hint }) : null, el("div", { class: "field-error", dataset: { perrFor: id.replace("pd-", "") } }));
}

function numberInput(id, value, step = "any") {
  return el("input", { id, type: "text", inputmode: step === "1" ? "numeric" : "decimal", autocomplete: "off", value, "data-testid": id });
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
  }

  build() {
    const root = $("#view-pendulum");
    const subject = el("select", { id: "pd-subject_id", "data-testid": "pd-subject", onchange: () => this.refreshProgress() });
    const wearer = el("select", { id: "pd-wearer", "data-testid": "pd-wearer" }, el("option", { value: "relaxed", text: "relaxed" }), el("option", { value: "spastic", text: "spastic (stretch reflex)" }));
    const scale = el("select", { id: "pd-scale", "data-testid": "pd-scale" }, el("option", { value: "hold", text: "known torque of the hold" }), el("option", { value: "anthropometric", text: "anthropometric J" }));
    const reflex = el("select", { id: "pd-reflex", "data-testid": "pd-reflex" }, el("option", { value: "auto", text: "auto (when needed)" }), el("option", { value: "yes", text: "yes" }), el("option", { value: "no", text: "no" }));
    root.replaceChildren(
      el("h1", { id: "pendulum-h", text: "Pendulum test" }),
      el("p", { class: "hint", "data-testid": "pd-explanation", text: EXPLANATION }),
      el(
        "section",
        { class: "card" },
        el("h2", { text: "Test" }),
        el(
          "div",
          { class: "grid3" },
          field("pd-subject_id", "Subject", subject),
          field("pd-trials", "Trials", numberInput("pd-trials", 3, 1), "3–5 drops are usual"),
          field("pd-start_angle_rad", "Start angle (rad)", numberInput("pd-start_angle_rad", -0.15), "near extension (0)"),
          field("pd-hold_s", "Hold before release (s)", numberInput("pd-hold_s", 1)),
          field("pd-max_release_s", "Longest release (s)", numberInput("pd-max_release_s", 10)),
          field("pd-wearer", "Simulated wearer", wearer, "simulated legs only"),
        ),
        el(
          "details",
          {},
          el("summary", { text: "Safety limits of the test" }),
          el("p", { class: "hint", text: "Range of motion and velocity during the test are the swing's (the protocol's); the other limits are the session defaults unless changed here." }),
          el(
            "div",
            { class: "grid3" },
            field("pd-max_stall_s", "Longest computer stall ridden through (s)", numberInput("pd-max_stall_s", "")),
            field("pd-feedback_timeout_s", "Feedback timeout (s)", numberInput("pd-feedback_timeout_s", "")),
            field("pd-tracking_error_limit_rad", "Tracking error limit (rad)", numberInput("pd-tracking_error_limit_rad", "")),
          ),
        ),
        el("div", { class: "actions" }, el("button", { type: "button", id: "pd-start", class: "btn-primary", "data-testid": "pd-start", text: "Start test", onclick: () => this.start() })),
        el("p", { id: "pd-status", class: "hint", "data-testid": "pd-status", "aria-live": "polite", text: "No test loaded." }),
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
        el("div", { class: "grid3" }, field("pd-scale", "Scale (J) from", scale), field("pd-reflex", "Fit a stretch reflex", reflex)),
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
    const subjects = await get("/api/subjects");
    const sel = $("#pd-subject_id");
    const keep = sel.value;
    sel.replaceChildren(...subjects.map((s) => el("option", { value: s.id, text: s.code })));
    if (keep) sel.value = keep;
    if (id) await this.load(Number(id));
    else await this.refreshProgress();
  }

  async refreshProgress() {
    try {
      await showProgress(Number($("#pd-subject_id").value) || null);
    } catch (err) {
      $("#pd-status").textContent = err.message;
    }
  }

  clearErrors() {
    for (const node of document.querySelectorAll("#view-pendulum [data-perr-for]")) node.textContent = "";
  }

  async start() {
    this.clearErrors();
    const body = { subject_id: Number($("#pd-subject_id").value), wearer: $("#pd-wearer").value };
    const safety = {};
    const notNumbers = [];
    const read = (names, into) => {
      for (const name of names) {
        const v = parseNumber($(`#pd-${name}`).value);
        if (Number.isNaN(v)) notNumbers.push(name);
        else if (v !== undefined) into[name] = v;
      }
    };
    read(["trials", "start_angle_rad", "hold_s", "max_release_s"], body);
    read(["max_stall_s", "feedback_timeout_s", "tracking_error_limit_rad"], safety);
    if (notNumbers.length) {
      for (const name of notNumbers) document.querySelector(`#view-pendulum [data-perr-for="${name}"]`).textContent = "is not a number";
      $("#pd-status").textContent = "Not started: a field is not a number.";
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
      for (const item of err.fieldErrors) {
        const name = item.loc[item.loc.length - 1];
        const box = document.querySelector(`#view-pendulum [data-perr-for="${name}"]`);
        if (box) box.textContent = item.msg;
      }
    }
    $("#pd-status").textContent = err.message;
  }

  async load(id) {
    this.sessionId = id;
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
    if (session.status === "running") {
      const st = await get("/api/status");
      const phase = PHASES[(st.flags >> this.phaseShift) & 7] || "—";
      $("#pd-status").textContent = `Session ${id} running: ${phase}.`;
      $("#pd-identify").disabled = true;
      this.timer = setTimeout(() => this.poll().catch((e) => this.showError(e)), 250);
      return;
    }
    $("#pd-status").textContent = `Session ${id} ${session.status}${session.reason ? ` — ${session.reason}` : ""}.`;
    if (session.subject_id) $("#pd-subject_id").value = String(session.subject_id);
    await this.refreshProgress();
    const res = await get(`/api/pendulum-tests/${id}/trials`);
    this.trials = res.trials;
    this.draw();
    this.drawIndices();
    $("#pd-identify").disabled = false;
    const runs = await get(`/api/pendulum-tests/${id}/identifications`);
    if (runs.length) this.showIdentification(runs[runs.length - 1]);
  }

  async draw() {
    const node = $("#pd-plot");
    if (!(await loadPlotly())) {
      node.textContent = "Plot library not available.";
      return;
    }
    const data = [];
    this.trials.forEach((t, i) => {
      data.push({ x: t.t_s, y: t.q_rad, type: "scatter", mode: "lines", name: `trial ${t.trial} measured`, line: { color: COLORS[i % COLORS.length], width: 2 } });
    });
    const fit = this.identification?.status === "done" ? this.identification.result.fit : [];
    fit.forEach((c) => {
      const i = this.trials.findIndex((t) => t.trial === c.trial);
      data.push({ x: c.t_s, y: c.q_rad, type: "scatter", mode: "lines", name: `trial ${c.trial} model`, line: { color: COLORS[Math.max(i, 0) % COLORS.length], width: 1.5, dash: "dash" } });
    });
    const layout = { margin: { l: 55, r: 15, t: 10, b: 40 }, xaxis: { title: { text: "time from release (s)" } }, yaxis: { title: { text: "knee angle (rad)" } }, legend: { orientation: "h" } };
    window.Plotly.react(node, data, layout, { responsive: true, displaylogo: false });
    node.dataset.traces = String(data.length);
  }

  drawIndices() {
    const head = el("tr", {}, ...["trial", "R2", "R2 / 1.6", "reversals", "first period (s)", "settles in (s)", "rest angle (rad)"].map((h) => el("th", { text: h })));
    const rows = this.trials.map((t) => {
      const ix = t.indices;
      if (!ix) return el("tr", {}, el("td", { text: t.trial }), el("td", { colspan: 6, text: t.indices_error || "not available" }));
      return el("tr", {}, el("td", { text: t.trial }), el("td", { text: fmt(ix.r2, 2), "data-testid": `pd-r2-${t.trial}` }), el("td", { text: fmt(ix.r2_normalised, 2) }), el("td", { text: ix.oscillation_count }), el("td", { text: fmt(ix.first_period_s, 2) }), el("td", { text: fmt(ix.duration_s, 1) }), el("td", { text: fmt(ix.plateau_angle_rad, 3) }));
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
