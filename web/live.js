// Live telemetry: WS /ws/telemetry with automatic reconnect, and the status displays.

import { get } from "./api.js";
import { $, fmt, fmtRad, isNum } from "./util.js";

const BACKOFF_MIN_MS = 250;
const BACKOFF_MAX_MS = 5000;

/**
 * Keeps one WebSocket to /ws/telemetry open. Calls `onState(msg)` for "state" messages
 * (and for GET /api/status results), `onTiming(msg)` for "timing" messages and
 * `onConnection(connected)` whenever the connection changes.
 */
export class Telemetry {
  constructor({ onState, onTiming, onConnection }) {
    this.onState = onState;
    this.onTiming = onTiming;
    this.onConnection = onConnection;
    this.ws = null;
    this.backoff = BACKOFF_MIN_MS;
    this.timer = null;
    this.connected = false;
    this.everConnected = false;
  }

  url() {
    const proto = location.protocol === "https:" ? "wss:" : "ws:";
    // The token travels in the HttpOnly cookie set by POST /api/login.
    return `${proto}//${location.host}/ws/telemetry`;
  }

  start() {
    this.connect();
    // A sleeping laptop or a dropped network may not close the socket promptly:
    // going offline counts as lost at once.
    window.addEventListener("offline", () => this.lost());
    window.addEventListener("online", () => this.reconnectNow());
  }

  connect() {
    clearTimeout(this.timer);
    let ws;
    try {
      ws = new WebSocket(this.url());
    } catch {
      this.scheduleReconnect();
      return;
    }
    this.ws = ws;
    ws.onopen = () => {
      if (this.ws !== ws) return;
      this.backoff = BACKOFF_MIN_MS;
      this.setConnected(true);
      // Catch up with anything missed while disconnected.
      get("/api/status").then((s) => this.onState({ type: "state", ...s, _fromStatus: true })).catch(() => {});
    };
    ws.onmessage = (ev) => {
      if (this.ws !== ws) return;
      let msg;
      try {
        msg = JSON.parse(ev.data);
      } catch {
        return;
      }
      if (msg.type === "timing") this.onTiming(msg);
      else if (msg.type === "state" || msg.state !== undefined) this.onState(msg);
    };
    ws.onclose = () => {
      if (this.ws !== ws) return;
      this.ws = null;
      this.lost();
    };
    ws.onerror = () => {
      /* onclose follows */
    };
  }

  lost() {
    if (this.ws) {
      const ws = this.ws;
      this.ws = null;
      try {
        ws.close();
      } catch {
        /* already closed */
      }
    }
    this.setConnected(false);
    this.scheduleReconnect();
  }

  reconnectNow() {
    this.backoff = BACKOFF_MIN_MS;
    if (!this.ws) this.connect();
  }

  scheduleReconnect() {
    clearTimeout(this.timer);
    const delay = this.backoff * (0.8 + 0.4 * Math.random());
    this.backoff = Math.min(BACKOFF_MAX_MS, this.backoff * 2);
    this.timer = setTimeout(() => this.connect(), delay);
  }

  setConnected(connected) {
    if (connected) this.everConnected = true;
    if (connected === this.connected && connected) return;
    this.connected = connected;
    this.onConnection(connected, this.everConnected);
  }
}

/** Renders the header bar, the live status strip and the banners. */
export class StatusView {
  constructor() {
    this.state = null;
    this.timing = null;
    this.pending = false;
  }

  update(state) {
    this.state = { ...(this.state || {}), ...state };
    if (state.timing) this.timing = state.timing;
    this.schedule();
  }

  updateTiming(timing) {
    this.timing = timing;
    this.schedule();
  }

  schedule() {
    if (this.pending) return;
    this.pending = true;
    // Render at most once per frame; a background tab still gets a render soon.
    const run = () => {
      if (!this.pending) return;
      this.pending = false;
      this.render();
    };
    requestAnimationFrame(run);
    setTimeout(run, 250);
  }

  render() {
    const s = this.state || {};
    const state = s.state || "—";
    const running = state === "running" || state === "stopping";
    const barState = $("#bar-state");
    barState.textContent = `state: ${state}`;
    barState.className = `pill state-${state}`;
    $("#bar-elapsed").textContent = running && isNum(s.t_s) ? `t = ${s.t_s.toFixed(1)} s` : "t = —";

    // Values of a session that has ended stay visible, dimmed.
    $("#status-strip").classList.toggle("stale", !running);
    $("#st-state").textContent = state;
    $("#st-state").className = `state-${state}`;
    $("#st-session").textContent = s.session_id ?? "—";
    $("#st-elapsed").textContent = isNum(s.t_s) ? `${s.t_s.toFixed(2)} s` : "—";
    $("#st-angle").textContent = isNum(s.q_rad) ? `${fmt(s.q_rad)} / ${fmt(s.q_des_rad)} rad` : "—";
    $("#st-error").textContent = fmtRad(s.error_rad);
    $("#st-rmse").textContent = fmtRad(s.rmse_rad);
    $("#st-torque").textContent = isNum(s.tau_nm) ? `${s.tau_nm.toFixed(2)} N·m` : "—";

    const held = new Set(s.gain_limits_active || []);
    const gains = $("#st-gains");
    gains.replaceChildren();
    for (const g of ["kp", "ki", "kd"]) {
      const span = document.createElement("span");
      span.className = held.has(g) ? "gain held" : "gain";
      span.dataset.gain = g;
      span.textContent = `${g.toUpperCase()} ${fmt(s[g], 2)}${held.has(g) ? " (limit holds)" : ""}`;
      gains.append(span);
    }
    if (held.size) gains.title = `A gain limit currently holds: ${[...held].join(", ")}`;
    else gains.removeAttribute("title");

    const t = this.timing;
    $("#st-timing").textContent = t
      ? `${t.missed_ticks ?? 0} missed ticks (worst streak ${t.worst_missed_streak ?? 0}), ` +
        `p99 lateness ${fmt(t.lateness_p99_us, 0)} µs, ${fmt(t.achieved_rate_hz, 0)} Hz` +
        `${t.realtime_priority === false ? ", no real-time priority" : ""}`
      : "—";
    const extra = [];
    if (s.dropped_samples > 0) extra.push(`${s.dropped_samples} samples not recorded`);
    if (s.recorder_ok === false) extra.push("RECORDER FAILED");
    if (extra.length) $("#st-timing").textContent += ` — ${extra.join(", ")}`;
    const bad = (t && (t.missed_ticks > 0 || t.worst_missed_streak > 1)) || extra.length;
    $("#st-timing").classList.toggle("warn", Boolean(bad));

    const fault = $("#fault-banner");
    if (state === "faulted" || state === "estopped") {
      fault.hidden = false;
      const what = state === "faulted" ? "FAULTED" : "E-STOPPED";
      fault.textContent = `Session ${s.session_id ?? ""} ${what} — ${s.reason || "no reason given"}`;
    } else {
      fault.hidden = true;
    }
  }
}
