// Limits of the running session (in the Live card): the gain limits and safety limits in
// force, editable; "Apply to running session" sends the edited values only, with
// PATCH /api/sessions/{id}/limits. Shown while a session runs.
//
// The request goes through the ordinary request queue of api.js; E-STOP and Stop never
// wait for it (they use urgentPost).

import { ApiError, get, patch } from "./api.js";
import { clearErrors, showErrors, showGeneral } from "./errors.js";
import { LIMIT_NAMES } from "./run.js";
import { $, $$, field, labelFor, parseNumber, readInput } from "./util.js";

const ADAPTIVE = new Set(["apid", "apsmc"]);
// Both parts go in one request: the server checks both before applying either, so a
// refused request changes nothing and an accepted one says what is in force.
const PARTS = ["safety", "gain_limits"];
const PART_NAMES = { safety: "safety limits", gain_limits: "gain limits" };

export class LiveLimitsView {
  /**
   * @param {object} opts
   * @param {Function} opts.notify The page's notice banner.
   * @param {Function} opts.safetyNames The safety limit names in display order (from the presets).
   */
  constructor({ notify, safetyNames = () => [] }) {
    this.notify = notify;
    this.safetyNames = safetyNames;
    this.root = $("#live-limits");
    this.sessionId = null; // the session whose limits are shown
    this.kind = null; // its controller kind
    this.current = { gain_limits: null, safety: null }; // the limits in force, as last known
    this.loadSeq = 0;
    this.busy = false;
  }

  bind() {
    $("#btn-apply-limits").addEventListener("click", () => this.apply());
    $("#btn-revert-limits").addEventListener("click", () => {
      clearErrors(this.root);
      this.build();
    });
    this.root.addEventListener("input", (ev) => {
      const input = ev.target;
      if (!input.dataset?.path) return;
      // A corrected field loses its error mark.
      if (input.getAttribute("aria-invalid")) {
        input.removeAttribute("aria-invalid");
        const slot = this.root.querySelector(`[data-error-for="${CSS.escape(input.dataset.path)}"]`);
        if (slot) {
          slot.textContent = "";
          slot.classList.remove("shown");
        }
      }
      input.closest(".field")?.classList.toggle("edited", isEdited(input));
      this.updateButtons();
    });
    // Opened again: show the limits in force now (another client may have changed them).
    this.root.addEventListener("toggle", () => {
      if (this.root.open && this.sessionId !== null && !this.edited().length) this.load(this.sessionId);
    });
  }

  /** Follow the live state (telemetry or GET /api/status): shown while a session runs. */
  track(msg) {
    if (msg.state !== "running" || msg.session_id === null || msg.session_id === undefined) {
      if (this.sessionId !== null) this.close();
      return;
    }
    if (msg.session_id !== this.sessionId) this.load(msg.session_id);
  }

  close() {
    this.sessionId = null;
    this.loadSeq += 1;
    this.root.hidden = true;
    clearErrors(this.root);
    $("#ll-gain-fields").replaceChildren();
    $("#ll-safety-fields").replaceChildren();
  }

  /** The limits of session `id`: its configuration, then its `limits_changed` events. */
  async load(id) {
    const seq = ++this.loadSeq;
    const fresh = id !== this.sessionId;
    this.sessionId = id;
    this.root.hidden = false;
    $("#ll-session").textContent = `(session #${id})`;
    if (fresh) {
      clearErrors(this.root);
      this.kind = null;
      this.current = { gain_limits: null, safety: null };
      this.build();
    }
    try {
      const [session, events] = await Promise.all([get(`/api/sessions/${id}`), get(`/api/sessions/${id}/events`)]);
      if (seq !== this.loadSeq) return;
      const cfg = session.config || {};
      let gain = cfg.controller?.gain_limits || null;
      let safety = cfg.safety || null;
      for (const ev of Array.isArray(events) ? events : []) {
        if (ev.kind !== "limits_changed") continue;
        if (ev.data?.gain_limits) gain = ev.data.gain_limits;
        if (ev.data?.safety) safety = ev.data.safety;
      }
      this.kind = cfg.controller?.kind || session.controller || null;
      this.current = { gain_limits: gain, safety };
      // Values being edited stay as typed.
      if (!this.edited().length) this.build();
    } catch (err) {
      if (seq !== this.loadSeq) return;
      showGeneral(this.root, `Could not load the limits of session ${id}: ${err.message}`);
    }
  }

  build() {
    const { gain_limits: gain, safety } = this.current;
    const adaptive = ADAPTIVE.has(this.kind);
    $("#ll-gain").hidden = !(adaptive && gain);
    $("#ll-no-gain").hidden = adaptive || !this.kind;
    $("#ll-gain-fields").replaceChildren(
      ...(adaptive && gain ? LIMIT_NAMES.filter((n) => n in gain).map((n) => limitField("gain_limits", n, gain[n])) : []),
    );
    let names = [];
    if (safety) {
      const order = this.safetyNames().filter((n) => n in safety);
      names = order.length ? order : Object.keys(safety);
    }
    $("#ll-safety-fields").replaceChildren(...names.map((n) => limitField("safety", n, safety[n])));
    this.updateButtons();
  }

