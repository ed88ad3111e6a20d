// The patient on the "Run a session" form: the choice (the one chosen last, else the one seen
// last), the summary line, the plant and limit overrides, creating and deleting a patient.

import { ApiError, del, get, patch, post } from "./api.js";
import { clearErrors, showErrors, showGeneral } from "./errors.js";
import { $, $$, el, field, fmtDate, readInput, round5 } from "./util.js";
import { endingWord, sideWords } from "./vocabulary.js";

// Paper symbols of the derived plant -> the subject override that replaces each.
const PLANT_FIELDS = [
  ["J", "inertia_override_kgm2", "J, inertia (kg·m²)"],
  ["tau_g", "gravity_torque_override_nm", "τg, gravity torque (N·m)"],
  ["A", "coulomb_nm", "A, Coulomb friction (N·m)"],
  ["B", "viscous_nm_s_rad", "B, viscous friction (N·m·s/rad)"],
  ["K", "stiffness_nm_rad", "K, stiffness (N·m/rad)"],
  ["q_r", "rest_angle_rad", "q_r, rest angle (rad)"],
];
const LIMIT_FIELDS = [
  ["rom_min_rad", "ROM min (rad)"],
  ["rom_max_rad", "ROM max (rad)"],
  ["velocity_limit_rad_s", "Velocity limit (rad/s)"],
  ["torque_limit_nm", "Torque limit (N·m)"],
];
const LAST_PATIENT_KEY = "orthosis_patient";

/** The patient chosen last, on any page (the Run form, the Patients list, the pendulum test), or null. */
export function lastPatient() {
  return Number(localStorage.getItem(LAST_PATIENT_KEY)) || null;
}

/** Remember ``id`` as the patient chosen last (every page that picks a patient starts there). */
export function rememberPatient(id) {
  localStorage.setItem(LAST_PATIENT_KEY, String(id));
}

export class PatientChoice {
  constructor({ run, notify }) {
    this.run = run; // the RunView: its preview, its protocols, its onSubjectsChanged
    this.notify = notify;
    this.subjects = [];
    this.deletingId = null; // the patient whose DELETE is in flight
    this.deleteId = null; // patient named in the open delete confirmation
  }

  async load(selectId) {
    const list = await get("/api/subjects?limit=1000");
    this.subjects = Array.isArray(list) ? list : list.items || [];
    const sel = $("#subject-select");
    const stored = lastPatient();
    // The patient chosen last (here, or with "Run" on the Patients page).
    const keep = selectId ?? stored ?? (sel.value ? Number(sel.value) : null);
    sel.replaceChildren(el("option", { value: "", text: this.subjects.length ? "— choose a patient —" : "— no patients yet: create one —" }));
    for (const s of this.subjects) sel.append(el("option", { value: s.id, text: s.code }));
    const known = (id) => id && this.subjects.some((s) => s.id === id);
    // Never start on an empty choice when patients exist: the one kept, else the one seen last.
    const pick = known(keep) ? keep : latestPatient(this.subjects);
    if (pick) sel.value = String(pick);
    await this.changed();
    this.run.onSubjectsChanged(this.subjects);
  }

  current() {
    const id = Number($("#subject-select").value);
    return this.subjects.find((s) => s.id === id) || null;
  }

  /** The chosen patient changed: summary, plant, protocols, delete control, preview. */
  async changed() {
    const s = this.current();
    if (s) rememberPatient(s.id);
    $("#patient-summary").textContent = s ? patientLine(s) : "";
    this.showPlant();
    $("#btn-delete-subject").disabled = !s;
    if (this.deleteId !== null && this.deleteId !== s?.id) this.cancelDelete();
    this.run.schedulePreview();
    await this.run.protocols.load(s);
  }

  showPlant() {
    const box = $("#plant-fields");
    box.replaceChildren();
    const s = this.current();
    $("#plant-details").hidden = !s;
    if (!s) return;
    const ov = s.plant_overrides || {};
    // One editable field per overridable value: `key` is its name in plant_overrides.
    const add = (path, key, label, value, testid) => {
      const f = field(path, label, round5(value), { testid });
      const input = f.querySelector("input");
      input.dataset.ppath = key;
      input.dataset.orig = input.value;
      if (key in ov) f.classList.add("overridden");
      f.querySelector(".field-error").setAttribute("data-perror-for", key);
      box.append(f);
    };
    for (const [sym, key, label] of PLANT_FIELDS) add(`plant.${key}`, key, label, s.plant?.[sym], `plant-${sym}`);
    for (const [key, label] of LIMIT_FIELDS) add(`limits.${key}`, key, label, s.limits?.[key], `plant-${key}`);
  }

  async savePlant(reset = false) {
    const s = this.current();
    if (!s) return;
    const box = $("#plant-details");
    clearErrors(box, "data-perror-for");
    let overrides = {};
    if (!reset) {
      overrides = { ...(s.plant_overrides || {}) };
      for (const input of $$("input[data-ppath]", box)) {
        if (input.value !== input.dataset.orig) {
          const v = readInput(input);
          if (v === undefined) delete overrides[input.dataset.ppath];
          else overrides[input.dataset.ppath] = v;
        }
      }
    }
    try {
      await patch(`/api/subjects/${s.id}`, { plant_overrides: overrides });
      await this.load(s.id);
      this.notify(reset ? `Overrides of ${s.code} cleared.` : `Overrides of ${s.code} saved.`);
    } catch (err) {
      showSubjectErrors(box, err, "data-perror-for", "data-ppath");
    }
  }

