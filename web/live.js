// Live telemetry: WS /ws/telemetry with automatic reconnect, and the status displays.

import { get } from "./api.js";
import { endingWord, exerciseName, liveStateWord } from "./vocabulary.js";
import { $, flexionDeg, fmt, fmtAngle, fmtClock, fmtDeg, isNum } from "./util.js";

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
      // Read: the server then sends this page at most a few messages ahead of what it has
      // read, the newest first, so a busy page shows the leg as it is, not seconds late.
      if (Number.isInteger(msg.seq)) {
        try {
          ws.send(JSON.stringify({ type: "ack", seq: msg.seq }));
        } catch {
          /* closing: onclose follows */
        }
      }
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

const RUNNING = new Set(["running", "stopping"]);
const ASSIST_HOLD_MS = 1500; // a capped torque is said for this long (telemetry samples it at 50 Hz)
const ENDED_BADLY = new Set(["faulted", "estopped"]);

/**
 * Renders the header bar, the live card (patient, exercise, time left, repetitions, the
 * angle display) and the fault banner. The state is never shown as running while the page
 * does not know it (connection lost); the fault banner belongs to its session and shows on
 * the Run page and on that session's own page only.
 */
export class StatusView {
  constructor() {
    this.state = null;
    this.timing = null;
    this.pending = false;
    this.connected = false;
    this.session = null; // the session record of state.session_id (patient, exercise)
    this.scope = { view: "run" };
    this.starting = false; // a Start was pressed and the server has not answered it yet
  }

