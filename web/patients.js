// The Patients page: the list (pseudonymous code, affected side, diagnosis, last session),
// search, create, edit, and delete (a patient with recorded sessions is refused: 409).

import { ApiError, del, get, patch, post, query } from "./api.js";
import { clearErrors, showErrors, showGeneral } from "./errors.js";
import { deleteQuestion, deleteRefusal, rememberPatient } from "./patient-choice.js";
import { $, $$, debounce, el, fmtDate, isNumberInput, readInput } from "./util.js";
import { endingWord, sideWords } from "./vocabulary.js";


export class PatientsView {
  constructor({ notify }) {
    this.notify = notify;
    this.items = [];
    this.editing = null; // the patient being edited, or null for a new one
    this.seq = 0;
    this.onChanged = () => {};
  }

  bind() {
    $("#patient-search").addEventListener("input", debounce(() => this.load(), 250));
    $("#btn-add-patient").addEventListener("click", () => this.edit(null));
    $("#btn-cancel-patient").addEventListener("click", () => this.closeForm());
    $("#patient-form").addEventListener("submit", (ev) => {
      ev.preventDefault();
      this.save();
    });
  }

  async show() {
    await this.load();
  }

  async load() {
    const seq = ++this.seq;
    const search = $("#patient-search").value.trim();
    const list = await get(`/api/subjects${query({ search, limit: 1000 })}`);
    if (seq !== this.seq) return;
    this.items = list;
    this.render();
  }

  render() {
    const body = $("#patients-table tbody");
    body.replaceChildren();
    if (!this.items.length) body.append(el("tr", {}, el("td", { colspan: 5, class: "empty", text: "No patient matches." })));
    for (const s of this.items) {
      const last = s.last_session
        ? el("a", { href: `#/session/${s.last_session.id}`, text: `${fmtDate(s.last_session.started_at).slice(0, 16)} · ${endingWord(s.last_session.status, { short: true })}` })
        : "none yet";
      const actions = el(
        "td",
        { class: "actions" },
        el("a", { href: "#/run", "data-run": s.id, text: "Run", onclick: () => rememberPatient(s.id) }),
        el("a", { href: `#/progress/${s.id}`, text: "Progress" }),
        el("button", { type: "button", class: "btn-small", text: "Edit", onclick: () => this.edit(s) }),
        el("button", { type: "button", class: "btn-small", text: "Delete…", onclick: () => this.remove(s) }),
      );
      body.append(
        el(
          "tr",
          { "data-patient": s.id },
          el("td", { text: s.code }),
          el("td", { text: s.affected_side ? sideWords(s.affected_side) : "—" }),
          el("td", { text: s.diagnosis || "—" }),
          el("td", {}, last),
          actions,
        ),
      );
    }
    $("#patients-count").textContent = `${this.items.length} patient${this.items.length === 1 ? "" : "s"}`;
    const open = this.items.find((x) => x.id === this.confirmingId);
    if (open) this.remove(open, { focus: false });
    else this.confirmingId = null;
  }

  edit(s) {
    this.editing = s;
    const form = $("#patient-form");
    clearErrors(form, "data-ferror-for");
    $("#patient-form-h").textContent = s ? `Edit ${s.code}` : "New patient";
    for (const input of $$("[data-fpath]", form)) {
      const v = s ? s[input.dataset.fpath] : { body_mass_kg: 70, height_m: 1.75 }[input.dataset.fpath];
      input.value = v === null || v === undefined ? "" : String(v);
    }
    form.hidden = false;
    $("#pf-code").focus();
  }

  // Hides the form. A focus inside it goes to "New patient…", above the list: left on a
  // hidden field, the next Tab would go on from there through every row of the list.
  closeForm() {
    const form = $("#patient-form");
    const hadFocus = form.contains(document.activeElement);
    form.hidden = true;
    if (hadFocus) $("#btn-add-patient").focus();
  }

  async save() {
    const form = $("#patient-form");
    clearErrors(form, "data-ferror-for");
    const body = {};
    for (const input of $$("[data-fpath]", form)) {
      const v = isNumberInput(input) ? readInput(input) : input.value;
      if (v !== undefined && !(this.editing === null && v === "")) body[input.dataset.fpath] = v;
    }
    try {
      const saved = this.editing ? await patch(`/api/subjects/${this.editing.id}`, body) : await post("/api/subjects", body);
      this.closeForm();
      this.notify(`Patient ${saved.code} ${this.editing ? "saved" : "created"}.`);
      await this.load();
      this.onChanged(saved);
    } catch (err) {
      if (err instanceof ApiError && err.fieldErrors.length) {
        const errors = err.fieldErrors.map((d) => ({ field: String((d.loc || []).slice(-1)[0]), msg: d.msg }));
        showErrors(form, errors, { attr: "data-ferror-for", pathAttr: "data-fpath" });
      } else {
        showGeneral(form, `Not saved: ${err.message}`, "data-ferror-for");
      }
    }
  }

  async remove(s, { focus = true } = {}) {
    // Asked in the page: a browser dialog would block the page's script, E-STOP included.
    this.closeForm();
    this.confirmingId = s.id; // kept open when the list is drawn again meanwhile
    const row = $(`#patients-table tr[data-patient="${s.id}"] td.actions`);
    const cancel = () => {
      this.confirmingId = null;
      this.render();
    };
    const confirm = el(
      "span",
      { class: "confirm-inline" },
      `${deleteQuestion(s)} `,
      el("button", { type: "button", class: "btn-danger", text: "Delete", onclick: () => this.confirmRemove(s) }),
      el("button", { type: "button", class: "btn-small", text: "Cancel", onclick: cancel }),
    );
    row.replaceChildren(confirm);
    if (focus) confirm.querySelector(".btn-small").focus();
  }

  async confirmRemove(s) {
    this.confirmingId = null;
    try {
      await del(`/api/subjects/${s.id}`);
      this.notify(`Patient ${s.code} deleted.`);
      await this.load();
      this.onChanged(null);
    } catch (err) {
      this.notify(deleteRefusal(s, err), { kind: "warn", sticky: true });
      this.render();
    }
  }
}
