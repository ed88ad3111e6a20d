// The "Run a session" form: the patient, the exercise (with its preview), the assistance,
// and under "Advanced" the law, gains, limits and device. The form speaks degrees of knee
// flexion and seconds; the requests carry SI values (util.js converts).

import { ApiError, del, get, patch, post, query } from "./api.js";
import { clearErrors, showErrors, showGeneral } from "./errors.js";
import { drawPreview } from "./plots.js";
import { ProtocolPicker } from "./protocols.js";
import { $, $$, debounce, el, field, fmt, fmtDate, labelFor, readInput, setInput } from "./util.js";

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

const GAIN_NAMES = ["kp", "ki", "kd"];
export const LIMIT_NAMES = [
  "kp_min", "kp_max", "ki_min", "ki_max", "kd_min", "kd_max",
  "kp_rate_max_per_s", "ki_rate_max_per_s", "kd_rate_max_per_s",
];
const PROXY_LAWS = new Set(["psmc", "apsmc"]);
const ADAPTIVE_LAWS = new Set(["apid", "apsmc"]);

/** The exercise parameters in the therapist's words: label and the unit the field shows. */
export const EXERCISE_FIELDS = {
  centre_rad: ["Middle of the swing (° flexion)", "flexion"],
  amplitude_rad: ["Swing ± (°)", "deg"],
  period_s: ["One repetition (s)"],
  duration_s: ["Exercise time (s)"],
  switch_time_s: ["Step at (s)"],
  final_rad: ["Step to (° flexion)", "flexion"],
  angle_rad: ["Position held (° flexion)", "flexion"],
  start_rad: ["From (° flexion)", "flexion"],
  end_rad: ["To (° flexion)", "flexion"],
  move_time_s: ["Move time (s)"],
  start_time_s: ["Start after (s)"],
};

export const EXERCISE_NAMES = { sine: "Knee swing", hold: "Hold a position", min_jerk: "Smooth move", safety_step: "Safety step test" };

const FALLBACK_TRAJECTORIES = {
  sine: { centre_rad: -0.8, amplitude_rad: 0.6, period_s: 1.0, duration_s: 10.0 },
  safety_step: { centre_rad: -0.8, amplitude_rad: 0.6, period_s: 1.0, switch_time_s: 2.5, final_rad: -0.2, duration_s: 5.0 },
  hold: { angle_rad: -0.8, duration_s: 10.0 },
  min_jerk: { start_rad: -1.2, end_rad: -0.4, move_time_s: 2.0, start_time_s: 0.0, duration_s: 4.0 },
};
const LAST_PATIENT_KEY = "orthosis_patient";

export class RunView {
  constructor({ notify }) {
    this.notify = notify;
    this.form = $("#run-form");
    this.presets = null;
    this.subjects = [];
    this.trajValues = {}; // values typed per exercise kind, kept when switching kinds
    this.previewSeq = 0;
    this.deleteId = null; // patient named in the open delete confirmation
    this.onSubjectsChanged = () => {};
    this.protocols = new ProtocolPicker({ run: this, notify });
  }

  async init() {
    this.presets = await get("/api/presets");
    this.buildControllerFields();
    this.buildSafetyFields();
    this.buildBackends();
    this.applyControllerPreset();
    this.buildTrajectoryFields();
    this.bindForm();
    this.protocols.bind();
    await this.loadSubjects();
    this.ready = true;
  }

  /** Shown (route): the patients may have changed on another page, or one was picked there. */
  async show() {
    if (this.ready) await this.loadSubjects();
  }

  // ------------------------------------------------------------------ patients
  async loadSubjects(selectId) {
    const list = await get("/api/subjects?limit=1000");
    this.subjects = Array.isArray(list) ? list : list.items || [];
    const sel = $("#subject-select");
    const stored = Number(localStorage.getItem(LAST_PATIENT_KEY)) || null;
    // The patient chosen last (here, or with "Run" on the Patients page).
    const keep = selectId ?? stored ?? (sel.value ? Number(sel.value) : null);
    sel.replaceChildren(el("option", { value: "", text: this.subjects.length ? "— choose a patient —" : "— no patients yet: create one —" }));
    for (const s of this.subjects) sel.append(el("option", { value: s.id, text: s.code }));
    const known = (id) => id && this.subjects.some((s) => s.id === id);
    // Never start on an empty choice when patients exist: the one kept, else the one seen last.
    const pick = known(keep) ? keep : latestPatient(this.subjects);
    if (pick) sel.value = String(pick);
    await this.subjectChanged();
    this.onSubjectsChanged(this.subjects);
  }