  /** The edited inputs of the parts shown. */
  edited() {
    return $$("input[data-path]", this.root).filter((i) => !i.closest("[hidden]") && isEdited(i));
  }

  updateButtons() {
    const edits = this.edited().length > 0;
    $("#btn-apply-limits").disabled = this.busy || !edits || this.sessionId === null;
    $("#btn-revert-limits").disabled = this.busy || !edits;
  }

  /** Local checks the server cannot see (text in a number input, an emptied field). */
  collect() {
    const changes = { safety: {}, gain_limits: {} };
    const errors = [];
    for (const input of this.edited()) {
      const [part, name] = input.dataset.path.split(".");
      const v = readInput(input);
      if (Number.isNaN(v)) errors.push({ field: input.dataset.path, reason: "is not a number" });
      else if (v === undefined) errors.push({ field: input.dataset.path, reason: "enter a value" });
      else changes[part][name] = v;
    }
    return { changes, errors };
  }

  async apply() {
    const id = this.sessionId;
    if (this.busy || id === null) return;
    clearErrors(this.root);
    const { changes, errors } = this.collect();
    if (errors.length) {
      showErrors(this.root, errors)?.focus();
      showGeneral(this.root, "Not applied: correct the fields marked in red.");
      return;
    }
    this.busy = true;
    this.updateButtons();
    const parts = PARTS.filter((part) => Object.keys(changes[part]).length);
    try {
      if (!parts.length) return;
      let answer;
      try {
        answer = await patch(`/api/sessions/${id}/limits`, Object.fromEntries(parts.map((p) => [p, changes[p]])));
      } catch (err) {
        if (id === this.sessionId) this.refused(err);
        return;
      }
      if (id !== this.sessionId) return;
      const applied = parts.map((part) => {
        const sent = changes[part];
        this.current[part] = answer[part] || { ...this.current[part], ...sent };
        this.settle(part, sent);
        const values = Object.keys(sent).map((n) => `${labelFor(n)} ${shown(this.current[part][n])}`);
        return `${PART_NAMES[part]} (${values.join(", ")})`;
      });
      this.report(`Limits of session ${id} changed: ${applied.join("; ")}.`);
    } finally {
      this.busy = false;
      this.updateButtons();
    }
  }

  /**
   * The values of `part` in force now become the fields' unedited values; a value typed
   * again while the request was on its way stays as typed (and marked changed).
   */
  settle(part, sent) {
    const values = this.current[part] || {};
    for (const input of $$(`input[data-path^="${part}."]`, this.root)) {
      const name = input.dataset.path.split(".").pop();
      if (!(name in values)) continue;
      const typed = name in sent ? parseNumber(input.value) !== sent[name] : isEdited(input);
      input.dataset.orig = shown(values[name]);
      if (!typed) input.value = input.dataset.orig;
      input.closest(".field")?.classList.toggle("edited", isEdited(input));
    }
  }

  /** The success notice, unless the notice shows an E-STOP or fault message (it stays). */
  report(message) {
    const box = $("#notice");
    if (!box.hidden && box.classList.contains("banner-fault")) return;
    this.notify(message);
  }

  /** Show why the request was refused (nothing of it was applied). */
  refused(err) {
    if (err instanceof ApiError && err.fieldErrors.length) {
      const first = showErrors(this.root, err.fieldErrors);
      this.root.open = true;
      if (first) {
        first.focus();
        showGeneral(this.root, "Not applied: correct the field marked in red.");
      } else {
        showGeneral(this.root, `Not applied: ${err.message}.`);
      }
    } else if (err instanceof ApiError && err.status === 409) {
      showGeneral(this.root, `Not applied: session ${this.sessionId} is no longer running.`);
    } else {
      showGeneral(this.root, `Not applied: ${err.message}.`);
    }
  }
}

function limitField(part, name, value) {
  const f = field(`${part}.${name}`, labelFor(name), typeof value === "number" ? Number(shown(value)) : value, {
    testid: `ll-${part}.${name}`,
  });
  const input = f.querySelector("input");
  input.dataset.orig = input.value;
  return f;
}

/** A limit as shown in its field: at most 6 significant digits. */
function shown(v) {
  return typeof v === "number" && Number.isFinite(v) ? String(Number(v.toPrecision(6))) : String(v ?? "");
}

function isEdited(input) {
  const v = input.value.trim();
  if (v === input.dataset.orig) return false;
  return v === "" || parseNumber(v) !== parseNumber(input.dataset.orig);
}
