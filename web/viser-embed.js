// Added first to viser's page when the dashboard embeds it (the view port's relay,
// server/viewer/view_port.py). The view then runs in a process of its own; this script:
// - passes the Escape key to the dashboard as E-STOP (the dashboard's page cannot listen
//   inside a frame of another origin; it sends the E-STOP itself);
// - hides viser's notices (the dashboard says what matters: connection, state);
// - keeps viser's desktop layout in a narrow frame (its panel folded, not over the leg);
// - caps the frame rate when the dashboard asks (`?orthosisFps=N`): software WebGL
//   otherwise draws as fast as the CPU allows, beside the control loop.
// It runs before viser's own scripts. Nothing here can start or change a session.
(() => {
  "use strict";
  const params = new URLSearchParams(location.search);

  // ---- Escape: E-STOP, from anywhere in the view (capture phase, before viser's handlers).
  window.addEventListener(
    "keydown",
    (ev) => {
      if (ev.key !== "Escape" || ev.repeat) return;
      ev.preventDefault();
      window.parent.postMessage({ type: "orthosis-estop", source: "3D view" }, "*");
    },
    { capture: true },
  );

  // ---- viser's notices (software rendering, connection): hidden in the embedded view.
  const style = document.createElement("style");
  style.textContent = '[class*="Notifications-root"], [class*="mantine-Notification"] { display: none !important; }';
  document.documentElement.append(style);

  // ---- the desktop layout at any frame width. Below 36em (576 px) viser takes its mobile
  // layout: a bottom sheet that opens expanded over the leg and that no server command folds
  // (the frame is 457 px wide at 1024×768). Width queries answer "no" in the embedded view.
  const matchMedia = window.matchMedia.bind(window);
  window.matchMedia = (query) =>
    /max-width/.test(query)
      ? {
          matches: false,
          media: query,
          onchange: null,
          addListener: () => {},
          removeListener: () => {},
          addEventListener: () => {},
          removeEventListener: () => {},
          dispatchEvent: () => false,
        }
      : matchMedia(query);

  // ---- frame rate cap.
  const fps = Number(params.get("orthosisFps"));
  if (Number.isFinite(fps) && fps > 0 && fps < 60) {
    const interval = 1000 / fps;
    const raf = window.requestAnimationFrame.bind(window);
    let next = 0;
    window.requestAnimationFrame = (callback) =>
      raf(function wait(now) {
        if (now < next) {
          // Sleep until the next slot instead of waking at every display frame.
          setTimeout(() => raf(wait), Math.max(0, next - now - 4));
          return;
        }
        next = Math.max(next + interval, now);
        callback(now);
      });
  }

  // ---- tell the dashboard the view is there (it reloads the frame after a server restart).
  window.addEventListener("load", () => window.parent.postMessage({ type: "orthosis-view-loaded" }, "*"));
})();
