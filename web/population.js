// The Population page (#/population): a small robustness sweep around one patient, run by
// the server in a worker process of its own, then its histograms and headline answers.
//
// Self-contained: it fills the empty <section data-view="population"> of index.html,
// loads itself when the route is shown, and talks only to the public API
// (/api/sweeps..., /api/subjects; docs/api.md). app.js only routes to it.

import { ApiError, del, get, post } from "./api.js";
import { clearErrors, showErrors, showGeneral } from "./errors.js";
import { loadPlotly } from "./plots.js";
import { $, $$, el, fmt, parseNumber, plotText } from "./util.js";
import { lawName } from "./vocabulary.js";

const POLL_MS = 500;
const LAWS = ["pid", "apid", "psmc", "apsmc"]; // the sweep's laws, in its order
const LAW = (kind) => lawName(kind, { short: true });
const COLOURS = { pid: "#1f77b4", apid: "#ff7f0e", psmc: "#2ca02c", apsmc: "#d62728" };
const TESTS = { tracking: "Tracking", safety: "Safety step", disturbance: "Wearer's push" };
const DISTS = { uniform: ["min", "max"], normal: ["mean", "sigma"], lognormal: ["median", "sigma"], constant: ["value"] };
const DEVICE_DEFAULTS = [
  ["nonideal.actuator_delay_s", "uniform", 0, 0.003],
  ["nonideal.backlash_rad", "uniform", 0, 0.01],
];
const ACTIVE = new Set(["starting", "running", "cancelling"]);

function pct(x) {
  return typeof x === "number" && Number.isFinite(x) ? `${(100 * x).toFixed(1)} %` : "—";
}

class PopulationView {
  constructor(root) {
    this.root = root;
    this.options = null;
    this.current = null; // id of the sweep followed
    this.timer = null;
    this.built = false;
  }

  build() {
    const r = this.root;
    r.replaceChildren(
      el("h1", { id: "pop-h", text: "Population" }),
      el("p", { class: "hint", text: "How each law fares across patients like this one and across devices: the server draws the cases, simulates all four laws on each (tracking, safety step, wearer's push) in a process of its own at the lowest priority, and shows the spread. A session can run meanwhile." }),
      el("p", { class: "field-error form-error", "data-error-for": "_general", role: "alert", "data-testid": "pop-error" }),
      this.formCard(),
      el("section", { class: "card", id: "pop-progress-card", hidden: true },
        el("h2", { text: "Progress" }),
        el("div", { class: "row" },
          el("progress", { id: "pop-progress", max: "1", value: "0", "data-testid": "pop-progress" }),
          el("span", { id: "pop-progress-text", "aria-live": "polite", "data-testid": "pop-progress-text" }),
          el("button", { type: "button", id: "pop-cancel", class: "btn-small", "data-testid": "pop-cancel", text: "Cancel", onclick: () => this.cancel() }))),
      el("section", { class: "card", id: "pop-results", hidden: true, "data-testid": "pop-results" },
        el("h2", { id: "pop-results-h", text: "Results" }),
        el("ul", { id: "pop-answers", "data-testid": "pop-answers" }),
        el("div", { id: "pop-hists", style: "display: grid; grid-template-columns: repeat(auto-fill, minmax(420px, 1fr)); gap: 0.6rem" }),
        el("h3", { text: "The paper's claims in this population" }),
        el("div", { class: "table-wrap" }, el("table", { id: "pop-claims", "data-testid": "pop-claims" })),
        el("h3", { text: "Downloads" }),
        el("p", { id: "pop-files", "data-testid": "pop-files" })),
      el("section", { class: "card" },
        el("h2", { text: "Earlier sweeps" }),
        el("div", { class: "table-wrap" }, el("table", { id: "pop-list", "data-testid": "pop-list" }))),
    );
    this.built = true;
  }

