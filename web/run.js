// The "Run a session" form: subject, controller, trajectory (with preview), safety, backend.

import { ApiError, del, get, patch, post, query } from "./api.js";
import { clearErrors, showErrors, showGeneral } from "./errors.js";
import { drawPreview } from "./plots.js";
import { $, $$, debounce, el, field, fmt, labelFor, readInput, setInput } from "./util.js";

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

const FALLBACK_TRAJECTORIES = {
  sine: { centre_rad: -0.8, amplitude_rad: 0.6, period_s: 1.0, duration_s: 10.0 },
  safety_step: { centre_rad: -0.8, amplitude_rad: 0.6, period_s: 1.0, switch_time_s: 2.5, final_rad: -0.2, duration_s: 5.0 },
  hold: { angle_rad: -0.8, duration_s: 10.0 },
  min_jerk: { start_rad: -1.2, end_rad: -0.4, move_time_s: 2.0, start_time_s: 0.0, duration_s: 4.0 },
};

export class RunView {
  constructor({ notify }) {
    this.notify = notify;
    this.form = $("#run-form");
    this.presets = null;
    this.subjects = [];
    this.trajValues = {}; // values typed per trajectory kind, kept when switching kinds
    this.previewSeq = 0;
    this.deleteId = null; // subject named in the open delete confirmation
    this.onSubjectsChanged = () => {};
  }

  async init() {
    this.presets = await get("/api/presets");
    this.buildControllerFields();
    this.buildSafetyFields();
    this.buildBackends();
    this.applyControllerPreset();
    this.buildTrajectoryFields();
    this.bind();
    await this.loadSubjects();
  }

  // ------------------------------------------------------------------ subjects
  async loadSubjects(selectId) {
    const list = await get("/api/subjects");
    this.subjects = Array.isArray(list) ? list : list.items || [];
    const sel = $("#subject-select");
    const keep = selectId ?? (sel.value ? Number(sel.value) : null);
    sel.replaceChildren(el("option", { value: "", text: this.subjects.length ? "— choose a subject —" : "— no subjects yet: create one —" }));
    for (const s of this.subjects) {
      sel.append(el("option", { value: s.id, text: `${s.code} (${fmt(s.body_mass_kg, 0)} kg, ${fmt(s.height_m, 2)} m)` }));
    }
    if (keep && this.subjects.some((s) => s.id === keep)) sel.value = String(keep);
    else if (this.subjects.length === 1) sel.value = String(this.subjects[0].id);
    this.subjectChanged();
    this.onSubjectsChanged(this.subjects);
    this.schedulePreview();
  }

  subject() {
    const id = Number($("#subject-select").value);
    return this.subjects.find((s) => s.id === id) || null;
  }

