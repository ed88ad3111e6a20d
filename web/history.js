// Review: the history table (filters by patient, outcome and law; a row opens the session).

import { get, query } from "./api.js";
import { exerciseName } from "./vocabulary.js";
import { $, el, fmtDate, fmtDeg, fmtDuration } from "./util.js";

const PAGE = 50;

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

  async show() {
    await this.load();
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
        el("td", { text: s.config?.protocol?.name || exerciseName(s.trajectory_kind) }),
        el("td", { text: fmtDuration(s.duration_s) }),
        el("td", {}, el("span", { class: `badge status-${s.status}`, text: s.ending?.title || s.status, title: s.ending?.detail || s.reason || "" })),
        el("td", { text: fmtDeg(rmse, 2) }),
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