  async createSubject() {
    const box = $("#new-subject");
    clearErrors(box, "data-serror-for");
    const body = {};
    for (const input of $$("[data-spath]", box)) {
      const v = input.tagName === "SELECT" ? input.value : readInput(input);
      if (v !== undefined && v !== "") body[input.dataset.spath] = v;
    }
    try {
      const s = await post("/api/subjects", body);
      box.hidden = true;
      showGeneral($("#fs-subject"), "", "data-derror-for");
      await this.load(s.id);
      this.notify(`Patient ${s.code} created.`);
    } catch (err) {
      showSubjectErrors(box, err, "data-serror-for", "data-spath");
    }
  }

  /** Ask in the page (Cancel has the focus) before deleting the chosen patient. */
  askDelete() {
    const s = this.current();
    showGeneral($("#fs-subject"), "", "data-derror-for");
    if (!s) return;
    this.deleteId = s.id;
    $("#delete-subject-question").textContent = deleteQuestion(s);
    $("#delete-subject").hidden = false;
    $("#btn-cancel-delete-subject").focus();
  }

  cancelDelete() {
    this.deleteId = null;
    $("#delete-subject").hidden = true;
  }

  /** DELETE /api/subjects/{id}, never with cascade: a patient with recorded sessions answers 409 and stays. */
  async deleteSubject() {
    const s = this.subjects.find((x) => x.id === this.deleteId);
    this.cancelDelete();
    if (!s) return;
    const box = $("#fs-subject");
    const btn = $("#btn-delete-subject");
    btn.disabled = true;
    this.deletingId = s.id;
    this.run.cancelPreview();
    try {
      await del(`/api/subjects/${s.id}`);
      this.notify(`Patient ${s.code} deleted.`);
      try {
        await this.load();
      } catch (err) {
        showGeneral(box, `${s.code} was deleted, but the patient list could not be reloaded: ${err.message}`, "data-derror-for");
      }
    } catch (err) {
      showGeneral(box, deleteRefusal(s, err), "data-derror-for");
      if (err instanceof ApiError && err.status === 404) await this.load().catch(() => {});
    } finally {
      this.deletingId = null;
      btn.disabled = !this.current();
    }
  }


  bind() {
    $("#subject-select").addEventListener("change", () => {
      showGeneral($("#fs-subject"), "", "data-derror-for");
      this.changed();
    });
    $("#btn-new-subject").addEventListener("click", () => {
      $("#new-subject").hidden = false;
      $("#ns-code").focus();
    });
    $("#btn-cancel-subject").addEventListener("click", () => ($("#new-subject").hidden = true));
    $("#btn-create-subject").addEventListener("click", () => this.createSubject());
    $("#btn-delete-subject").addEventListener("click", () => this.askDelete());
    $("#btn-confirm-delete-subject").addEventListener("click", () => this.deleteSubject());
    $("#btn-cancel-delete-subject").addEventListener("click", () => this.cancelDelete());
    $("#btn-save-plant").addEventListener("click", () => this.savePlant(false));
    $("#btn-reset-plant").addEventListener("click", () => this.savePlant(true));
  }
}

function showSubjectErrors(root, err, attr, pathAttr) {
  if (err instanceof ApiError && err.fieldErrors.length) {
    // loc like ["body", "plant_overrides", "stiffness_nm_rad"]: the last element names the field.
    const errors = err.fieldErrors.map((d) => ({ field: String(locLast(d.loc)), msg: d.msg }));
    showErrors(root, errors, { attr, pathAttr });
  } else {
    showGeneral(root, err.message, attr);
  }
}

/** Why a patient was not deleted, in words. */
/** The question before a patient is deleted (the Run page's and the Patients page's). */
export function deleteQuestion(s) {
  return `Delete patient ${s.code}? This cannot be undone. A patient with recorded sessions is not deleted: the records are kept.`;
}

export function deleteRefusal(s, err) {
  if (err instanceof ApiError && err.status === 409) {
    const n = /has (\d+) recorded session/.exec(err.message)?.[1];
    const count = n ? ` (${n} recorded session${n === "1" ? "" : "s"})` : "";
    return `${s.code} was not deleted${count}: a patient with recorded sessions cannot be deleted, so that the ` +
      "clinical records are kept.";
  }
  if (err instanceof ApiError && err.status === 404) return `${s.code} no longer exists (deleted elsewhere).`;
  return `${s.code} was not deleted: ${err.message}`;
}

/** "left side · ACL repair · last session 2026-12-16 10:05 (#7, Completed)" */
export function patientLine(s) {
  const parts = [];
  if (s.affected_side) parts.push(sideWords(s.affected_side));
  if (s.diagnosis) parts.push(s.diagnosis);
  parts.push(s.last_session ? `last session ${fmtDate(s.last_session.started_at).slice(0, 16)} (#${s.last_session.id}, ${endingWord(s.last_session.status, { short: true })})` : "no session yet");
  return parts.join(" · ");
}

function latestPatient(subjects) {
  let best = null;
  for (const s of subjects) {
    const at = s.last_session?.started_at || s.created_at || "";
    if (!best || at > best.at) best = { id: s.id, at };
  }
  return best?.id ?? null;
}


function locLast(loc) {
  return Array.isArray(loc) ? loc[loc.length - 1] : loc;
}
