// A patient's progress across sessions (#/progress/ID): range of motion reached, tracking
// error and assistance torque, plotted over dates (the controller's gains at the end of
// each session folded under "Engineering"), and the measures other parts add
// (`extra_series`: the pendulum test's passive dynamics), each in its own plot under
// "Passive dynamics". The progress report (PDF) covers the chosen date range.

import { get, query } from "./api.js";
import { drawSeries } from "./plots.js";
import { $, el, fmtDate, isNum } from "./util.js";
import { endingWord, exerciseName, sideWords } from "./vocabulary.js";

const PANELS = [
  { title: "Range of motion reached (°)", keys: ["rom_deg"] },
  { title: "Tracking error, RMSE (°)", keys: ["rmse_deg"] },
  { title: "Assistance torque (N·m)", keys: ["peak_torque_nm", "mean_torque_nm"] },
  { title: "Gains at the end of each session", keys: ["final_kp", "final_ki", "final_kd"], engineering: true },
];

export class ProgressView {
  constructor({ notify }) {
    this.notify = notify;
    this.id = null;
  }

  bind() {
    $("#progress-range").addEventListener("submit", (ev) => {
      ev.preventDefault();
      if (this.id !== null) this.show(this.id);
    });
  }

  range() {
    const since = $("#progress-since").value;
    const until = $("#progress-until").value;
    // `until` is exclusive on the server: include the whole last day.
    const next = until ? new Date(new Date(`${until}T00:00:00`).getTime() + 86_400_000) : null;
    return { since: since ? `${since}T00:00:00` : "", until: next ? `${next.toISOString().slice(0, 10)}T00:00:00` : "" };
  }

  async show(id) {
    if (Number(id) !== this.id) {
      $("#progress-since").value = "";
      $("#progress-until").value = "";
    }
    this.id = Number(id);
    const range = this.range();
    const data = await get(`/api/subjects/${this.id}/progress${query(range)}`);
    if (Number(id) !== this.id) return;
    const s = data.subject;
    $("#progress-h").textContent = `Progress of ${s.code}`;
    $("#progress-patient").textContent = [s.affected_side && sideWords(s.affected_side), s.diagnosis].filter(Boolean).join(" · ");
    $("#progress-pdf").href = `/api/subjects/${this.id}/progress.pdf${query(range)}`;
    $("#progress-pdf").setAttribute("download", `progress-${s.code}.pdf`);
    const labels = Object.fromEntries(data.series.map((x) => [x.key, `${x.label} (${x.unit})`]));
    const points = data.points;
    $("#progress-empty").hidden = points.length > 0;
    const plots = $("#progress-plots");
    plots.replaceChildren();
    // Exercises only (a pendulum test's measures are the passive dynamics below); a session
    // that did not complete is drawn as a cross, its ending named on hover.
    const done = points.filter((p) => p.exercise !== false);
    const seriesOf = (panel) =>
      panel.keys.map((key) => ({
        name: labels[key] || key,
        x: done.map((p) => p.started_at),
        y: done.map((p) => p[key]),
        text: done.map((p) => endingWord(p.status)),
        marker: { symbol: done.map((p) => (p.status === "completed" ? "circle" : "x")), size: 8 },
      }));
    for (const panel of PANELS) {
      const node = el("div", { class: "plot", "data-testid": `progress-${panel.keys[0]}` });
      if (!panel.engineering) {
        plots.append(node);
        drawSeries(node, seriesOf(panel), panel.title);
        continue;
      }
      // An engineer's panel: drawn once opened (a plot drawn folded away has no width).
      const folded = el("details", { "data-testid": "progress-engineering" }, el("summary", { text: `Engineering: ${panel.title.toLowerCase()}` }), node);
      folded.addEventListener("toggle", () => {
        if (folded.open) drawSeries(node, seriesOf(panel), panel.title);
      });
      plots.append(folded);
    }
    this.renderExtra(data.extra_series || []);
    this.renderTable(points);
  }

  /** Measures added by other parts (the pendulum test): one plot each. */
  renderExtra(extra) {
    const box = $("#progress-extra-plots");
    box.replaceChildren();
    $("#progress-extra-empty").hidden = extra.length > 0;
    for (const s of extra) {
      const node = el("div", { class: "plot", "data-testid": `progress-extra-${s.key}` });
      box.append(node);
      // An identified value with its 95 % interval (from the test's fit).
      const errors = s.points.some((p) => isNum(p.half_width_95)) ? s.points.map((p) => p.half_width_95) : null;
      const series = { name: s.label, x: s.points.map((p) => p.started_at), y: s.points.map((p) => p.value), errors };
      drawSeries(node, [series], s.unit ? `${s.label} (${s.unit})` : s.label);
    }
  }

  renderTable(points) {
    const body = $("#progress-table tbody");
    body.replaceChildren();
    if (!points.length) body.append(el("tr", {}, el("td", { colspan: 8, class: "empty", text: "No session in this range." })));
    for (const p of [...points].reverse()) {
      body.append(
        el(
          "tr",
          { "data-session": p.session_id },
          el("td", {}, el("a", { href: `#/session/${p.session_id}`, text: `#${p.session_id}` })),
          el("td", { text: fmtDate(p.started_at).slice(0, 16) }),
          el("td", { text: p.protocol || exerciseName(p.trajectory_kind) }),
          el("td", { text: endingWord(p.status, { short: true }) }),
          el("td", { text: isNum(p.rom_deg) ? `${p.rom_deg.toFixed(0)}°` : "—" }),
          el("td", { text: isNum(p.rmse_deg) ? `${p.rmse_deg.toFixed(1)}°` : "—" }),
          el("td", { text: p.borg_cr10 ?? "—" }),
          el("td", { text: p.pain_nrs ?? "—" }),
        ),
      );
    }
  }
}
