// The session page: how it ended, its summary, the therapist's notes and ratings
// (editable at any time), the identification of the leg from the session
// (session-identify.js), its configuration and events in words, the plots, the report
// (PDF) and the export (CSV).

import { ApiError, get, put } from "./api.js";
import { clearErrors, showErrors, showGeneral } from "./errors.js";
import { drawSession, onTimeZoom } from "./plots.js";
import { SessionIdentification } from "./session-identify.js";
import { $, el, fmt, fmtClock, fmtDate, fmtDeg, fmtDuration, isNum } from "./util.js";
import { endingWord, exerciseName } from "./vocabulary.js";

const MAX_FULL_WINDOW_S = 120; // 120 000 samples at 1 kHz
const BORG = ["0", "0.5", "1", "2", "3", "4", "5", "6", "7", "8", "9", "10"];
const BORG_WORDS = { 0: "nothing at all", 0.5: "extremely weak", 1: "very weak", 2: "weak", 3: "moderate", 5: "strong", 7: "very strong", 10: "extremely strong" };

/** The subject model a session ran with: "version 2, identified from session 7 on 2026-12-16". */
function modelLine(model) {
  if (!model) return "—";
  return `version ${model.version ?? "?"}, ${model.provenance ?? "provenance not recorded"}`;
}

export class SessionView {
  constructor({ notify }) {
    this.notify = notify;
    this.id = null;
    this.session = null;
    this.compareId = null;
    this.overview = null; // decimated samples of the main session
    this.compareOverview = null;
    this.range = null;
    this.zoomSeq = 0;
    this.drawn = null; // [main, compare] as last drawn (the overview or a zoomed window)
    this.identification = new SessionIdentification({ notify });
  }

  bind() {
    this.identification.bind();
    $("#compare-select").addEventListener("change", () => this.setCompare($("#compare-select").value));
    $("#plot-gains").addEventListener("change", () => {
      if (this.drawn) this.draw(...this.drawn);
    });
    const borg = $("#notes-borg");
    borg.replaceChildren(el("option", { value: "", text: "— not asked —" }), ...BORG.map((v) => el("option", { value: v, text: BORG_WORDS[v] ? `${v} (${BORG_WORDS[v]})` : v })));
    const pain = $("#notes-pain");
    pain.replaceChildren(el("option", { value: "", text: "— not asked —" }), ...Array.from({ length: 11 }, (_, i) => el("option", { value: String(i), text: i === 0 ? "0 (no pain)" : i === 10 ? "10 (worst)" : String(i) })));
    $("#notes-form").addEventListener("submit", (ev) => {
      ev.preventDefault();
      this.saveNotes();
    });
  }

  async show(id) {
    this.id = Number(id);
    this.range = null;
    this.compareId = null;
    this.compareOverview = null;
    this.compareLoaded = null;
    this.drawn = null;
    $("#session-h").textContent = `Session #${this.id}`;
    $("#csv-link").href = `/api/sessions/${this.id}/export.csv`;
    $("#csv-link").setAttribute("download", `session-${this.id}.csv`);
    $("#report-link").href = `/api/sessions/${this.id}/report.pdf`;
    $("#report-link").setAttribute("download", `session-${this.id}-report.pdf`);
    for (const id of ["#session-summary", "#session-config", "#events-table tbody"]) $(id).replaceChildren();
    $("#session-outcome").textContent = "";
    $("#notes-status").textContent = "";
    $("#plot-resolution").textContent = "loading…";
    const [session, events, samples, list, notes, config] = await Promise.all([
      get(`/api/sessions/${this.id}`),
      get(`/api/sessions/${this.id}/events`),
      get(`/api/sessions/${this.id}/samples?points=2000`),
      get("/api/sessions?limit=200"),
      get(`/api/sessions/${this.id}/notes`),
      get(`/api/sessions/${this.id}/configuration`),
    ]);
    if (this.id !== session.id) return;
    this.session = session;
    this.overview = samples;
    $("#progress-link").href = session.subject_id ? `#/progress/${session.subject_id}` : "#/patients";
    this.renderOutcome(session);
    this.identification.show(session).catch((err) => {
      $("#sid-status").textContent = err.message;
    });
    this.renderSummary(session);
    this.renderNotes(notes);
    this.renderConfig(config, session.config || {});
    this.renderEvents(Array.isArray(events) ? events : []);
    this.renderCompareChoices(list.items || []);
    await this.draw();
  }

