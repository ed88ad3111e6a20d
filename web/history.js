// Review: the history table and the session page.

import { get, query } from "./api.js";
import { drawSession, onTimeZoom } from "./plots.js";
import { $, el, fmt, fmtDate, fmtDuration, fmtRad, isNum } from "./util.js";

const PAGE = 50;
const MAX_FULL_WINDOW_S = 120; // 120 000 samples at 1 kHz

export class HistoryView {
  constructor() {
    this.offset = 0;
    this.items = [];
    this.seq = 0;
  }

  bind() {
    for (const id of ["#f-subject", "#f-status", "#f-controller"]) {
      $(id).addEventListener("change", () => this.load());
    }
    $("#btn-refresh-history").addEventListener("click", () => this.load());
    $("#btn-more-history").addEventListener("click", () => this.load(true));
  }

  setSubjects(subjects) {
    const sel = $("#f-subject");
    const keep = sel.value;
    sel.replaceChildren(el("option", { value: "", text: "all" }), ...subjects.map((s) => el("option", { value: s.id, text: s.code })));
    sel.value = subjects.some((s) => String(s.id) === keep) ? keep : "";
  }

  async load(more = false) {
    const seq = ++this.seq;
    if (!more) this.offset = 0;
    const params = {
      subject_id: $("#f-subject").value,
      status: $("#f-status").value,
      controller: $("#f-controller").value,
      device_id: $("#f-device")?.value, // the clinic station's filter (clinic.js)
      limit: PAGE,
      offset: this.offset,
    };
    const res = await get(`/api/sessions${query(params)}`);
    if (seq !== this.seq) return;
    const items = res.items || [];
    this.items = more ? [...this.items, ...items] : items;
    this.offset = this.items.length;
    const total = res.total ?? this.items.length;
    this.render(total);
  }

