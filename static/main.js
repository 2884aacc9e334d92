// AERMANI-PLACE operator console. State comes from the server only (REST + SSE): the page keeps
// the open job's id in the URL (#job=...) and redraws from what the server says, so a reload shows
// the same job in the same state. The token arrives once in the URL fragment (#token=..., never
// sent to the server in a URL), is kept in sessionStorage, and is sent as a bearer header.
// This module boots the page and wires who redraws when the store changes.
import { bindAbort, updateAbort } from "./abort.js";
import { get, showAlert, startSession } from "./api.js";
import { setupCamera } from "./camera.js";
import { bindConfirm, renderConfirm } from "./confirm.js";
import { $ } from "./dom.js";
import { renderFlight } from "./flight.js";
import { bindForm, fillLocalizers } from "./form.js";
import { openJob, refreshHistory, renderJob } from "./job.js";
import { bindScene, fillScenes, onSceneChange, renderLegend, showJobScene } from "./scene.js";
import { bindSegment } from "./segment.js";
import * as store from "./state.js";
import { openVehicleStream } from "./vehicle.js";
import { setup3D, show3D } from "./view.js";

// One job drawn everywhere, in this order (the job's own panels first, the 3D view last: it posts).
for (const fn of [renderJob, showJobScene, renderConfirm, renderFlight, updateAbort, show3D]) store.on("job", fn);
store.on("vehicle", () => { const job = store.get("job"); if (job) renderConfirm(job); });
// Abort looks live whenever a job flies the vehicle, even with no job open on this page
store.on("vehicle", updateAbort);

function renderAccess() {
  const el = $("access-mode"), i = store.get("info");
  if (!el || !i) return;
  // where the console listens, and whether watching needs a token (beyond loopback, or behind a proxy)
  el.textContent = `${i.bind || "?"} · ${i.reads_protected ? "reads need a token" : "reads open"}`;
  el.className = `access ${i.reads_protected ? "access-protected" : "access-open"}`;
  el.title = i.auth;
}

async function boot() {
  const hs = store.readHash();
  if (hs.token) sessionStorage.setItem("aermani-token", hs.token);
  store.set("token", sessionStorage.getItem("aermani-token"));
  if (hs.read) sessionStorage.setItem("aermani-read", hs.read);
  store.writeHash(hs.job);
  bindForm(); bindScene(); bindAbort(); bindConfirm(); bindSegment();
  try {
    await startSession();
    store.set("info", await get("/api/v1/info"));
    renderAccess();
    const [sc, lo] = await Promise.all([get("/api/v1/scenes"), get("/api/v1/localizers")]);
    store.set("scenes", sc.scenes); store.set("localizers", lo.localizers);
  } catch (e) {
    // nothing to show without the server's answers: say why once, and dim what cannot work
    showAlert(e.message);
    document.body.classList.add("locked");
    $("access-mode").textContent = e.status === 401 ? "locked · a token is needed" : "no answer from the console";
    return;
  }
  if (!store.get("token")) showAlert("No token: you can watch, but not run or fly. Open the URL that `aermani-place serve` printed.");
  fillScenes(); fillLocalizers(); renderLegend(); setup3D(); setupCamera();
  openVehicleStream();
  await refreshHistory();
  if (hs.job) await openJob(hs.job); else { store.set("job", null); await onSceneChange(); }
}

boot();