  renderOutcome(s) {
    const box = $("#session-outcome");
    const e = s.ending || { kind: s.status, title: s.status, detail: s.reason };
    box.dataset.ending = e.kind;
    box.textContent = `${e.title}${e.detail ? `: ${e.detail}` : ""}`;
  }

  renderSummary(s) {
    const sum = s.summary || {};
    const traj = s.config?.trajectory || {};
    const rows = [
      ["Patient", s.subject_code ?? s.subject_id],
      ["Outcome", s.ending?.title || s.status],
      ["Protocol", s.config?.protocol?.name || "—"],
      ["Started", fmtDate(s.started_at)],
      ["Duration", fmtDuration(s.duration_s)],
      ["Exercise time", isNum(traj.duration_s) ? fmtDuration(traj.duration_s) : "—"],
      ["Tracking error (RMSE)", fmtDeg(sum.rmse_rad, 2)],
      ["Largest error", fmtDeg(sum.max_abs_error_rad, 2)],
      ["Peak assistance", isNum(sum.max_abs_torque_nm) ? `${sum.max_abs_torque_nm.toFixed(1)} N·m` : "—"],
    ];
    // The engineer's part, folded away: the law, the model's values, the loop's ticks.
    const engineering = [
      ["Control law", (s.controller || "").toUpperCase()],
      ["Model", modelLine(s.config?.model)],
      ["Samples", sum.n_samples ?? "—"],
    ];
    const t = sum.timing;
    if (t && t.ticks) engineering.push(["Loop", `${t.ticks} ticks, ${t.missed_ticks ?? 0} missed, ${fmt(t.achieved_rate_hz, 0)} Hz`]);
    const item = ([k, v]) => el("div", {}, el("dt", { text: k }), el("dd", { text: v ?? "—", "data-testid": `sum-${k.toLowerCase().replace(/[^a-z]+/g, "-")}` }));
    const dl = $("#session-summary");
    dl.replaceChildren(...rows.map(item));
    // After the list, not in it: a definition list holds its terms only.
    dl.parentElement.querySelector("[data-testid=session-engineering]")?.remove();
    dl.after(
      el(
        "details",
        { "data-testid": "session-engineering" },
        el("summary", { text: "Engineering: control law, model, loop" }),
        el("dl", { class: "kv small" }, ...engineering.map(item)),
      ),
    );
  }

  renderNotes(n) {
    $("#notes-note").value = n.note || "";
    $("#notes-borg").value = n.borg_cr10 === null || n.borg_cr10 === undefined ? "" : String(n.borg_cr10);
    $("#notes-pain").value = n.pain_nrs === null || n.pain_nrs === undefined ? "" : String(n.pain_nrs);
    $("#notes-initials").value = n.therapist_initials || "";
    $("#notes-status").textContent = n.updated_at ? `Saved ${fmtDate(n.updated_at)}.` : "Nothing written yet.";
    clearErrors($("#notes-form"), "data-nerror-for");
  }

  async saveNotes() {
    const form = $("#notes-form");
    clearErrors(form, "data-nerror-for");
    const number = (v) => (v === "" ? null : Number(v));
    const body = {
      note: $("#notes-note").value,
      borg_cr10: number($("#notes-borg").value),
      pain_nrs: number($("#notes-pain").value),
      therapist_initials: $("#notes-initials").value.trim(),
    };
    try {
      const saved = await put(`/api/sessions/${this.id}/notes`, body);
      this.renderNotes(saved);
      this.notify(`Notes of session #${this.id} saved.`);
    } catch (err) {
      if (err instanceof ApiError && err.fieldErrors.length) {
        showErrors(form, err.fieldErrors, { attr: "data-nerror-for", pathAttr: "data-npath" });
        showGeneral(form, "Not saved: correct the field marked in red.", "data-nerror-for");
      } else {
        showGeneral(form, `Not saved: ${err.message}`, "data-nerror-for");
      }
    }
  }

