// HTTP access to the app's public API (docs/api.md): token handling, errors, and a
// concurrency limit that keeps browser connections free for E-STOP and Stop.

const TOKEN_KEY = "orthosis_token";

// Browsers open at most 6 HTTP/1.1 connections per host. Ordinary API calls are limited
// to MAX_ACTIVE at a time so that an E-STOP or Stop request (sent by `urgentPost`,
// outside this queue) always finds a free connection.
const MAX_ACTIVE = 3;
let active = 0;
const waiting = [];

function acquire() {
  if (active < MAX_ACTIVE) {
    active += 1;
    return Promise.resolve();
  }
  return new Promise((resolve) => waiting.push(resolve));
}

function release() {
  const next = waiting.shift();
  if (next) next();
  else active -= 1;
}

export class ApiError extends Error {
  constructor(status, detail, message) {
    super(message || ApiError.describe(status, detail));
    this.status = status;
    this.detail = detail;
  }

  static describe(status, detail) {
    if (typeof detail === "string") return detail;
    if (Array.isArray(detail)) return detail.map((d) => `${(d.loc || []).join(".")}: ${d.msg}`).join("; ");
    if (detail && typeof detail === "object") return JSON.stringify(detail);
    return `HTTP ${status}`;
  }

  /** Validation errors as [{loc: [...], msg}] (422), else []. */
  get fieldErrors() {
    if (this.status === 422 && Array.isArray(this.detail)) return this.detail;
    return [];
  }
}

export function getToken() {
  try {
    return sessionStorage.getItem(TOKEN_KEY) || "";
  } catch {
    return "";
  }
}

function setToken(token) {
  try {
    if (token) sessionStorage.setItem(TOKEN_KEY, token);
    else sessionStorage.removeItem(TOKEN_KEY);
  } catch {
    /* storage unavailable: the cookie still works */
  }
}

function authHeaders(extra = {}) {
  const headers = { ...extra };
  const token = getToken();
  if (token) headers.Authorization = `Bearer ${token}`;
  return headers;
}

// ---- token prompt (shown once at a time; concurrent 401s wait for the same prompt) ----
let loginPromise = null;
let tokenPrompt = null; // set by the app: async () => token string or null (cancelled)

export function setTokenPrompt(fn) {
  tokenPrompt = fn;
}

async function login() {
  if (loginPromise) return loginPromise;
  loginPromise = (async () => {
    if (!tokenPrompt) return false;
    let message = "";
    for (;;) {
      const token = await tokenPrompt(message);
      if (token === null) return false;
      const res = await fetch("/api/login", {
        method: "POST",
        headers: { "Content-Type": "application/json" },
        body: JSON.stringify({ token }),
        credentials: "same-origin",
      });
      if (res.ok) {
        setToken(token);
        return true;
      }
      message = res.status === 401 || res.status === 403 ? "Wrong token." : `Login failed (HTTP ${res.status}).`;
    }
  })();
  try {
    return await loginPromise;
  } finally {
    loginPromise = null;
  }
}

async function parseBody(res) {
  const type = res.headers.get("content-type") || "";
  if (res.status === 204) return null;
  if (type.includes("application/json")) return res.json();
  return res.text();
}

/**
 * Call the API. Returns the parsed JSON body; throws ApiError on an HTTP error.
 * A 401 shows the token prompt (once), logs in, and retries.
 */
export async function api(method, path, body, { signal } = {}) {
  await acquire();
  try {
    for (let attempt = 0; ; attempt += 1) {
      const init = { method, headers: authHeaders(), credentials: "same-origin", signal };
      if (body !== undefined) {
        init.headers["Content-Type"] = "application/json";
        init.body = JSON.stringify(body);
      }
      const res = await fetch(path, init);
      if (res.status === 401 && attempt === 0) {
        setToken("");
        if (await login()) continue;
      }
      const data = await parseBody(res);
      if (!res.ok) {
        const detail = data && typeof data === "object" && "detail" in data ? data.detail : data;
        throw new ApiError(res.status, detail);
      }
      return data;
    }
  } finally {
    release();
  }
}

export const get = (path, opts) => api("GET", path, undefined, opts);
export const post = (path, body, opts) => api("POST", path, body, opts);
export const patch = (path, body, opts) => api("PATCH", path, body, opts);
export const put = (path, body, opts) => api("PUT", path, body, opts);
export const del = (path, opts) => api("DELETE", path, undefined, opts);

/**
 * POST that bypasses the queue (E-STOP, Stop): sent at once with keepalive so it also
 * survives the page being closed. Returns the fetch promise (callers may ignore it).
 */
export function urgentPost(path) {
  return fetch(path, {
    method: "POST",
    headers: authHeaders(),
    credentials: "same-origin",
    keepalive: true,
    cache: "no-store",
  });
}

// ---- E-STOP: the listener on its own port and process, and the app's route ----
let estopListenerUrl = null; // from /api/health's estop_port

/** Learn where the e-stop listener is (call once at start; the page works without it). */
export async function learnEstopUrl() {
  try {
    const res = await fetch("/api/health", { cache: "no-store" });
    const health = await res.json();
    if (health.estop_port) {
      estopListenerUrl = `${location.protocol}//${location.hostname}:${health.estop_port}/api/estop`;
    }
  } catch {
    estopListenerUrl = null;
  }
}

export const ESTOP_LISTENER_TIMEOUT_MS = 300;

/**
 * E-STOP on both paths at once: the e-stop listener (a port and a process of its own,
 * which answer while the app is busy; given up after ESTOP_LISTENER_TIMEOUT_MS, so a
 * dead or hung listener never holds the stop) and the app's own /api/estop. Resolves
 * with the first answer that accepts the stop (2xx), else with the last answer;
 * rejects when neither path answered.
 */
export function urgentEstop() {
  const paths = [urgentPost("/api/estop")];
  if (estopListenerUrl) {
    const abort = new AbortController();
    const timer = setTimeout(() => abort.abort(), ESTOP_LISTENER_TIMEOUT_MS);
    paths.push(
      fetch(estopListenerUrl, {
        method: "POST",
        headers: authHeaders(),
        credentials: "include",
        mode: "cors",
        cache: "no-store",
        signal: abort.signal,
      }).finally(() => clearTimeout(timer)),
    );
  }
  return new Promise((resolve, reject) => {
    let left = paths.length;
    let last = null;
    for (const path of paths) {
      path
        .then((res) => (res.ok ? resolve(res) : (last = res)))
        .catch(() => {})
        .finally(() => {
          left -= 1;
          if (left === 0) (last ? resolve(last) : reject(new Error("E-STOP reached neither path")));
        });
    }
  });
}

/** Build a query string from an object, skipping empty values. */
export function query(params) {
  const q = new URLSearchParams();
  for (const [k, v] of Object.entries(params)) {
    if (v === undefined || v === null || v === "") continue;
    q.set(k, String(v));
  }
  const s = q.toString();
  return s ? `?${s}` : "";
}