  formCard() {
    const law = (k) => el("label", { class: "switch" }, el("input", { type: "checkbox", value: k, checked: true, "data-law": k }), LAW(k));
    const test = (k) => el("label", { class: "switch" }, el("input", { type: "checkbox", value: k, checked: true, "data-test": k }), TESTS[k]);
    return el("form", { class: "card", id: "pop-form", "aria-labelledby": "pop-form-h", onsubmit: (ev) => { ev.preventDefault(); this.run(); } },
      el("h2", { id: "pop-form-h", text: "Sweep" }),
      el("div", { class: "grid3" },
        el("div", { class: "field" }, el("label", { for: "pop-subject", text: "Patient" }),
          el("select", { id: "pop-subject", "data-path": "subjects", "data-testid": "pop-subject" }),
          el("div", { class: "field-error", "data-error-for": "subjects" })),
        el("div", { class: "field" }, el("label", { for: "pop-spread", text: "Spread of the patient's plant (± %)" }),
          el("input", { id: "pop-spread", type: "text", inputmode: "decimal", autocomplete: "off", value: "20", "data-testid": "pop-spread" })),
        el("div", { class: "field" }, el("label", { for: "pop-cases", text: "Cases" }),
          el("input", { id: "pop-cases", type: "text", inputmode: "numeric", autocomplete: "off", value: "200", "data-path": "sweep.cases", "data-testid": "pop-cases" }),
          el("div", { class: "field-error", "data-error-for": "sweep.cases" })),
        el("div", { class: "field" }, el("label", { for: "pop-seed", text: "Seed" }),
          el("input", { id: "pop-seed", type: "text", inputmode: "numeric", autocomplete: "off", value: "1", "data-path": "sweep.seed" }),
          el("div", { class: "field-error", "data-error-for": "sweep.seed" }))),
      el("div", { class: "row", "data-path": "sweep.laws" }, el("span", { class: "hint", text: "Laws:" }), ...LAWS.map(law)),
      el("div", { class: "field-error", "data-error-for": "sweep.laws" }),
      el("div", { class: "row", "data-path": "sweep.tests" }, el("span", { class: "hint", text: "Tests:" }), ...Object.keys(TESTS).map(test)),
      el("div", { class: "field-error", "data-error-for": "sweep.tests" }),
      el("h3", { text: "Other distributions (device, gains, trajectory)" }),
      el("div", { id: "pop-params", "data-testid": "pop-params" }),
      el("div", { class: "field-error", "data-error-for": "parameters" }),
      el("div", { class: "field-error", "data-error-for": "sweep" }),
      el("div", { class: "row" },
        el("button", { type: "button", class: "btn-small", "data-testid": "pop-add", text: "Add a distribution", onclick: () => this.addParam() }),
        el("button", { type: "submit", id: "pop-run", "data-testid": "pop-run", text: "Run sweep" })));
  }

  addParam(name, dist = "uniform", a = "", b = "") {
    const known = this.options?.parameters?.default || {};
    const names = Object.keys(known).filter((n) => !n.startsWith("plant."));
    const label = (n) => known[n]?.label || n;
    const pick = el("select", { class: "pop-pname", "aria-label": "Parameter" }, ...names.map((n) => el("option", { value: n }, label(n))));
    pick.value = name || names[0] || "";
    const kind = el("select", { class: "pop-pdist", "aria-label": "Distribution" }, ...Object.keys(DISTS).map((d) => el("option", { value: d }, d)));
    kind.value = dist;
    const a1 = el("input", { type: "text", inputmode: "decimal", autocomplete: "off", class: "pop-pa", value: String(a) });
    const b1 = el("input", { type: "text", inputmode: "decimal", autocomplete: "off", class: "pop-pb", value: String(b) });
    const la = el("span", { class: "hint" });
    const lb = el("span", { class: "hint" });
    const slot = el("div", { class: "field-error" });
    const sync = () => {
      const [ka, kb] = DISTS[kind.value];
      la.textContent = ka;
      lb.textContent = kb || "";
      b1.hidden = !kb;
      const path = `parameters.${pick.value}`;
      pick.setAttribute("data-path", path);
      slot.setAttribute("data-error-for", path);
      a1.setAttribute("aria-label", `${label(pick.value)} ${ka}`);
      b1.setAttribute("aria-label", `${label(pick.value)} ${kb || ""}`);
    };
    pick.addEventListener("change", sync);
    kind.addEventListener("change", sync);
    const row = el("div", { class: "pop-param" },
      el("div", { class: "row" }, pick, kind, la, a1, lb, b1,
        el("button", { type: "button", class: "btn-small", text: "Remove", onclick: () => row.remove() })),
      slot);
    sync();
    $("#pop-params", this.root).append(row);
  }

  async show() {
    if (!this.built) this.build();
    const form = $("#pop-form", this.root);
    clearErrors(this.root);
    try {
      this.options = await get("/api/sweeps/options");
      form.hidden = false;
    } catch (err) {
      form.hidden = true;
      showGeneral(this.root, err instanceof ApiError && err.status === 503 ? `Sweeps are not available here: ${err.message}` : `Could not load: ${err.message}`);
    }
    if (this.options && !$$(".pop-param", this.root).length) {
      for (const [n, d, a, b] of DEVICE_DEFAULTS) this.addParam(n, d, a, b);
    }
    await this.loadSubjects();
    const sweeps = await this.loadList();
    const active = sweeps.find((s) => ACTIVE.has(s.state));
    if (active) this.follow(active.id);
  }