  subject() {
    const id = Number($("#subject-select").value);
    return this.subjects.find((s) => s.id === id) || null;
  }

  /** The chosen patient changed: summary, plant, protocols, delete control, preview. */
  async subjectChanged() {
    const s = this.subject();
    if (s) localStorage.setItem(LAST_PATIENT_KEY, String(s.id));
    $("#patient-summary").textContent = s ? patientLine(s) : "";
    this.showPlant();
    $("#btn-delete-subject").disabled = !s;
    if (this.deleteId !== null && this.deleteId !== s?.id) this.cancelDelete();
    this.schedulePreview();
    await this.protocols.load(s);
  }

  showPlant() {
    const box = $("#plant-fields");
    box.replaceChildren();
    const s = this.subject();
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
    const s = this.subject();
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
      await this.loadSubjects(s.id);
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
      await this.loadSubjects(s.id);
      this.notify(`Patient ${s.code} created.`);
    } catch (err) {
      showSubjectErrors(box, err, "data-serror-for", "data-spath");
    }
  }

  /** Ask in the page (Cancel has the focus) before deleting the chosen patient. */
  askDelete() {
    const s = this.subject();
    showGeneral($("#fs-subject"), "", "data-derror-for");
    if (!s) return;
    this.deleteId = s.id;
    $("#delete-subject-question").textContent =
      `Delete patient ${s.code}? This cannot be undone. A patient with recorded sessions is not deleted: the records are kept.`;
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
    try {
      await del(`/api/subjects/${s.id}`);
      this.notify(`Patient ${s.code} deleted.`);
      try {
        await this.loadSubjects();
      } catch (err) {
        showGeneral(box, `${s.code} was deleted, but the patient list could not be reloaded: ${err.message}`, "data-derror-for");
      }
    } catch (err) {
      showGeneral(box, deleteRefusal(s, err), "data-derror-for");
      if (err instanceof ApiError && err.status === 404) await this.loadSubjects().catch(() => {});
    } finally {
      btn.disabled = !this.subject();
    }
  }

  // ---------------------------------------------------------------- controller
  buildControllerFields() {
    const gains = $("#ctl-gains");
    for (const g of GAIN_NAMES) gains.append(field(`controller.${g}`, labelGain(g), null));
    const proxy = $("#ctl-proxy");
    proxy.append(field("controller.h_s", "H, sliding-surface time constant (s)", null));
    proxy.append(field("controller.force_limit_nm", "F, largest assistance torque (N·m)", null));
    const ad = $("#ctl-adaptation");
    for (const g of GAIN_NAMES) ad.append(field(`controller.adaptation.${g}`, `λ ${g.toUpperCase()}`, null));
    const lim = $("#ctl-limits");
    for (const n of LIMIT_NAMES) lim.append(field(`controller.gain_limits.${n}`, labelLimit(n), null));
  }

  input(path) {
    return this.form.querySelector(`[data-path="${path}"]`);
  }

  applyControllerPreset() {
    const p = this.presets?.controllers?.[$("#ctl-preset").value];
    if (!p) return;
    const set = (path, v) => {
      const input = this.input(path);
      if (input && v !== undefined) setInput(input, v);
    };
    for (const g of GAIN_NAMES) set(`controller.${g}`, p[g]);
    set("controller.h_s", p.h_s);
    set("controller.force_limit_nm", p.force_limit_nm * Number($("#assistance").value === "custom" ? 1 : $("#assistance").value));
    for (const g of GAIN_NAMES) set(`controller.adaptation.${g}`, p.adaptation?.[g]);
    for (const n of LIMIT_NAMES) set(`controller.gain_limits.${n}`, p.gain_limits?.[n]);
    this.showAssistance();
  }

  showControllerKind() {
    const kind = $("#ctl-kind").value;
    for (const node of $$("[data-kinds]", this.form)) node.hidden = !node.dataset.kinds.split(" ").includes(kind);
    this.showAssistance();
  }

  /** Assistance: the share of the preset's largest assistance torque F (proxy laws). */
  applyAssistance() {
    const share = $("#assistance").value;
    const preset = this.presets?.controllers?.[$("#ctl-preset").value];
    if (share !== "custom" && preset) setInput(this.input("controller.force_limit_nm"), round5(preset.force_limit_nm * Number(share)));
    this.showAssistance();
  }

  showAssistance() {
    const kind = $("#ctl-kind").value;
    const select = $("#assistance");
    const hint = $("#assistance-hint");
    if (!PROXY_LAWS.has(kind)) {
      select.disabled = true;
      hint.textContent = "Set by the gains under Advanced (PID laws).";
      return;
    }
    select.disabled = false;
    const f = readInput(this.input("controller.force_limit_nm"));
    const preset = this.presets?.controllers?.[$("#ctl-preset").value];
    const share = preset && Number.isFinite(f) ? f / preset.force_limit_nm : null;
    const match = [...select.options].find((o) => o.value !== "custom" && share !== null && Math.abs(Number(o.value) - share) < 1e-6);
    select.value = match ? match.value : "custom";
    hint.textContent = Number.isFinite(f) ? `Largest assistance torque ${fmt(f, 1)} N·m` : "";
  }

  // ---------------------------------------------------------------- exercise
  trajectoryDefaults(kind) {
    return this.presets?.trajectories?.[kind] || FALLBACK_TRAJECTORIES[kind] || {};
  }

  buildTrajectoryFields() {
    const kind = $("#traj-kind").value;
    const box = $("#traj-fields");
    box.replaceChildren();
    const defaults = this.trajectoryDefaults(kind);
    const typed = this.trajValues[kind] || {};
    for (const [name, value] of Object.entries(defaults)) {
      if (name === "kind") continue;
      const [label, unit] = EXERCISE_FIELDS[name] || [labelFor(name)];
      box.append(field(`trajectory.${name}`, label, name in typed ? typed[name] : value, { unit }));
    }
  }

  rememberTrajectory() {
    this.trajValues[$("#traj-kind").value] = this.trajectory();
  }

  trajectory() {
    const t = { kind: $("#traj-kind").value };
    for (const input of $$("#traj-fields input")) {
      const v = readInput(input);
      if (v !== undefined) t[input.dataset.path.split(".").pop()] = v;
    }
    return t;
  }

  schedulePreview = debounce(() => this.preview(), 250);

  async preview() {
    const seq = ++this.previewSeq;
    const traj = this.trajectory();
    const s = this.subject();
    const status = $("#preview-status");
    const section = $("#fs-trajectory");
    if (Object.values(traj).some((v) => typeof v === "number" && Number.isNaN(v))) return;
    let res;
    try {
      res = await get(`/api/trajectories/preview${query({ ...traj, subject_id: s?.id, points: 500 })}`);
    } catch (err) {
      if (seq !== this.previewSeq) return;
      clearErrors(section);
      if (err instanceof ApiError && err.fieldErrors.length) {
        showErrors(section, err.fieldErrors, { prefix: ["trajectory"] });
        status.textContent = "Not a valid exercise: see the fields above.";
      } else {
        status.textContent = `Preview failed: ${err.message}`;
      }
      status.className = "preview-status bad";
      return;
    }
    if (seq !== this.previewSeq) return;
    clearErrors(section);
    const rom = s?.limits ? [s.limits.rom_min_rad, s.limits.rom_max_rad] : [res.rom_min_rad, res.rom_max_rad];
    if (res.ok) {
      status.textContent = `The planned motion stays within the range of motion${s ? ` of ${s.code}` : " (no patient chosen: default range)"}.`;
      status.className = "preview-status ok";
    } else {
      const e = res.error || {};
      const label = e.field ? (EXERCISE_FIELDS[e.field]?.[0] || labelFor(e.field)) : "";
      status.textContent = `Not allowed: ${label ? `${label}: ` : ""}${e.reason || "leaves the limits"}`;
      status.className = "preview-status bad";
      if (e.field) showErrors(section, [{ field: e.field, reason: e.reason }], { prefix: ["trajectory"] });
    }
    drawPreview($("#preview-plot"), res, rom[0] ?? res.rom_min_rad, rom[1] ?? res.rom_max_rad);
  }

  // -------------------------------------------------------------- safety etc.
  buildSafetyFields() {
    const box = $("#safety-fields");
    for (const [name, value] of Object.entries(this.presets?.safety || {})) box.append(field(`safety.${name}`, labelFor(name), value));
  }

  buildBackends() {
    const sel = $("#backend");
    const list = this.presets?.backends || ["sim"];
    sel.replaceChildren(...list.map((b) => el("option", { value: b, text: b })));
    sel.value = list.includes("sim") ? "sim" : list[0];
    const wearers = this.presets?.wearers;
    if (Array.isArray(wearers) && wearers.length) {
      const w = $("#wearer");
      w.replaceChildren(...wearers.map((n) => el("option", { value: n, text: n.replace(/_/g, " ") })));
      w.value = wearers.includes("relaxed") ? "relaxed" : wearers[0];
    }
  }

  // ------------------------------------------------------- settings <-> form
  /** The session's settings from the form (the start body without the patient). */
  settings() {
    const kind = $("#ctl-kind").value;
    const read = (path) => {
      const input = this.input(path);
      return input ? readInput(input) : undefined;
    };
    const put = (obj, key, v) => {
      if (v !== undefined) obj[key] = v;
    };
    const controller = { kind, preset: $("#ctl-preset").value };
    for (const g of GAIN_NAMES) put(controller, g, read(`controller.${g}`));
    if (PROXY_LAWS.has(kind)) {
      put(controller, "h_s", read("controller.h_s"));
      put(controller, "force_limit_nm", read("controller.force_limit_nm"));
    }
    if (ADAPTIVE_LAWS.has(kind)) {
      controller.adaptation = {};
      controller.gain_limits = {};
      for (const g of GAIN_NAMES) put(controller.adaptation, g, read(`controller.adaptation.${g}`));
      for (const n of LIMIT_NAMES) put(controller.gain_limits, n, read(`controller.gain_limits.${n}`));
    }
    const safety = {};
    const defaults = this.presets?.safety || {};
    for (const input of $$("#safety-fields input")) {
      const name = input.dataset.path.split(".").pop();
      const v = readInput(input);
      // Only what differs from the defaults: the server fills the patient's range of motion.
      if (v !== undefined && v !== defaults[name]) safety[name] = v;
    }
    const out = { controller, trajectory: this.trajectory(), safety, backend: $("#backend").value, wearer: $("#wearer").value };
    put(out, "fade_in_s", read("fade_in_s"));
    return out;
  }

  /** Fill the form from saved settings (a protocol's, a recorded session's request). */
  fill(settings) {
    const ctl = settings.controller || {};
    $("#ctl-kind").value = ctl.kind || "apsmc";
    $("#ctl-preset").value = ctl.preset || "default";
    $("#assistance").value = "1";
    this.applyControllerPreset();
    const setPath = (path, v) => {
      const input = this.input(path);
      if (input && v !== undefined && v !== null) setInput(input, v);
    };
    for (const [k, v] of Object.entries(ctl)) if (typeof v !== "object") setPath(`controller.${k}`, v);
    for (const [k, v] of Object.entries(ctl.adaptation || {})) setPath(`controller.adaptation.${k}`, v);
    for (const [k, v] of Object.entries(ctl.gain_limits || {})) setPath(`controller.gain_limits.${k}`, v);
    const traj = settings.trajectory || {};
    $("#traj-kind").value = traj.kind || "sine";
    this.trajValues[$("#traj-kind").value] = { ...traj };
    this.buildTrajectoryFields();
    const defaults = this.presets?.safety || {};
    for (const input of $$("#safety-fields input")) {
      const name = input.dataset.path.split(".").pop();
      setInput(input, settings.safety?.[name] ?? defaults[name]);
    }
    if (settings.backend) $("#backend").value = settings.backend;
    if (settings.wearer) $("#wearer").value = settings.wearer;
    setInput($("#fade-in"), settings.fade_in_s ?? 1.0);
    this.showControllerKind();
    clearErrors(this.form);
    this.schedulePreview();
  }

  // -------------------------------------------------------------------- start
  /** Local checks the server cannot see: text in a number field, an emptied field, no patient. */
  localErrors() {
    const errors = [];
    for (const input of $$("input[data-path]", this.form)) {
      if (input.closest("[hidden]") || input.type !== "number") continue;
      const v = readInput(input);
      if (Number.isNaN(v)) errors.push({ field: input.dataset.path, reason: "is not a number" });
      else if (v === undefined) errors.push({ field: input.dataset.path, reason: "enter a value (an empty field is not replaced by the preset)" });
    }
    if (!$("#subject-select").value) errors.push({ field: "subject_id", reason: "choose or create a patient first" });
    return errors;
  }

  /** Start the session of the form; returns it, or null (the reason is shown). */
  async start() {
    clearErrors(this.form);
    const local = this.localErrors();
    if (local.length) {
      const first = showErrors(this.form, local);
      if (first) {
        openParents(first);
        first.focus();
      }
      showGeneral(this.form, "Not started: correct the fields marked in red.");
      return null;
    }
    const subjectId = Number($("#subject-select").value);
    const settings = this.settings();
    try {
      const protocol = this.protocols.unchanged(settings);
      const session = protocol
        ? await post(`/api/protocols/${protocol.id}/start`, { subject_id: subjectId })
        : await post("/api/sessions", { subject_id: subjectId, ...settings });
      this.notify(`Session ${session.id} started: ${EXERCISE_NAMES[settings.trajectory.kind] || settings.trajectory.kind} for ${this.subject()?.code ?? "the patient"}.`, { session: session.id });
      return session;
    } catch (err) {
      this.refused(err);
      return null;
    }
  }

  /** Show why a start was refused: at the fields, and at the top of the page where it is seen. */
  refused(err) {
    if (err instanceof ApiError && err.fieldErrors.length) {
      const first = showErrors(this.form, err.fieldErrors);
      if (first) {
        openParents(first);
        first.focus();
      }
      showGeneral(this.form, "Not started: correct the fields marked in red.");
      this.notify("Not started: correct the fields marked in red.", { kind: "warn" });
    } else {
      const text = err instanceof ApiError && err.status === 409 ? `Not started: ${err.message}` : `Not started: ${err.message}`;
      showGeneral(this.form, text);
      this.notify(text, { kind: "warn", sticky: true });
    }
  }

  // --------------------------------------------------------------------- bind
  bindForm() {
    $("#subject-select").addEventListener("change", () => {
      showGeneral($("#fs-subject"), "", "data-derror-for");
      this.subjectChanged();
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
    $("#ctl-preset").addEventListener("change", () => this.applyControllerPreset());
    $("#ctl-kind").addEventListener("change", () => this.showControllerKind());
    $("#assistance").addEventListener("change", () => this.applyAssistance());
    this.input("controller.force_limit_nm").addEventListener("input", () => this.showAssistance());
    this.showControllerKind();
    $("#traj-kind").addEventListener("focus", () => this.rememberTrajectory());
    $("#traj-kind").addEventListener("change", () => {
      this.buildTrajectoryFields();
      this.schedulePreview();
    });
    $("#traj-fields").addEventListener("input", () => {
      this.rememberTrajectory();
      this.schedulePreview();
    });
    $("#btn-preview").addEventListener("click", () => this.preview());
    this.form.addEventListener("input", (ev) => {
      // A corrected field loses its error mark.
      const input = ev.target;
      if (input.getAttribute?.("aria-invalid")) {
        input.removeAttribute("aria-invalid");
        const slot = this.form.querySelector(`[data-error-for="${CSS.escape(input.dataset.path || "")}"]`);
        if (slot) {
          slot.textContent = "";
          slot.classList.remove("shown");
        }
      }
    });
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
export function deleteRefusal(s, err) {
  if (err instanceof ApiError && err.status === 409) {
    return `${s.code} was not deleted: a patient with recorded sessions cannot be deleted, so that the clinical ` +
      `records are kept (server: ${err.message}).`;
  }
  if (err instanceof ApiError && err.status === 404) return `${s.code} no longer exists (deleted elsewhere).`;
  return `${s.code} was not deleted: ${err.message}`;
}

const SIDE_WORDS = { left: "left side", right: "right side", both: "both sides" };

/** "left side · ACL repair · last session 2026-12-16 (completed)" */
export function patientLine(s) {
  const parts = [];
  if (s.affected_side) parts.push(SIDE_WORDS[s.affected_side] || s.affected_side);
  if (s.diagnosis) parts.push(s.diagnosis);
  parts.push(s.last_session ? `last session ${fmtDate(s.last_session.started_at).slice(0, 16)} (#${s.last_session.id}, ${s.last_session.status})` : "no session yet");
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

function round5(v) {
  return typeof v === "number" && Number.isFinite(v) ? Number(v.toPrecision(5)) : v;
}

function locLast(loc) {
  return Array.isArray(loc) ? loc[loc.length - 1] : loc;
}

export function openParents(node) {
  for (let p = node.parentElement; p; p = p.parentElement) if (p.tagName === "DETAILS") p.open = true;
}

function labelGain(g) {
  return { kp: "Kp (N·m/rad)", ki: "Ki (N·m/(rad·s))", kd: "Kd (N·m·s/rad)" }[g];
}

function labelLimit(n) {
  const m = n.match(/^(k[pid])_(min|max|rate_max_per_s)$/);
  if (!m) return n;
  const g = m[1].toUpperCase();
  return m[2] === "rate_max_per_s" ? `${g} max rate (per s)` : `${g} ${m[2]}`;
}
