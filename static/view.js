// The 3D view (viser) in its frame. It comes through the console's own origin
// (/view3d/t/<ticket>/): a ticket from an authenticated POST opens its WebSocket, since a browser
// cannot send the token on one. The page tells the server which job the view should follow.
import { post } from "./api.js";
import { $ } from "./dom.js";
import * as store from "./state.js";

let shown = null;      // "job:revision" the view was last asked to show

function webglAvailable() {
  try { const c = document.createElement("canvas"); return !!(c.getContext("webgl2") || c.getContext("webgl")); } catch { return false; }
}

export async function setup3D() {
  const frame = $("view3d"), off = $("view3d-off"), info = store.get("info");
  const say = (text, note) => { frame.hidden = true; off.hidden = false; off.textContent = text; if (note) $("view3d-note").textContent = note; };
  if (!info || !info.view3d) return say("3D view off on this server; everything else works.");
  if (!webglAvailable()) return say("3D view unavailable: this browser has no WebGL. Everything else on this page works.", "disabled");
  if (!store.get("token")) return say("3D view needs the operator's token: open the URL that `aermani-place serve` printed.", "no token");
  try {
    const t = await post("/api/v1/view3d/ticket");
    frame.src = `${t.path}?hideViserLogo`;
    frame.hidden = false; off.hidden = true;
    shown = null;
    $("view3d-note").textContent = `click the scene here to override the point too · view session ${t.session}`;
  } catch (e) { say(`3D view not opened: ${e.message}`, "not opened"); }
}

export async function show3D(job) {
  const info = store.get("info");
  if (!job || !store.get("token") || !info || !info.view3d) return;
  const key = `${job.id}:${job.revision}`;
  if (shown === key) return;
  shown = key;
  try { await post("/api/v1/view", { job_id: job.id }); } catch { shown = null; }
}

// No job open: the view shows the selected scene (a capture, a file scene) and the vehicle, not a
// blank page until something plans.
export async function show3DScene(sceneId) {
  const info = store.get("info");
  if (!sceneId || !store.get("token") || !info || !info.view3d) return;
  const key = `scene:${sceneId}`;
  if (shown === key) return;
  shown = key;
  try { await post("/api/v1/view", { scene_id: sceneId }); } catch { shown = null; }
}
