// The embedded viser 3D view.
//
// It is loaded from the server's view port (`view_port` of /api/health), another origin
// than the page, whose answers ask for an agent cluster of their own: chromium then runs
// the viser client in a renderer process of its own, and nothing it does (loading several
// MB of script, WebGL drawn in software) can hold up this page or its E-STOP. The Escape
// key inside the view comes back as a message (web/viser-embed.js) and is an E-STOP.
//
// On a computer that draws WebGL in software the view is off by default (switch it on:
// it then draws at most SOFTWARE_FPS frames per second); the choice is kept in
// localStorage. After a server restart (the telemetry reconnects) the view is loaded again.

import { $ } from "./util.js";

const VIEW_KEY = "orthosis_3d_view";
const SOFTWARE_FPS = 12;

/** True when this browser draws WebGL in software (SwiftShader, llvmpipe...). */
export function softwareRendering() {
  try {
    const gl = document.createElement("canvas").getContext("webgl");
    if (!gl) return true;
    const info = gl.getExtension("WEBGL_debug_renderer_info");
    const renderer = String(info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER));
    gl.getExtension("WEBGL_lose_context")?.loseContext();
    return /swiftshader|llvmpipe|softpipe|software/i.test(renderer);
  } catch {
    return true;
  }
}

export class Viewer {
  constructor({ onEstop }) {
    this.onEstop = onEstop;
    this.frame = $("#viser-frame");
    this.toggle = $("#viser-toggle");
    this.info = null; // /api/status viewer
    this.viewPort = null; // /api/health view_port
    this.software = false;
    this.origin = null; // the origin the frame was loaded from
  }

  /** Set up the switch and messages; `health` and `status` as the server answered them. */
  init(health, status) {
    this.software = softwareRendering();
    const stored = localStorage.getItem(VIEW_KEY);
    this.toggle.checked = stored ? stored === "on" : !this.software;
    this.toggle.addEventListener("change", () => {
      localStorage.setItem(VIEW_KEY, this.toggle.checked ? "on" : "off");
      this.apply();
    });
    window.addEventListener("message", (ev) => this.message(ev));
    this.frame.addEventListener("load", () => {
      if (this.frame.getAttribute("src")?.includes("/viser/")) this.frame.dataset.loaded = "true";
    });
    this.update(health, status);
  }

  /** New server facts (start, or after a reconnection): reload the view when its port changed. */
  update(health, status, { reload = false } = {}) {
    this.info = status?.viewer || null;
    const port = health?.view_port ?? null;
    const moved = port !== this.viewPort;
    this.viewPort = port;
    this.apply({ reload: reload || moved });
  }

  url() {
    // The camera frames the leg and the panel starts folded (server/viewer, for every client).
    const fps = this.software ? `?orthosisFps=${SOFTWARE_FPS}` : "";
    const base = this.viewPort ? `${location.protocol}//${location.hostname}:${this.viewPort}` : "";
    return `${base}/viser/${fps}`;
  }

  apply({ reload = false } = {}) {
    const note = $("#viser-note");
    note.hidden = true;
    if (this.info && this.info.enabled === false) {
      this.frame.hidden = true;
      this.toggle.disabled = true;
      $("#viser-window").hidden = true;
      note.textContent = "The 3D view is switched off on this server (orthosis serve --no-viewer).";
      note.hidden = false;
      return;
    }
    const on = this.toggle.checked;
    const notes = [];
    if (this.info?.warning) notes.push(this.info.warning);
    if (this.software) {
      notes.push(
        on
          ? `This computer draws 3D in software: the view runs apart from the page, at ${SOFTWARE_FPS} frames per second.`
          : "This computer draws 3D in software: the 3D view is off unless switched on.",
      );
    }
    note.textContent = notes.join(" ");
    note.hidden = !notes.length;
    this.frame.hidden = !on;
    const want = on ? this.url() : "about:blank";
    if (reload || this.frame.getAttribute("src") !== want) {
      delete this.frame.dataset.loaded;
      this.origin = on && this.viewPort ? new URL(want).origin : location.origin;
      this.frame.src = want;
    }
  }

  message(ev) {
    if (ev.source !== this.frame.contentWindow || (this.origin && ev.origin !== this.origin)) return;
    if (ev.data?.type === "orthosis-estop") this.onEstop("Esc key, 3D view");
  }
}
