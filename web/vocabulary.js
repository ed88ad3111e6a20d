// The words the server defines (GET /api/vocabulary, from sessions/wording.py): how a
// session ended, the live state, the control laws, the exercises, the affected sides.
// The page defines none of them; it loads them once, before any view is shown
// (`loadVocabulary`, the page's first request), and reads them when it writes a label.

import { get } from "./api.js";

const words = { endings: {}, live_states: {}, laws: {}, exercises: {}, sides: {} };

export async function loadVocabulary() {
  Object.assign(words, await get("/api/vocabulary"));
  labelPage();
}

/** An exercise kind in words; the kind itself when the server has no word for it. */
export const exerciseName = (kind) => words.exercises[kind] || kind || "—";

/** A session status as a title or, `short`, in a word or two. */
export const endingWord = (status, { short = false } = {}) => words.endings[status]?.[short ? "short" : "title"] || status;

/** The control service's state as the safety bar shows it. */
export const liveStateWord = (state) => words.live_states[state] || state;

/** A control law's name or, `short`, its letters. */
export const lawName = (kind, { short = false } = {}) => words.laws[kind]?.[short ? "short" : "title"] || kind;

/** A patient's affected side in words. */
export const sideWords = (side) => words.sides[side] ?? side;

/** Fill a select's options' labels with the server's words (`name(value)`), keeping their values. */
function labelOptions(select, name) {
  for (const option of select?.options || []) {
    const word = name(option.value);
    if (word && word !== option.value) option.textContent = word;
  }
}

/** Give a select one option per session status the server names (after its first, "all"). */
function fillStatuses(select) {
  if (!select) return;
  while (select.options.length > 1) select.remove(1);
  for (const status of Object.keys(words.endings)) {
    select.add(new Option(endingWord(status, { short: true }), status));
  }
}

/** The page's selects whose options are the server's words, and what names an exercise kind (`data-exercise`): their labels, once the words are loaded. */
export function labelPage() {
  fillStatuses(document.getElementById("f-status"));
  labelOptions(document.getElementById("traj-kind"), exerciseName);
  labelOptions(document.getElementById("ctl-kind"), lawName);
  labelOptions(document.getElementById("f-controller"), (kind) => lawName(kind, { short: true }));
  for (const id of ["ns-side", "pf-side"]) labelOptions(document.getElementById(id), sideWords);
  for (const node of document.querySelectorAll("[data-exercise]")) node.textContent = exerciseName(node.dataset.exercise);
}
