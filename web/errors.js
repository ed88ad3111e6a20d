// Show the server's validation errors next to the inputs they name.
//
// A 422 answers {"detail": [{"loc": ["body", "trajectory", "amplitude_rad"], "msg": ...}]}.
// Inputs carry data-path="trajectory.amplitude_rad"; error slots carry
// data-error-for="<path>" (a field, a section such as "trajectory", or "_general").

import { $$, boundsInUnit } from "./util.js";

const LOC_ROOTS = new Set(["body", "query", "path"]);

/** Dotted path of a `loc` list without its "body"/"query" root. */
export function locPath(loc) {
  const parts = (Array.isArray(loc) ? loc : [loc]).map(String);
  while (parts.length && LOC_ROOTS.has(parts[0])) parts.shift();
  return parts;
}

export function clearErrors(root, attr = "data-error-for") {
  for (const slot of $$(`[${attr}]`, root)) {
    slot.textContent = "";
    slot.classList.remove("shown");
  }
  for (const input of $$("[aria-invalid]", root)) input.removeAttribute("aria-invalid");
}

/**
 * Find where to show an error for `parts` (a path split in elements). Order:
 * the exact input; an input of the same section whose path ends with the last element
 * (pydantic may insert union tags such as "sine" in the middle); the deepest section
 * slot that is a prefix of the path; the general slot.
 */
function locate(root, parts, attr, pathAttr) {
  const path = parts.join(".");
  const inputs = $$(`[${pathAttr}]`, root).filter((i) => !i.closest("[hidden]"));
  let input = inputs.find((i) => i.getAttribute(pathAttr) === path);
  if (!input && parts.length > 1) {
    const last = parts[parts.length - 1];
    const elements = new Set(inputs.flatMap((i) => i.getAttribute(pathAttr).split(".").slice(0, -1)));
    // Intermediate names that are sections of the form must match too (so that
    // "controller.adaptation.kp" never falls on "controller.kp"); others (pydantic's
    // union tags) are skipped.
    const sections = parts.slice(1, -1).filter((s) => elements.has(s));
    input = inputs.find((i) => {
      const p = i.getAttribute(pathAttr).split(".");
      return p[0] === parts[0] && p[p.length - 1] === last && sections.every((s) => p.includes(s))
        && p.slice(1, -1).every((s) => sections.includes(s));
    });
  }
  if (!input && parts.length === 1) {
    input = inputs.find((i) => i.getAttribute(pathAttr).split(".").pop() === parts[0] && !i.getAttribute(pathAttr).includes("."));
  }
  if (input) {
    const slot = root.querySelector(`[${attr}="${CSS.escape(input.getAttribute(pathAttr))}"]`);
    if (slot) return { input, slot };
  }
  for (let n = parts.length; n > 0; n -= 1) {
    const slot = root.querySelector(`[${attr}="${CSS.escape(parts.slice(0, n).join("."))}"]`);
    if (slot) return { input, slot };
  }
  return { input, slot: root.querySelector(`[${attr}="_general"]`) };
}

/**
 * Show errors ([{loc, msg}] or [{field, reason}]) in `root`. Returns the first
 * invalid input (for focusing), if any.
 */
export function showErrors(root, errors, { attr = "data-error-for", pathAttr = "data-path", prefix = [] } = {}) {
  let first = null;
  for (const err of errors) {
    let parts = err.loc !== undefined ? locPath(err.loc) : String(err.field || "").split(".").filter(Boolean);
    if (prefix.length && parts[0] !== prefix[0]) parts = [...prefix, ...parts];
    const { input, slot } = locate(root, parts, attr, pathAttr);
    const msg = boundsInUnit(input, err.ctx) || err.msg || err.reason || "invalid";
    if (input) {
      input.setAttribute("aria-invalid", "true");
      if (!first) first = input;
    }
    if (slot) {
      const named = !input && parts.length ? `${parts.join(".")}: ` : "";
      const text = `${named}${msg}`;
      const shown = slot.textContent ? slot.textContent.split("; ") : [];
      if (!shown.includes(text)) slot.textContent = [...shown, text].join("; "); // the preview's and the start's alike
      slot.classList.add("shown");
    }
  }
  return first;
}

/** Show a plain message in the general slot. */
export function showGeneral(root, message, attr = "data-error-for") {
  const slot = root.querySelector(`[${attr}="_general"]`);
  if (slot) {
    slot.textContent = message;
    slot.classList.toggle("shown", Boolean(message));
  }
}
