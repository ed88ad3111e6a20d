// The Device page: the device profile (motor, firmware table, calibration), zeroing the
// motor at a known pose, and the read-only hardware check with its live readings.

import { api, get, post } from "./api.js";
import { clearErrors, showErrors, showGeneral } from "./errors.js";
import { $, el, fmt, fmtAngle, fmtAngleRad, fmtDeg, parseNumber, readInput } from "./util.js";

const CHECK_POLL_MS = 200;

export class DeviceView {
  constructor({ notify }) {
    this.notify = notify;
    this.device = null;
    this.polling = null;
  }

  bind() {
    $("#dev-model").addEventListener("change", () => this.fillFirmware($("#dev-model").value));
    $("#btn-dev-save").addEventListener("click", () => this.save());
    $("#btn-dev-zero").addEventListener("click", () => this.zero());
    $("#btn-dev-check").addEventListener("click", () => this.check());
  }

  async show() {
    this.device = await get("/api/device");
    const d = this.device;
    const p = d.profile;
    $("#dev-backend").textContent = d.backend;
    const hardware = d.backend === "can" || d.backend === "can-emulated";
    $("#dev-no-motor").hidden = hardware;
    for (const b of [$("#btn-dev-zero"), $("#btn-dev-check")]) b.disabled = !hardware;
    const model = $("#dev-model");
    model.replaceChildren(...Object.keys(d.models).map((m) => el("option", { value: m }, m)));
    model.value = p.motor_model;
    this.fillFirmware(p.motor_model, p.firmware);
    $("#dev-motor-id").value = p.motor_id;
    $("#dev-offset").value = p.angle_offset_rad; // kept whole: a profile saved again must not move the zero
    $("#dev-offset-words").textContent = `: ${fmtAngle(p.angle_offset_rad)}`;
    $("#dev-direction").value = String(p.direction);
    $("#dev-scale").value = p.torque_scale;
    $("#dev-capacity").textContent = `${fmt(d.torque_capacity_nm, 3)} N m at the joint`;
    $("#dev-zeroed").textContent = p.zeroed_at ? `last zeroed ${p.zeroed_at}` : "never zeroed here";
  }

  fillFirmware(model, selected) {
    const tables = this.device?.models?.[model] || ["current"];
    const fw = $("#dev-firmware");
    fw.replaceChildren(...tables.map((t) => el("option", { value: t }, t)));
    fw.value = tables.includes(selected) ? selected : tables[0];
  }

  values() {
    return {
      motor_model: $("#dev-model").value,
      firmware: $("#dev-firmware").value,
      motor_id: parseNumber($("#dev-motor-id").value) ?? NaN,
      angle_offset_rad: parseNumber($("#dev-offset").value) ?? NaN,
      direction: Number.parseInt($("#dev-direction").value, 10),
      torque_scale: parseNumber($("#dev-scale").value) ?? NaN,
    };
  }

  async save() {
    const root = $("#dev-profile");
    clearErrors(root, "data-derr-for");
    try {
      await api("PUT", "/api/device", this.values());
      await this.show();
      this.notify("Device profile saved.");
    } catch (err) {
      this.fail(root, err);
    }
  }

  async zero() {
    const root = $("#dev-zero");
    clearErrors(root, "data-derr-for");
    const pose = readInput($("#dev-pose")) ?? NaN; // degrees of flexion in the field, radians in the request
    const btn = $("#btn-dev-zero");
    btn.disabled = true;
    $("#dev-zero-status").textContent = "Zeroing — hold the leg still (the motor is silent for about a second)…";
    try {
      const out = await post("/api/device/zero", { pose_rad: pose });
      $("#dev-zero-status").textContent = `Zeroed: the motor now reads ${fmtAngleRad(out.angle_rad)} here.`;
      await this.show();
    } catch (err) {
      $("#dev-zero-status").textContent = "";
      this.fail(root, err);
    } finally {
      btn.disabled = false;
    }
  }

  async check() {
    const root = $("#dev-check");
    clearErrors(root, "data-derr-for");
    const seconds = parseNumber($("#dev-check-seconds").value) ?? NaN;
    try {
      await post("/api/device/check", { seconds });
    } catch (err) {
      this.fail(root, err);
      return;
    }
    $("#btn-dev-check").disabled = true;
    clearInterval(this.polling);
    this.polling = setInterval(() => this.poll(), CHECK_POLL_MS);
  }

  async poll() {
    let status;
    try {
      status = await get("/api/device/check");
    } catch {
      return; // the next poll tries again
    }
    this.showReadings(status);
    if (!status.running) {
      clearInterval(this.polling);
      this.polling = null;
      $("#btn-dev-check").disabled = false;
      const end = status.error
        ? `Check failed: ${status.error}`
        : `Check done: ${status.n_readings} readings, motor disabled.`;
      $("#dev-check-status").textContent = end;
    }
  }

  showReadings(status) {
    const latest = status.latest;
    $("#dev-check-status").textContent = status.running ? "Reading (zero torque)…" : "";
    if (!latest) return;
    $("#dev-live-angle").textContent = fmtAngleRad(latest.angle_rad);
    $("#dev-live-velocity").textContent = `${fmtDeg(latest.velocity_rad_s)}/s`;
    $("#dev-live-temp").textContent = latest.temperature_c == null ? "—" : `${fmt(latest.temperature_c, 1)} °C`;
    $("#dev-live-error").textContent = latest.error_code ? `${latest.error_code} (${latest.error})` : "none";
  }

  fail(root, err) {
    const fields = err.fieldErrors || [];
    if (fields.length) showErrors(root, fields, { attr: "data-derr-for", pathAttr: "data-dpath" });
    else showGeneral(root, err.message, "data-derr-for");
  }
}