  /** From a Start until its answer: the card says the state "starting" and keeps nothing of the last session. */
  setStarting(starting) {
    this.starting = starting;
    this.schedule();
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

  setConnected(connected) {
    this.connected = connected;
    this.schedule();
  }

  setSession(session) {
    this.session = session;
    this.schedule();
  }

  setScope(scope) {
    this.scope = scope;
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

  /** The state to show: "unknown" while the page has no connection, "starting" from a Start until its answer. */
  shownState() {
    if (!this.connected) return "unknown";
    if (this.starting) return "starting";
    return this.state?.state || "—";
  }

  /** Whether this page shows the last session's own ending (the Run page, and that session's page). */
  showsEndingHere(sessionId) {
    return this.scope.view === "run" || (this.scope.view === "session" && Number(this.scope.id) === sessionId);
  }

  /**
   * The safety bar's state: a safety stop or an E-STOP of the last session is said on the
   * Run page and on that session's page; elsewhere the device is idle (nothing latches it).
   */
  barState(state) {
    if (ENDED_BADLY.has(state) && !this.showsEndingHere(this.state?.session_id)) return "idle";
    return state;
  }

  /** The live card's state: while a session runs, the state; once it has ended, how it ended. */
  cardWord(state, s) {
    if (state === "unknown") return "unknown (no connection)";
    if (state === "idle" && s.ending && this.session?.id === s.session_id) return endingWord(s.ending);
    return liveStateWord(state);
  }

  render() {
    const s = this.state || {};
    const state = this.shownState();
    const running = RUNNING.has(state);
    const bar = this.barState(state);
    const barState = $("#bar-state");
    barState.textContent = bar === "unknown" ? "state: unknown (no connection)" : `state: ${liveStateWord(bar)}`;
    barState.className = `pill state-${bar}`;
    barState.title = bar !== state ? `Session #${s.session_id}: ${endingWord(s.ending || state)}` : "";
    $("#bar-elapsed").textContent = running && isNum(s.t_s) ? fmtClock(s.t_s) : "—";

    // Values of a session that has ended (or that the page cannot see) stay visible, dimmed.
    $("#status-strip").classList.toggle("stale", !running);
    const st = $("#st-state");
    st.textContent = this.cardWord(state, s);
    st.className = `state-${state}`;
    $("#st-session").textContent = s.session_id ? `#${s.session_id}` : "—";
    $("#st-elapsed").textContent = isNum(s.t_s) ? fmtClock(s.t_s) : "—";
    $("#st-angle").textContent = isNum(s.q_rad) ? `${fmtAngle(s.q_rad)} / ${fmtAngle(s.q_des_rad)}` : "—";
    $("#st-error").textContent = fmtDeg(s.error_rad);
    $("#st-rmse").textContent = fmtDeg(s.rmse_rad);
    $("#st-torque").textContent = isNum(s.tau_nm) ? `${s.tau_nm.toFixed(1)} N·m` : "—";
    this.renderLiveHead(s, state);
    this.renderAssistance(s, state);
    this.renderBio(s, running);
    this.renderGains(s);
    this.renderTiming(s);
    this.renderFault(s, state);
  }

  renderLiveHead(s, state) {
    const session = !this.starting && this.session && this.session.id === s.session_id ? this.session : null;
    const traj = session?.config?.trajectory || {};
    const protocol = session?.config?.protocol?.name;
    $("#live-patient").textContent = session?.subject_code || "—";
    const name = exerciseName(session?.config?.pendulum ? "pendulum" : traj.kind);
    $("#live-exercise").textContent = session ? (protocol ? `${name} (${protocol})` : name) : "—";
    // What the exercise did is counted up to its end: the leg's wind-down is not exercise.
    const end = isNum(s.exercise_end_t_s) ? s.exercise_end_t_s : null;
    const t = isNum(s.t_s) ? (end !== null ? Math.min(s.t_s, end) : s.t_s) : null;
    const duration = traj.duration_s;
    const left = state === "running" && end === null && t !== null && isNum(duration);
    $("#live-remaining").textContent = left ? fmtClock(Math.max(0, duration - t)) : "—";
    let reps = "—";
    if (traj.kind === "sine" && isNum(traj.period_s) && isNum(duration) && t !== null) {
      const total = Math.floor(duration / traj.period_s + 1e-9);
      reps = `${Math.min(total, Math.floor(Math.max(0, t) / traj.period_s))} of ${total}`;
    } else if (traj.kind === "min_jerk" && t !== null) {
      reps = `${t >= (traj.start_time_s || 0) + (traj.move_time_s || 0) ? 1 : 0} of 1`;
    }
    $("#live-reps").textContent = session ? reps : "—";
  }

  /** "At its assistance limit" while the torque was capped within the last 1.5 s of the exercise. */
  renderAssistance(s, state) {
    const now = performance.now();
    if (state === "running" && s.at_assistance_limit) this.cappedAt = now;
    const shown = state === "running" && this.cappedAt !== undefined && now - this.cappedAt < ASSIST_HOLD_MS;
    $("#live-assist").hidden = !shown;
    if (shown && !this.assistTimer) {
      // Rendered again once the hold has passed, to hide it when no message comes.
      this.assistTimer = setTimeout(() => {
        this.assistTimer = null;
        this.schedule();
      }, ASSIST_HOLD_MS);
    }
  }

  renderBio(s, running) {
    // Once the loop has ended nothing measures the knee: its last reading is shown as such.
    const bio = $("#bio-angle").closest(".bio-numbers");
    bio?.classList.toggle("stale", !running && !this.starting);
    $("#bio-angle").title = running ? "" : "last reading (no session runs)";
    $("#bio-angle").textContent = isNum(s.q_rad) && !this.starting ? `${flexionDeg(s.q_rad).toFixed(0)}°` : "—";
    $("#bio-target").textContent = isNum(s.q_des_rad) && !this.starting ? `${flexionDeg(s.q_des_rad).toFixed(0)}°` : "—";
    const safety = this.session?.config?.safety || {};
    const lo = isNum(safety.rom_max_rad) ? flexionDeg(safety.rom_max_rad) : 0;
    const hi = isNum(safety.rom_min_rad) ? flexionDeg(safety.rom_min_rad) : 120;
    $("#bio-scale-min").textContent = `${lo.toFixed(0)}°`;
    $("#bio-scale-max").textContent = `${hi.toFixed(0)}°`;
    const at = (q) => `${Math.min(100, Math.max(0, ((flexionDeg(q) - lo) / (hi - lo || 1)) * 100)).toFixed(1)}%`;
    $("#bio-knee-mark").style.left = isNum(s.q_rad) ? at(s.q_rad) : "0%";
    $("#bio-target-mark").style.left = isNum(s.q_des_rad) ? at(s.q_des_rad) : "0%";
  }

  renderGains(s) {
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
  }

  renderTiming(s) {
    const t = this.timing;
    const box = $("#st-timing");
    box.textContent = t
      ? `${t.missed_ticks ?? 0} missed ticks (worst streak ${t.worst_missed_streak ?? 0}), ` +
        `p99 lateness ${fmt(t.lateness_p99_us, 0)} µs, ${fmt(t.achieved_rate_hz, 0)} Hz` +
        `${t.realtime_priority === false ? ", no real-time priority" : ""}`
      : "—";
    const extra = [];
    if (s.dropped_samples > 0) extra.push(`${s.dropped_samples} samples not recorded`);
    if (s.recorder_ok === false) extra.push("RECORDER FAILED");
    if (extra.length) box.textContent += ` — ${extra.join(", ")}`;
    box.classList.toggle("warn", Boolean((t && (t.missed_ticks > 0 || t.worst_missed_streak > 1)) || extra.length));
  }

  /** The banner of a session that ended badly: on the Run page, and on that session's page. */
  renderFault(s, state) {
    const fault = $("#fault-banner");
    if (ENDED_BADLY.has(state) && this.showsEndingHere(s.session_id) && !this.starting) {
      fault.textContent = `Session #${s.session_id ?? ""}: ${endingWord(state)} — ${s.reason || "no reason given"}`;
      fault.dataset.session = String(s.session_id ?? "");
      fault.hidden = false;
    } else {
      fault.hidden = true;
    }
  }
}