  /** The configuration in words (from the server), the full record folded away for engineers. */
  renderConfig(lines, raw) {
    const box = $("#session-config");
    box.replaceChildren();
    const sections = new Map();
    for (const line of lines.filter((l) => !l.engineering)) {
      if (!sections.has(line.section)) sections.set(line.section, []);
      sections.get(line.section).push(line);
    }
    const list = (items) => el("dl", { class: "kv small" }, ...items.map((item) => el("div", {}, el("dt", { text: item.label }), el("dd", { text: item.value }))));
    for (const [title, items] of sections) box.append(el("h3", { text: title }), list(items));
    // The engineer's lines (the control law, its starting gains), folded.
    const engineering = lines.filter((l) => l.engineering);
    if (engineering.length) {
      box.append(el("details", { "data-testid": "config-engineering" }, el("summary", { text: "Engineering: control law and starting gains" }), list(engineering)));
    }
    const pre = el("pre", { class: "raw-config", text: JSON.stringify(raw, null, 2) });
    box.append(el("details", {}, el("summary", { text: "Full record (engineering)" }), pre));
  }

  renderEvents(events) {
    const body = $("#events-table tbody");
    body.replaceChildren();
    if (!events.length) body.append(el("tr", {}, el("td", { colspan: 2, class: "empty", text: "No events." })));
    for (const e of events) {
      const when = isNum(e.t_s) ? `${fmtClock(Math.floor(e.t_s))}.${String(Math.floor((e.t_s % 1) * 10))}` : "";
      body.append(el("tr", { class: `event-${e.kind}` }, el("td", { text: when }), el("td", { text: e.text || e.reason || e.kind })));
    }
  }

  renderCompareChoices(items) {
    const sel = $("#compare-select");
    sel.replaceChildren(el("option", { value: "", text: "— none —" }));
    for (const s of items) {
      if (s.id === this.id) continue;
      // "#12 KO-01 · 24 Dec 14:05 · Knee swing · E-STOPPED": a clinician's words, as in the history.
      const when = s.started_at ? fmtDate(s.started_at).slice(0, 16) : "";
      const what = s.config?.protocol?.name || exerciseName(s.trajectory_kind);
      const parts = [`#${s.id}`, s.subject_code ?? "", when, what, endingWord(s.status, { short: true })].filter(Boolean);
      sel.append(el("option", { value: s.id, text: parts.join(" · ") }));
    }
  }

  async setCompare(id) {
    this.compareId = id ? Number(id) : null;
    this.compareOverview = this.compareId ? await get(`/api/sessions/${this.compareId}/samples?points=2000`) : null;
    await this.zoom(this.range);
  }

  async draw(main = this.overview, compare = this.compareOverview) {
    const node = $("#session-plot");
    this.drawn = [main, compare];
    const gains = $("#plot-gains").checked;
    await drawSession(node, main, compare, { mainId: this.id, compareId: this.compareId, range: this.range, gains });
    onTimeZoom(node, (range) => this.zoom(range));
    const n = (main.t_s || []).length;
    const of = isNum(main.source_samples) ? ` of ${main.source_samples} samples` : "";
    $("#plot-resolution").textContent = this.range
      ? `full resolution ${this.range[0].toFixed(2)}–${this.range[1].toFixed(2)} s: ${n} points`
      : `overview: ${n} points${of}${main.decimated === false ? " (every sample)" : " (decimated, min/max kept)"}`;
    $("#plot-resolution").dataset.mode = this.range ? "full" : "overview";
  }

  /** Fetch the zoomed window at full resolution (or go back to the overview). */
  async zoom(range) {
    const same = (a, b) => (a === null && b === null) || (a && b && a[0] === b[0] && a[1] === b[1]);
    if (same(range, this.range) && this.compareLoaded === this.compareId) return;
    this.compareLoaded = this.compareId;
    const seq = ++this.zoomSeq;
    this.range = range;
    if (!range) {
      await this.draw();
      return;
    }
    const [t0, t1] = [Math.max(0, range[0]), range[1]];
    if (t1 - t0 > MAX_FULL_WINDOW_S) {
      // Too many samples for the browser: keep the overview, zoomed.
      await this.draw();
      $("#plot-resolution").textContent = `overview (zoom below ${MAX_FULL_WINDOW_S} s for full resolution)`;
      $("#plot-resolution").dataset.mode = "overview";
      return;
    }
    const q = `?t0=${t0.toFixed(4)}&t1=${t1.toFixed(4)}`;
    $("#plot-resolution").textContent = "fetching full resolution…";
    const [main, compare] = await Promise.all([
      get(`/api/sessions/${this.id}/samples${q}`),
      this.compareId ? get(`/api/sessions/${this.compareId}/samples${q}`) : Promise.resolve(null),
    ]);
    if (seq !== this.zoomSeq) return;
    await this.draw(main, compare);
  }
}

