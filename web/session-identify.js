// The "leg's dynamics" card of a session's record page (#/session/ID): identify the
// subject's leg from a finished tracking session (POST /api/sessions/{id}/identifications),
// show running / done / refused, the identified values next to the subject's current
// model, and accept them. Pendulum tests are identified on their own page.

import { get, post } from "./api.js";
import { acceptable, acceptIdentification, fitSummary, parameterTable, waitForIdentification } from "./identification.js";
import { $ } from "./util.js";

export class SessionIdentification {
  constructor({ notify }) {
    this.notify = notify;
    this.session = null;
    this.run = null;
  }

  bind() {
    $("#sid-start").addEventListener("click", () => this.identify());
    $("#sid-accept").addEventListener("click", () => this.accept());
  }

  /** Show the card for `session` (hidden for a pendulum test) with its latest identification. */
  async show(session) {
    this.session = session;
    this.run = null;
    const card = $("#session-identify");
    card.hidden = session.config?.kind === "pendulum";
    $("#sid-params").replaceChildren();
    $("#sid-accept").disabled = true;
    const running = session.status === "running";
    $("#sid-start").disabled = running;
    $("#sid-status").textContent = running ? "Available when the session has ended." : "";
    delete $("#sid-status").dataset.state;
    if (card.hidden || running) return;
    const runs = await get(`/api/sessions/${session.id}/identifications`);
    if (this.session !== session || !runs.length) return;
    const last = runs[runs.length - 1];
    if (last.status === "running") await this.follow(last);
    else await this.render(last);
  }

  async identify() {
    const session = this.session;
    $("#sid-start").disabled = true;
    $("#sid-accept").disabled = true;
    $("#sid-params").replaceChildren();
    try {
      await this.follow(await post(`/api/sessions/${session.id}/identifications`, {}));
    } catch (err) {
      $("#sid-status").textContent = `Not identified: ${err.message}`;
    } finally {
      if (this.session === session) $("#sid-start").disabled = false;
    }
  }

  async follow(run) {
    const session = this.session;
    $("#sid-status").textContent = "Identifying… (running in the background)";
    $("#sid-status").dataset.state = "running";
    const done = await waitForIdentification(run.id, () => this.session === session);
    if (done) await this.render(done);
  }

  /** The subject's current model as paper symbols, and its version (null without a subject). */
  async currentModel() {
    if (!this.session.subject_id) return null;
    const versions = await get(`/api/subjects/${this.session.subject_id}/models`);
    return versions.find((v) => v.current) || null;
  }

  async render(run) {
    const session = this.session;
    const model = run.status === "done" ? await this.currentModel() : null;
    if (this.session !== session) return;
    this.run = run;
    const status = $("#sid-status");
    status.dataset.state = run.status;
    if (run.status !== "done") {
      status.textContent = `Identification ${run.status}: ${run.reason}`;
      $("#sid-params").replaceChildren();
      $("#sid-accept").disabled = true;
      return;
    }
    status.textContent = fitSummary(run);
    const label = model ? `current model (v${model.version})` : "current model";
    $("#sid-params").replaceChildren(...parameterTable(run, model?.plant ?? null, { testid: "sid-id", currentLabel: label }));
    $("#sid-accept").disabled = !acceptable(run);
  }

  async accept() {
    const run = this.run;
    if (!run) return;
    $("#sid-accept").disabled = true;
    try {
      const { res, text } = await acceptIdentification(run.id);
      this.notify(`Model of ${res.subject.code}: ${res.model.provenance}.`);
      await this.render({ ...run, accepted_model_id: res.model.id });
      $("#sid-status").textContent = text;
    } catch (err) {
      $("#sid-status").textContent = `Not accepted: ${err.message}`;
      $("#sid-accept").disabled = !acceptable(run);
    }
  }
}