  async loadSubjects() {
    const select = $("#pop-subject", this.root);
    const keep = select.value;
    let stored = [];
    try {
      stored = await get("/api/subjects?limit=1000");
    } catch {
      /* the presets are still offered */
    }
    select.replaceChildren(
      el("option", { value: "around:A" }, "Subject A (paper)"),
      el("option", { value: "around:B" }, "Subject B (paper)"),
      ...stored.map((s) => el("option", { value: `id:${s.id}`, dataset: { code: s.code } }, `${s.code} (stored)`)),
    );
    if (keep && [...select.options].some((o) => o.value === keep)) select.value = keep;
  }

  body() {
    const num = (sel) => parseNumber($(sel, this.root).value) ?? NaN;
    const cases = num("#pop-cases");
    const [how, key] = $("#pop-subject", this.root).value.split(":");
    const option = $("#pop-subject", this.root).selectedOptions[0];
    const name = how === "around" ? key : option?.dataset.code || `subject-${key}`;
    const population = how === "around" ? { around: key } : { subject_id: Number(key) };
    population.spread = num("#pop-spread") / 100;
    const parameters = {};
    for (const row of $$(".pop-param", this.root)) {
      const kind = $(".pop-pdist", row).value;
      const [ka, kb] = DISTS[kind];
      const spec = { dist: kind, [ka]: parseNumber($(".pop-pa", row).value) ?? NaN };
      if (kb) spec[kb] = parseNumber($(".pop-pb", row).value) ?? NaN;
      parameters[$(".pop-pname", row).value] = spec;
    }
    return {
      sweep: {
        cases,
        seed: num("#pop-seed"),
        chunk_size: Math.max(5, Math.min(50, Math.ceil(cases / 10) || 5)),
        laws: $$("[data-law]", this.root).filter((i) => i.checked).map((i) => i.value),
        tests: $$("[data-test]", this.root).filter((i) => i.checked).map((i) => i.value),
      },
      subjects: { [name]: population },
      parameters,
    };
  }

  async run() {
    clearErrors(this.root);
    const btn = $("#pop-run", this.root);
    btn.disabled = true;
    try {
      const sweep = await post("/api/sweeps", this.body());
      $("#pop-results", this.root).hidden = true;
      this.follow(sweep.id);
    } catch (err) {
      if (err instanceof ApiError && err.fieldErrors.length) showErrors(this.root, err.fieldErrors);
      else showGeneral(this.root, err.message);
    } finally {
      btn.disabled = false;
    }
  }

  follow(id) {
    this.current = id;
    clearTimeout(this.timer);
    this.poll();
  }

  async poll() {
    const id = this.current;
    let s;
    try {
      s = await get(`/api/sweeps/${id}`);
    } catch (err) {
      showGeneral(this.root, `Lost the sweep's progress: ${err.message}`);
      return;
    }
    if (id !== this.current) return;
    const card = $("#pop-progress-card", this.root);
    card.hidden = false;
    const bar = $("#pop-progress", this.root);
    bar.max = s.total || 1;
    bar.value = s.done || 0;
    const of = s.total ? `${s.done} of ${s.total} chunks` : "";
    $("#pop-progress-text", this.root).textContent = `Sweep ${id}: ${s.state}${of ? `, ${of}` : ""}${s.error ? ` — ${s.error}` : ""}`;
    $("#pop-cancel", this.root).hidden = !ACTIVE.has(s.state);
    if (ACTIVE.has(s.state)) {
      this.timer = setTimeout(() => this.poll(), POLL_MS);
      return;
    }
    await this.loadList();
    if (s.state === "done") await this.showResults(id);
  }

  async cancel() {
    if (this.current === null) return;
    try {
      await post(`/api/sweeps/${this.current}/cancel`);
    } catch (err) {
      showGeneral(this.root, err.message);
    }
  }

  async loadList() {
    let sweeps = [];
    try {
      sweeps = await get("/api/sweeps");
    } catch {
      return [];
    }
    const rows = sweeps.map((s) => el("tr", {},
      el("td", { text: String(s.id) }),
      el("td", {}, el("span", { class: "badge", text: s.state })),
      el("td", { text: (s.request.populations || []).join(", ") }),
      el("td", { text: String(s.request.cases ?? "—") }),
      el("td", { text: s.started_at ? new Date(s.started_at * 1000).toLocaleString() : "—" }),
      el("td", {},
        s.state === "done" ? el("button", { type: "button", class: "btn-small", text: "Show", onclick: () => this.showResults(s.id) }) : null,
        ACTIVE.has(s.state) ? null : el("button", { type: "button", class: "btn-small", text: "Delete", onclick: () => this.remove(s.id) }))));
    $("#pop-list", this.root).replaceChildren(
      el("thead", {}, el("tr", {}, ...["Sweep", "State", "Population", "Cases", "Started", ""].map((h) => el("th", { scope: "col", text: h })))),
      el("tbody", {}, ...(rows.length ? rows : [el("tr", {}, el("td", { colspan: "6", class: "empty", text: "No sweeps yet." }))])));
    return sweeps;
  }

