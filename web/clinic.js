// The clinic database indicator in the safety bar, and the device filter of the station's history.
//
// `GET /api/clinic` every 5 s: hidden when no clinic database is configured; on a device,
// what is still to send ("clinic: 2 to send", "clinic offline: 2 to send", with the reason
// as its tooltip); on the clinic station, "clinic station · N devices", and a Device
// filter is added to the history filters (its value is sent as `device_id`).

import { get } from "./api.js";
import { $, el } from "./util.js";

const POLL_MS = 5000;

function label(s) {
  if (s.mode === "station") return `clinic station · ${s.devices ?? 0} device${s.devices === 1 ? "" : "s"}`;
  const n = s.pending_total ?? 0;
  const pending = n ? `${n} to send` : "up to date";
  if (s.state === "offline") return `clinic offline: ${pending}`;
  if (s.state === "error") return `clinic refused: ${pending}`;
  return `clinic: ${pending}`;
}

async function addDeviceFilter() {
  if ($("#f-device")) return;
  const devices = await get("/api/clinic/devices");
  const select = el("select", { id: "f-device", "data-testid": "filter-device" }, el("option", { value: "", text: "all" }));
  for (const d of devices) select.append(el("option", { value: d.device_id, text: `${d.device_id.slice(0, 8)} (${d.sessions})` }));
  select.addEventListener("change", () => $("#btn-refresh-history").click());
  const field = el("div", { class: "field" }, el("label", { for: "f-device", text: "Device" }), select);
  $("#btn-refresh-history").before(field);
}

async function poll() {
  const pill = $("#bar-clinic");
  try {
    const s = await get("/api/clinic");
    pill.hidden = !s.configured;
    pill.textContent = label(s);
    pill.title = s.last_error ? `last problem: ${s.last_error}` : s.target || "";
    pill.dataset.state = s.state;
    pill.classList.toggle("state-stopping", s.state === "offline" || s.state === "error");
    if (s.mode === "station") await addDeviceFilter();
  } catch {
    pill.hidden = true; // an older server, or no token yet: nothing to show
  }
}

export function startClinicIndicator() {
  poll();
  setInterval(poll, POLL_MS);
}