  /** The chosen subject changed: its plant, the delete control. */
  subjectChanged() {
    this.showPlant();
    $("#btn-delete-subject").disabled = !this.subject();
    if (this.deleteId !== null && this.deleteId !== this.subject()?.id) this.cancelDelete();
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
      this.showSubjectErrors(box, err, "data-perror-for", "data-ppath");
    }
  }

  showSubjectErrors(root, err, attr, pathAttr) {
    if (err instanceof ApiError && err.fieldErrors.length) {
      // loc like ["body", "plant_overrides", "stiffness_nm_rad"]: the last element names the field.
      const errors = err.fieldErrors.map((d) => ({ field: String(locLast(d.loc)), msg: d.msg }));
      showErrors(root, errors, { attr, pathAttr });
    } else {
      showGeneral(root, err.message, attr);
    }
  }

  async createSubject() {
    const box = $("#new-subject");
    clearErrors(box, "data-serror-for");
    const body = {};
    for (const input of $$("[data-spath]", box)) {
      const v = readInput(input);
      if (v !== undefined) body[input.dataset.spath] = v;
    }
    try {
      const s = await post("/api/subjects", body);
      box.hidden = true;
      showGeneral($("#fs-subject"), "", "data-derror-for");
      await this.loadSubjects(s.id);
      $("#subject-select").value = String(s.id);
      this.subjectChanged();
      this.schedulePreview();
      this.notify(`Subject ${s.code} created.`);
    } catch (err) {
      this.showSubjectErrors(box, err, "data-serror-for", "data-spath");
    }
  }

  /** Ask in the page (Cancel has the focus) before deleting the chosen subject. */
  askDelete() {
    const s = this.subject();
    showGeneral($("#fs-subject"), "", "data-derror-for");
    if (!s) return;
    this.deleteId = s.id;
    $("#delete-subject-question").textContent =
      `Delete subject ${s.code}? This cannot be undone. A subject with recorded sessions is not deleted: its records are kept.`;
    $("#delete-subject").hidden = false;
    $("#btn-cancel-delete-subject").focus();
  }

  cancelDelete() {
    this.deleteId = null;
    $("#delete-subject").hidden = true;
  }

  /**
   * DELETE /api/subjects/{id}, never with cascade: a subject with recorded sessions
   * answers 409 and stays.
   */
  async deleteSubject() {
    const s = this.subjects.find((x) => x.id === this.deleteId);
    this.cancelDelete();
    if (!s) return;
    const box = $("#fs-subject");
    const btn = $("#btn-delete-subject");
    btn.disabled = true;
    try {
      await del(`/api/subjects/${s.id}`);
      this.notify(`Subject ${s.code} deleted.`);
      try {
        await this.loadSubjects();
      } catch (err) {
        showGeneral(box, `${s.code} was deleted, but the subject list could not be reloaded: ${err.message}`, "data-derror-for");
      }
    } catch (err) {
      if (err instanceof ApiError && err.status === 409) {
        showGeneral(
          box,
          `${s.code} was not deleted: a subject with recorded sessions cannot be deleted, so that its clinical ` +
            `records are kept (server: ${err.message}).`,
          "data-derror-for",
        );
      } else if (err instanceof ApiError && err.status === 404) {
        showGeneral(box, `${s.code} no longer exists (deleted elsewhere).`, "data-derror-for");
        await this.loadSubjects().catch(() => {});
      } else {
        showGeneral(box, `${s.code} was not deleted: ${err.message}`, "data-derror-for");
      }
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
    proxy.append(field("controller.force_limit_nm", "F, force limit (N·m)", null));
    const ad = $("#ctl-adaptation");
    for (const g of GAIN_NAMES) ad.append(field(`controller.adaptation.${g}`, `λ ${g.toUpperCase()}`, null));
    const lim = $("#ctl-limits");
    for (const n of LIMIT_NAMES) lim.append(field(`controller.gain_limits.${n}`, labelLimit(n), null));
  }

  applyControllerPreset() {
    const name = $("#ctl-preset").value;
    const p = this.presets?.controllers?.[name];
    if (!p) return;
    const set = (path, v) => {
      const input = this.form.querySelector(`[data-path="${path}"]`);
      if (input && v !== undefined) setInput(input, v);
    };
    for (const g of GAIN_NAMES) set(`controller.${g}`, p[g]);
    set("controller.h_s", p.h_s);
    set("controller.force_limit_nm", p.force_limit_nm);
    for (const g of GAIN_NAMES) set(`controller.adaptation.${g}`, p.adaptation?.[g]);
    for (const n of LIMIT_NAMES) set(`controller.gain_limits.${n}`, p.gain_limits?.[n]);
  }

  showControllerKind() {
    const kind = $("#ctl-kind").value;
    for (const node of $$("[data-kinds]", this.form)) node.hidden = !node.dataset.kinds.split(" ").includes(kind);
  }

  // ---------------------------------------------------------------- trajectory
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
      box.append(field(`trajectory.${name}`, labelFor(name), name in typed ? typed[name] : value));
    }
  }

  rememberTrajectory() {
    const kind = $("#traj-kind").value;
    const vals = {};
    for (const input of $$("#traj-fields input")) {
      const v = readInput(input);
      if (v !== undefined) vals[input.dataset.path.split(".").pop()] = v;
    }
    this.trajValues[kind] = vals;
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
    const params = { ...traj, subject_id: s?.id, points: 500 };
    let res;
    try {
      res = await get(`/api/trajectories/preview${query(params)}`);
    } catch (err) {
      if (seq !== this.previewSeq) return;
      clearErrors(section);
      if (err instanceof ApiError && err.fieldErrors.length) {
        showErrors(section, err.fieldErrors, { prefix: ["trajectory"] });
        status.textContent = "Not a valid trajectory: see the fields above.";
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
      status.textContent = `Planned motion stays within the range of motion [${fmt(res.rom_min_rad ?? rom[0])}, ${fmt(res.rom_max_rad ?? rom[1])}] rad${s ? ` of ${s.code}` : " (no subject chosen: default range)"}.`;
      status.className = "preview-status ok";
    } else {
      const e = res.error || {};
      status.textContent = `Not allowed: ${e.field ? `${labelFor(e.field)} ` : ""}${e.reason || "leaves the limits"}`;
      status.className = "preview-status bad";
      if (e.field) showErrors(section, [{ field: e.field, reason: e.reason }], { prefix: ["trajectory"] });
    }
    drawPreview($("#preview-plot"), res, rom[0] ?? res.rom_min_rad, rom[1] ?? res.rom_max_rad);
  }

  // -------------------------------------------------------------- safety etc.
  buildSafetyFields() {
    const box = $("#safety-fields");
    for (const [name, value] of Object.entries(this.presets?.safety || {})) {
      box.append(field(`safety.${name}`, labelFor(name), value));
    }
  }

  buildBackends() {
    const sel = $("#backend");
    const list = this.presets?.backends || ["sim"];
    sel.replaceChildren(...list.map((b) => el("option", { value: b, text: b })));
    sel.value = list.includes("sim") ? "sim" : list[0];
    const wearers = this.presets?.wearers;
    if (Array.isArray(wearers) && wearers.length) {
      const names = { relaxed: "relaxed", paper_disturbance: "paper disturbance (EMG bursts)" };
      const w = $("#wearer");
      w.replaceChildren(...wearers.map((n) => el("option", { value: n, text: names[n] || n.replace(/_/g, " ") })));
      w.value = wearers.includes("relaxed") ? "relaxed" : wearers[0];
    }
  }

  // -------------------------------------------------------------------- start
  /** The POST /api/sessions body from the form (only the sections that apply). */
  body() {
    const kind = $("#ctl-kind").value;
    const read = (path) => {
      const input = this.form.querySelector(`[data-path="${path}"]`);
      return input ? readInput(input) : undefined;
    };
    const controller = { kind, preset: $("#ctl-preset").value };
    const put = (obj, key, v) => {
      if (v !== undefined) obj[key] = v;
    };
    for (const g of GAIN_NAMES) put(controller, g, read(`controller.${g}`));
    if (kind === "psmc" || kind === "apsmc") {
      put(controller, "h_s", read("controller.h_s"));
      put(controller, "force_limit_nm", read("controller.force_limit_nm"));
    }
    if (kind === "apid" || kind === "apsmc") {
      const adaptation = {};
      for (const g of GAIN_NAMES) put(adaptation, g, read(`controller.adaptation.${g}`));
      const limits = {};
      for (const n of LIMIT_NAMES) put(limits, n, read(`controller.gain_limits.${n}`));
      controller.adaptation = adaptation;
      controller.gain_limits = limits;
    }
    const safety = {};
    const defaults = this.presets?.safety || {};
    for (const input of $$("#safety-fields input")) {
      const name = input.dataset.path.split(".").pop();
      const v = readInput(input);
      // Send only what differs from the defaults: the server fills the subject's ROM.
      if (v !== undefined && v !== defaults[name]) safety[name] = v;
    }
    const subject = $("#subject-select").value;
    const body = {
      subject_id: subject ? Number(subject) : null,
      controller,
      trajectory: this.trajectory(),
      safety,
      backend: $("#backend").value,
      wearer: $("#wearer").value,
    };
    put(body, "fade_in_s", read("fade_in_s"));
    return body;
  }

  /** Local checks the server cannot see (a number input with text in it). */
  localErrors() {
    const errors = [];
    for (const input of $$("input[data-path]", this.form)) {
      if (input.closest("[hidden]")) continue;
      if (input.validity.badInput || (input.type === "number" && Number.isNaN(readInput(input)))) {
        errors.push({ field: input.dataset.path, reason: "is not a number" });
      }
    }
    if (!$("#subject-select").value) errors.push({ field: "subject_id", reason: "choose or create a subject first" });
    return errors;
  }

  async start() {
    clearErrors(this.form);
    const local = this.localErrors();
    if (local.length) {
      const first = showErrors(this.form, local);
      (first || $("#subject-select")).focus();
      return null;
    }
    const body = this.body();
    try {
      const session = await post("/api/sessions", body);
      this.notify(`Session ${session.id} started (${(session.controller || body.controller.kind).toUpperCase()}, ${body.trajectory.kind}).`);
      return session;
    } catch (err) {
      if (err instanceof ApiError && err.fieldErrors.length) {
        const first = showErrors(this.form, err.fieldErrors);
        if (first) {
          openParents(first);
          first.focus();
        }
        showGeneral(this.form, "Not started: correct the fields marked in red.");
      } else {
        showGeneral(this.form, `Not started: ${err.message}`);
      }
      return null;
    }
  }

  // --------------------------------------------------------------------- bind
  bind() {
    $("#subject-select").addEventListener("change", () => {
      showGeneral($("#fs-subject"), "", "data-derror-for");
      this.subjectChanged();
      this.schedulePreview();
    });
    $("#btn-new-subject").addEventListener("click", () => {
      $("#new-subject").hidden = false;
      $("#ns-code").focus();
    });
    $("#btn-cancel-subject").addEventListener("click", () => {
      $("#new-subject").hidden = true;
    });
    $("#btn-create-subject").addEventListener("click", () => this.createSubject());
    $("#btn-delete-subject").addEventListener("click", () => this.askDelete());
    $("#btn-confirm-delete-subject").addEventListener("click", () => this.deleteSubject());
    $("#btn-cancel-delete-subject").addEventListener("click", () => this.cancelDelete());
    $("#btn-save-plant").addEventListener("click", () => this.savePlant(false));
    $("#btn-reset-plant").addEventListener("click", () => this.savePlant(true));
    $("#ctl-preset").addEventListener("change", () => this.applyControllerPreset());
    $("#ctl-kind").addEventListener("change", () => this.showControllerKind());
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

function round5(v) {
  return typeof v === "number" && Number.isFinite(v) ? Number(v.toPrecision(5)) : v;
}

function locLast(loc) {
  return Array.isArray(loc) ? loc[loc.length - 1] : loc;
}

function openParents(node) {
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