  async remove(id) {
    try {
      await del(`/api/sweeps/${id}`);
    } catch (err) {
      showGeneral(this.root, err.message);
    }
    if (id === this.current) $("#pop-results", this.root).hidden = true;
    await this.loadList();
  }

  async showResults(id) {
    const res = await get(`/api/sweeps/${id}/results`);
    const card = $("#pop-results", this.root);
    $("#pop-results-h", this.root).textContent = `Results of sweep ${id}`;
    this.answers(res.summary);
    this.claims(res.summary);
    this.histograms(res.values);
    $("#pop-files", this.root).replaceChildren(...res.files.map((f) =>
      el("a", { class: "btn-link", href: `/api/sweeps/${id}/files/${encodeURIComponent(f)}`, download: f, style: "margin: 0 0.4rem 0.4rem 0" }, f)));
    card.hidden = false;
  }

  answers(summary) {
    const items = [];
    for (const [pop, row] of Object.entries(summary.p_beats || {})) {
      items.push(`${pop}: APSMC beats PSMC in ${pct(row.apsmc_beats_psmc)} of the cases, APID beats PID in ${pct(row.apid_beats_pid)}.`);
      const laws = summary.by_law?.[pop] || {};
      const medians = Object.entries(laws).filter(([, v]) => v.rmse_rad).map(([k, v]) => `${LAW(k)} ${fmt(v.rmse_rad.median, 4)}`);
      if (medians.length) items.push(`${pop}: median tracking RMSE (rad): ${medians.join(", ")}.`);
    }
    const trips = Object.entries(summary.trip_fraction_any || {}).map(([t, v]) => `${TESTS[t] || t} ${pct(v)}`);
    if (trips.length) items.push(`A safe stop tripped in: ${trips.join(", ")} of the runs.`);
    const t2 = summary.table_ii;
    if (t2?.evaluated) items.push(`Table II's ranking appears in ${pct(t2.ranking)} of the cases, its magnitudes in ${pct(t2.magnitude)}.`);
    $("#pop-answers", this.root).replaceChildren(...items.map((t) => el("li", { text: t })));
  }

  claims(summary) {
    const rows = (summary.claims || []).map((c) => el("tr", {},
      el("td", { text: c.statement }), el("td", { text: c.source || "" }),
      el("td", { text: c.share === null || c.share === undefined ? "not evaluated" : pct(c.share) })));
    $("#pop-claims", this.root).replaceChildren(
      el("thead", {}, el("tr", {}, ...["Claim", "Source", "Holds in"].map((h) => el("th", { scope: "col", text: h })))),
      el("tbody", {}, ...rows));
  }

  async histograms(values) {
    const ready = await loadPlotly();
    const box = $("#pop-hists", this.root);
    box.replaceChildren();
    for (const [metric, m] of Object.entries(values.metrics || {})) {
      const node = el("div", { class: "plot", style: "height: 260px", "data-testid": `pop-hist-${metric}`, role: "figure", "aria-label": `Histogram of ${m.label} per law` });
      box.append(node);
      if (!ready) {
        node.textContent = "Plot library not available (the server should serve /vendor/plotly.min.js).";
        continue;
      }
      const several = values.populations.length > 1;
      const traces = [];
      for (const pop of values.populations) {
        for (const law of values.laws) {
          const x = (m.values[pop]?.[law] || []).filter((v) => v !== null);
          traces.push({ type: "histogram", x, name: plotText(several ? `${pop} ${LAW(law)}` : LAW(law)), opacity: 0.55, marker: { color: COLOURS[law] } });
        }
      }
      const layout = { barmode: "overlay", margin: { l: 50, r: 10, t: 10, b: 45 }, xaxis: { title: { text: m.label } }, yaxis: { title: { text: "cases" } } };
      window.Plotly.react(node, traces, layout, { displaylogo: false, responsive: true });
    }
  }
}

const section = document.querySelector('[data-view="population"]');
if (section) {
  const view = new PopulationView(section);
  const onRoute = () => {
    if (location.hash.replace(/^#\/?/, "").split("/")[0] === "population") {
      view.show().catch((err) => showGeneral(section, `Could not load: ${err.message}`));
    }
  };
  window.addEventListener("hashchange", onRoute);
  onRoute();
}