  render(total) {
    const body = $("#history-table tbody");
    body.replaceChildren();
    if (!this.items.length) {
      body.append(el("tr", {}, el("td", { colspan: 8, class: "empty", text: "No sessions match." })));
    }
    for (const s of this.items) {
      const href = `#/session/${s.id}`;
      const rmse = s.summary?.rmse_rad;
      const tr = el(
        "tr",
        { class: `status-${s.status}`, "data-session": s.id, tabindex: "-1" },
        el("td", {}, el("a", { href, text: `#${s.id}` })),
        el("td", { text: s.subject_code ?? s.subject_id ?? "—" }),
        el("td", { text: fmtDate(s.started_at) }),
        el("td", { text: (s.controller || "—").toUpperCase() }),
        el("td", { text: s.trajectory_kind || "—" }),
        el("td", { text: fmtDuration(s.duration_s) }),
        el("td", {}, el("span", { class: `badge status-${s.status}`, text: s.status, title: s.reason || "" })),
        el("td", { text: isNum(rmse) ? `${rmse.toFixed(4)} rad` : "—" }),
      );
      tr.addEventListener("click", (ev) => {
        if (ev.target.tagName !== "A") location.hash = href;
      });
      body.append(tr);
    }
    $("#history-count").textContent = `${this.items.length} of ${total} session${total === 1 ? "" : "s"}`;
    $("#btn-more-history").hidden = this.items.length >= total;
  }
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
  }

  bind() {
    $("#compare-select").addEventListener("change", () => this.setCompare($("#compare-select").value));
  }

  async show(id) {
    this.id = Number(id);
    this.range = null;
    this.compareId = null;
    this.compareOverview = null;
    this.compareLoaded = null;
    $("#session-h").textContent = `Session #${this.id}`;
    $("#csv-link").href = `/api/sessions/${this.id}/export.csv`;
    $("#csv-link").setAttribute("download", `session-${this.id}.csv`);
    $("#session-summary").replaceChildren();
    $("#session-config").replaceChildren();
    $("#events-table tbody").replaceChildren();
    $("#plot-resolution").textContent = "loading…";
    const [session, events, samples, list] = await Promise.all([
      get(`/api/sessions/${this.id}`),
      get(`/api/sessions/${this.id}/events`),
      get(`/api/sessions/${this.id}/samples?points=2000`),
      get("/api/sessions?limit=200"),
    ]);
    if (this.id !== session.id) return;
    this.session = session;
    this.overview = samples;
    this.renderSummary(session);
    this.renderConfig(session.config || {});
    this.renderEvents(Array.isArray(events) ? events : events.items || []);
    this.renderCompareChoices(list.items || []);
    await this.draw();
  }

  renderSummary(s) {
    const sum = s.summary || {};
    const rows = [
      ["Subject", s.subject_code ?? s.subject_id],
      ["Status", s.status],
      ["Reason", s.reason || "—"],
      ["Controller", (s.controller || "").toUpperCase()],
      ["Trajectory", s.trajectory_kind],
      ["Backend", s.backend],
      ["Started", fmtDate(s.started_at)],
      ["Ended", fmtDate(s.ended_at)],
      ["Duration", fmtDuration(s.duration_s)],
      ["RMSE", fmtRad(sum.rmse_rad, 4)],
      ["Max |error|", fmtRad(sum.max_abs_error_rad, 4)],
      ["Max |torque|", isNum(sum.max_abs_torque_nm) ? `${sum.max_abs_torque_nm.toFixed(2)} N·m` : "—"],
      ["Gain limit time", sum.gain_limit_time_s ? ["kp", "ki", "kd"].map((g) => `${g.toUpperCase()} ${fmt(sum.gain_limit_time_s[g], 2)} s`).join(", ") : "—"],
      ["Samples", sum.n_samples ?? "—"],
    ];
    const t = sum.timing;
    if (t) {
      rows.push(["Loop", `${t.ticks ?? "?"} ticks, ${t.missed_ticks ?? 0} missed, p99 lateness ${fmt(t.lateness_p99_us, 0)} µs, ${fmt(t.achieved_rate_hz, 0)} Hz`]);
    }
    const dl = $("#session-summary");
    dl.replaceChildren();
    for (const [k, v] of rows) {
      dl.append(el("div", { class: k === "Status" ? `status-${s.status}` : "" }, el("dt", { text: k }), el("dd", { text: v ?? "—", "data-testid": `sum-${k.toLowerCase().replace(/[^a-z]+/g, "-")}` })));
    }
  }

  renderConfig(cfg) {
    const box = $("#session-config");
    box.replaceChildren();
    const section = (title, obj) => {
      const dl = el("dl", { class: "kv small" });
      for (const [k, v] of Object.entries(obj)) {
        if (v !== null && typeof v === "object" && !Array.isArray(v)) {
          dl.append(el("div", { class: "nested" }, el("dt", { text: k }), el("dd", {}, section(null, v))));
        } else {
          dl.append(el("div", {}, el("dt", { text: k }), el("dd", { text: Array.isArray(v) ? JSON.stringify(v) : String(v) })));
        }
      }
      const open = ["controller", "trajectory"].includes(title);
      return title ? el("details", { open }, el("summary", { text: title }), dl) : dl;
    };
    for (const [k, v] of Object.entries(cfg)) {
      if (v !== null && typeof v === "object" && !Array.isArray(v)) box.append(section(k, v));
      else box.append(el("p", { class: "kv-line" }, el("strong", { text: `${k}: ` }), String(v)));
    }
    if (!box.childElementCount) box.textContent = "—";
  }

  renderEvents(events) {
    const body = $("#events-table tbody");
    body.replaceChildren();
    if (!events.length) body.append(el("tr", {}, el("td", { colspan: 5, class: "empty", text: "No events." })));
    for (const e of events) {
      const data = e.data && Object.keys(e.data).length ? JSON.stringify(e.data) : "";
      body.append(
        el(
          "tr",
          { class: `event-${e.kind}` },
          el("td", { text: e.tick ?? "" }),
          el("td", { text: fmt(e.t_s, 3) }),
          el("td", {}, el("span", { class: `badge event-${e.kind}`, text: e.kind })),
          el("td", { text: e.reason || "" }),
          el("td", { class: "data", text: data.length > 200 ? `${data.slice(0, 200)}…` : data, title: data }),
        ),
      );
    }
  }

  renderCompareChoices(items) {
    const sel = $("#compare-select");
    sel.replaceChildren(el("option", { value: "", text: "— none —" }));
    for (const s of items) {
      if (s.id === this.id) continue;
      sel.append(el("option", { value: s.id, text: `#${s.id} ${s.subject_code ?? ""} ${(s.controller || "").toUpperCase()} ${s.trajectory_kind || ""} (${s.status})` }));
    }
  }

  async setCompare(id) {
    this.compareId = id ? Number(id) : null;
    this.compareOverview = this.compareId ? await get(`/api/sessions/${this.compareId}/samples?points=2000`) : null;
    await this.zoom(this.range);
  }

  async draw(main = this.overview, compare = this.compareOverview) {
    const node = $("#session-plot");
    await drawSession(node, main, compare, { mainId: this.id, compareId: this.compareId, range: this.range });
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
