// Protocols on the Run form: pick a saved exercise (the patient's or a shared one), save
// the form as one, and "Use last session's settings". Each only fills the form: nothing moves
// the leg before the therapist has seen what will run and pressed Start.
//
// A session started from a protocol whose settings were not changed in the form is started
// with POST /api/protocols/{id}/start, so that it records the protocol; a changed one is an
// ordinary start. Editing a protocol never changes a recorded session (each keeps its copy).

import { ApiError, get, post } from "./api.js";
import { showGeneral } from "./errors.js";
import { $, el } from "./util.js";

export class ProtocolPicker {
  constructor({ run, notify }) {
    this.run = run; // the RunView (its form)
    this.notify = notify;
    this.items = [];
    this.loaded = null; // {id, name, snapshot}: the protocol the form was filled from
    this.patient = null;
  }

  bind() {
    $("#protocol-select").addEventListener("change", () => this.choose($("#protocol-select").value));
    $("#btn-save-protocol").addEventListener("click", () => {
      $("#save-protocol").hidden = false;
      $("#protocol-name").focus();
    });
    $("#btn-cancel-save-protocol").addEventListener("click", () => ($("#save-protocol").hidden = true));
    $("#btn-confirm-save-protocol").addEventListener("click", () => this.save());
    $("#btn-repeat").addEventListener("click", () => this.repeat());
  }

  /** The protocols of `patient` (and the shared ones); the repeat button. */
  async load(patient) {
    this.patient = patient;
    $("#btn-repeat").disabled = !patient?.last_session;
    $("#btn-repeat").title = patient?.last_session ? `Fill the form with session #${patient.last_session.id}'s settings` : "No session yet";
    const list = patient ? await get(`/api/protocols?subject_id=${patient.id}`) : await get("/api/protocols");
    this.items = Array.isArray(list) ? list : [];
    const sel = $("#protocol-select");
    const keep = this.loaded?.id;
    sel.replaceChildren(el("option", { value: "", text: "— none —" }));
    for (const p of this.items) {
      sel.append(el("option", { value: p.id, text: `${p.name}${p.subject_id === null ? " (shared)" : ""}` }));
    }
    if (keep && this.items.some((p) => p.id === keep)) sel.value = String(keep);
    else this.loaded = null;
  }

  /** Fill the form from a protocol. */
  choose(id) {
    const p = this.items.find((x) => String(x.id) === String(id));
    if (!p) {
      this.loaded = null;
      return;
    }
    this.run.fill(p.settings || {});
    this.loaded = { id: p.id, name: p.name, snapshot: JSON.stringify(this.run.settings()) };
    this.notify(`Protocol "${p.name}" loaded: check the exercise, then Start.`);
  }

  /** The protocol the form still shows unchanged, else null. */
  unchanged(settings) {
    if (!this.loaded) return null;
    return JSON.stringify(settings) === this.loaded.snapshot ? this.loaded : null;
  }

  async save() {
    const box = $("#save-protocol");
    showGeneral(box, "", "data-perror-for");
    const name = $("#protocol-name").value.trim();
    if (!name) {
      showGeneral(box, "Give the protocol a name.", "data-perror-for");
      return;
    }
    const shared = $("#protocol-shared").checked;
    if (!shared && !this.patient) {
      showGeneral(box, "Choose a patient first, or save it for every patient.", "data-perror-for");
      return;
    }
    const settings = this.run.settings();
    try {
      const p = await post("/api/protocols", { name, subject_id: shared ? null : this.patient.id, settings });
      box.hidden = true;
      $("#protocol-name").value = "";
      this.loaded = { id: p.id, name: p.name, snapshot: JSON.stringify(settings) };
      await this.load(this.patient);
      $("#protocol-select").value = String(p.id);
      this.notify(`Protocol "${p.name}" saved${shared ? " for every patient" : ` for ${this.patient.code}`}.`);
    } catch (err) {
      const detail = err instanceof ApiError && err.fieldErrors.length
        ? err.fieldErrors.map((d) => `${(d.loc || []).slice(1).join(".")}: ${d.msg}`).join("; ")
        : err.message;
      showGeneral(box, `Not saved: ${detail}`, "data-perror-for");
    }
  }

  /** Fill the form with the patient's last session's settings (Start starts them). */
  async repeat() {
    const last = this.patient?.last_session;
    if (!last) return null;
    const session = await get(`/api/sessions/${last.id}`);
    const request = session.config?.request;
    if (!request) {
      this.notify(`Session #${last.id} was recorded without its request: fill the form by hand.`, { kind: "warn" });
      return null;
    }
    this.run.fill(request);
    // A session that came from a protocol: unchanged, the next one is recorded as that protocol's too.
    const from = this.items.find((p) => p.id === session.config?.protocol?.id);
    this.loaded = from ? { id: from.id, name: from.name, snapshot: JSON.stringify(this.run.settings()) } : null;
    $("#protocol-select").value = from ? String(from.id) : "";
    this.notify(`Session #${last.id}'s settings loaded: check the exercise, then Start.`);
    return request;
  }
}
