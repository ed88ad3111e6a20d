// The "Run a session" form: the patient, the exercise (with its preview), the assistance,
// and under "Advanced" the law, gains, limits and device. The form speaks degrees of knee
// flexion and seconds; the requests carry SI values (util.js converts).

import { ApiError, get, post, query } from "./api.js";
import { clearErrors, showErrors, showGeneral } from "./errors.js";
import { drawPreview } from "./plots.js";
import { ProtocolPicker } from "./protocols.js";
import { PatientChoice } from "./patient-choice.js";
import { $, $$, debounce, el, field, fmt, isNumberInput, labelFor, readInput, round5, setInput } from "./util.js";
import { exerciseName } from "./vocabulary.js";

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


const FALLBACK_TRAJECTORIES = {
  sine: { centre_rad: -Math.PI / 4, amplitude_rad: (35 * Math.PI) / 180, period_s: 1.0, duration_s: 10.0 },
  safety_step: { centre_rad: -0.8, amplitude_rad: 0.6, period_s: 1.0, switch_time_s: 2.5, final_rad: -0.2, duration_s: 5.0 },
  hold: { angle_rad: -Math.PI / 4, duration_s: 10.0 },
  min_jerk: { start_rad: (-70 * Math.PI) / 180, end_rad: (-25 * Math.PI) / 180, move_time_s: 2.0, start_time_s: 0.0, duration_s: 4.0 },
};

export class RunView {
  constructor({ notify }) {
    this.notify = notify;
    this.form = $("#run-form");
    this.presets = null;
    this.trajValues = {}; // values typed per exercise kind, kept when switching kinds
    this.previewSeq = 0;
    this.previewLost = false;
    this.previewAbort = null; // the preview request in flight
    this.onSubjectsChanged = () => {};
    this.protocols = new ProtocolPicker({ run: this, notify });
    this.patients = new PatientChoice({ run: this, notify });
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
    this.patients.bind();
    await this.loadSubjects();
    this.ready = true;
  }

  /** Shown (route): the patients may have changed on another page, or one was picked there. */
  async show() {
    if (this.ready) await this.loadSubjects();
  }

  // ------------------------------------------------------------------ patients
  /** Reload the patients (keeping `selectId` chosen, else the one chosen last). */
  loadSubjects(selectId) {
    return this.patients.load(selectId);
  }

  /** The chosen patient, or null. */
  subject() {
    return this.patients.current();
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

  /** The law's largest assistance torque F as typed (proxy laws), or undefined (a PID law, or unreadable). */
  assistanceTorque() {
    const input = this.input("controller.force_limit_nm");
    if (!input || input.closest("[hidden]")) return undefined;
    const v = readInput(input);
    return Number.isFinite(v) && v > 0 ? v : undefined;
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

  /** The connection is back: a preview that had no answer is asked for again. */
  reconnected() {
    if (this.previewLost) this.schedulePreview();
  }

  /** Drop the preview in flight (before its patient is deleted: it would ask for a patient that is gone). */
  cancelPreview() {
    this.previewSeq += 1;
    this.previewAbort?.abort();
    this.previewAbort = null;
  }

  async preview() {
    this.cancelPreview();
    const seq = this.previewSeq;
    const abort = new AbortController();
    this.previewAbort = abort;
    const traj = this.trajectory();
    const s = this.subject();
    if (s && s.id === this.patients.deletingId) return; // being deleted: the next choice gets a preview
    const status = $("#preview-status");
    const section = $("#fs-trajectory");
    // An emptied or unreadable exercise value: nothing to draw, and the error the Start
    // button showed at that field stays (a preview's answer clears the section's errors).
    const unread = $$("#traj-fields input").some((input) => {
      const v = readInput(input);
      return !input.closest("[hidden]") && (v === undefined || Number.isNaN(v));
    });
    if (unread) {
      status.textContent = "The preview is drawn once every exercise value is filled in.";
      status.className = "preview-status bad";
      return;
    }
    let res;
    try {
      const force = this.assistanceTorque();
      res = await get(`/api/trajectories/preview${query({ ...traj, subject_id: s?.id, points: 500, force_limit_nm: force })}`, { signal: abort.signal });
    } catch (err) {
      if (seq !== this.previewSeq || abort.signal.aborted) return;
      clearErrors(section);
      if (err instanceof ApiError && err.fieldErrors.length) {
        showErrors(section, err.fieldErrors, { prefix: ["trajectory"] });
        status.textContent = "Not a valid exercise: see the fields above.";
      } else {
        status.textContent = `Preview failed: ${err.message}`;
        this.previewLost = !(err instanceof ApiError); // no answer: drawn again on reconnection
      }
      status.className = "preview-status bad";
      return;
    }
    if (seq !== this.previewSeq) return;
    this.previewLost = false;
    clearErrors(section);
    const rom = s?.limits ? [s.limits.rom_min_rad, s.limits.rom_max_rad] : [res.rom_min_rad, res.rom_max_rad];
    const need = res.assistance;
    if (res.ok && need && !need.enough) {
      // Allowed, but the leg cannot follow it: said before Start, not found out after.
      status.textContent =
        `The chosen assistance (${fmt(need.available_nm, 1)} N·m) cannot move ${s ? `${s.code}'s leg` : "the leg"} along this exercise: ` +
        `it needs up to ${fmt(need.needed_nm, 1)} N·m. Choose more assistance, or a smaller or slower movement.`;
      status.className = "preview-status warn";
      status.dataset.assistance = "short";
    } else if (res.ok) {
      status.textContent = `The planned motion stays within the range of motion${s ? ` of ${s.code}` : " (no patient chosen: default range)"}.`;
      status.className = "preview-status ok";
      delete status.dataset.assistance;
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
      if (input.closest("[hidden]") || !isNumberInput(input)) continue;
      const v = readInput(input);
      if (Number.isNaN(v)) errors.push({ field: input.dataset.path, reason: "is not a number" });
      else if (v === undefined) errors.push({ field: input.dataset.path, reason: "enter a value (an empty field is not replaced by the preset)" });
    }
    if (!$("#subject-select").value) errors.push({ field: "subject_id", reason: "choose or create a patient first" });
    return errors;
  }

  /** Start the session of the form; returns it, or null (the reason is shown). */
  async start() {
    // A preview due or on its way would clear the errors shown now: it is dropped (the next
    // edit asks for one again).
    this.schedulePreview.cancel();
    this.cancelPreview();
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
      this.notify(`Session ${session.id} started: ${exerciseName(settings.trajectory.kind)} for ${this.subject()?.code ?? "the patient"}.`, { session: session.id });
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
      const text = `Not started: ${err.message}`;
      showGeneral(this.form, text);
      this.notify(text, { kind: "warn", sticky: true });
    }
  }

  // --------------------------------------------------------------------- bind
  bindForm() {
    $("#ctl-preset").addEventListener("change", () => this.applyControllerPreset());
    $("#ctl-kind").addEventListener("change", () => this.showControllerKind());
    $("#assistance").addEventListener("change", () => {
      this.applyAssistance();
      this.schedulePreview();
    });
    this.input("controller.force_limit_nm").addEventListener("input", () => {
      this.showAssistance();
      this.schedulePreview();
    });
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
