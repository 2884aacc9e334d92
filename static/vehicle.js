// The vehicle at a glance (top bar): one word and colour by strict priority (console link lost,
// vehicle link lost, flying, ready), from the vehicle's event stream; stale telemetry counts as lost.
import { $, esc, fmt } from "./dom.js";
import * as store from "./state.js";
import { setup3D } from "./view.js";

let lastPosT = 0;      // performance.now() of the last telemetry
let streamDown = false;

export function openVehicleStream() {
  const es = new EventSource("/api/v1/vehicle/events");
  es.addEventListener("vehicle", (ev) => { lastPosT = performance.now(); store.set("vehicle", JSON.parse(ev.data)); renderVehicle(); });
  // partial updates patch the vehicle in place: only a whole snapshot re-renders the confirm bar
  const patch = (k, f) => es.addEventListener(k, (ev) => { const d = JSON.parse(ev.data), v = store.get("vehicle"); if (v) f(v, d); renderVehicle(); });
  patch("position", (v, d) => { v.p_body_world = d.p_body_world; v.p_gripper_world = d.p_gripper_world; v.link_ok = true; lastPosT = performance.now(); });
  patch("flight_mode", (v, d) => { v.flight_mode = d.mode; });
  patch("armed", (v, d) => { v.armed = d.armed; });
  patch("battery", (v, d) => { v.battery = d; });
  patch("link", (v, d) => { v.link_ok = d.ok; });
  // a move to a viewpoint (goto.js draws it): its own state, a snapshot for its subscribers
  es.addEventListener("move", (ev) => { const v = store.get("vehicle"); if (v) { v.move = JSON.parse(ev.data); store.set("vehicle", v); } });
  es.onerror = () => { streamDown = es.readyState !== EventSource.OPEN; renderVehicle(); };
  es.onopen = () => {
    const wasDown = streamDown;
    streamDown = false; renderVehicle();
    if (wasDown) setup3D();    // the console came back: its old 3D tickets are gone with it
  };
  setInterval(renderVehicle, 1000);
}

function renderVehicle() {
  const v = store.get("vehicle"), ind = $("vehicle-indicator");
  let cls = "ind-unknown", w = "NO VEHICLE", d = "plans only: nothing can fly";
  const stale = v && v.connected && performance.now() - lastPosT > 1500;
  if (streamDown) { cls = "ind-bad"; w = "CONSOLE LINK LOST"; d = "the page lost the server; state may be old"; }
  else if (v && v.connected) {
    if (!v.link_ok || stale) { cls = "ind-bad"; w = "LINK LOST"; d = `no telemetry for ${((performance.now() - lastPosT) / 1000).toFixed(1)} s`; }
    else if (v.holder_job_id) { cls = "ind-busy"; w = "FLYING"; d = v.holder_job_id.startsWith("move-") ? "move to a viewpoint" : `job ${v.holder_job_id}`; }
    else { cls = "ind-ok"; w = v.armed ? "READY · ARMED" : "READY"; d = `${v.simulated ? "simulated vehicle" : v.url} · ${v.flight_mode || "?"}`; }
  }
  ind.className = `indicator ${cls}`; $("vehicle-word").textContent = w; $("vehicle-detail").textContent = d;
  const facts = $("vehicle-facts");
  if (v && v.connected) {
    const b = v.battery ? `${v.battery.remaining_percent.toFixed(0)} %` : "–";
    facts.innerHTML = `mode <b>${esc(v.flight_mode || "–")}</b> · ${v.armed ? "<b>armed</b>" : "disarmed"} · body <b id="vehicle-body">${esc(fmt(v.p_body_world, 2))}</b> m · gripper <b>${esc(fmt(v.p_gripper_world, 2))}</b> m · battery <b>${b}</b>`
      + profileFacts(v);
  } else facts.innerHTML = (v && v.last_error ? `last error: ${esc(v.last_error)}` : "") + (v ? profileFacts(v) : "");
  holdHeight(facts);
}

// The sticky bar grows with its telemetry but does not shrink back while the page is open (a
// resize starts over): values re-wrapping every update would move everything below it under the
// operator's pointer, a held Confirm among it.
let heldWidth = 0;
function holdHeight(el) {
  if (window.innerWidth !== heldWidth) { heldWidth = window.innerWidth; el.style.minHeight = ""; }
  const h = el.getBoundingClientRect().height;
  if (h > parseFloat(el.style.minHeight || "0")) el.style.minHeight = `${Math.ceil(h)}px`;
}

export function fenceText(f) {
  if (!f) return "–";
  return f.shape === "box" ? `box ${fmt(f.min_world_m, 1)}..${fmt(f.max_world_m, 1)} m`
    : `polygon of ${f.polygon_xy_m.length} corners, z ${f.floor_m}..${f.ceiling_m} m`;
}

// the vehicle profile (name, fence, pose source, tolerance), the estimate against its tolerance,
// and the setup still needed: what the operator checks before confirming
function profileFacts(v) {
  const p = v.profile, q = v.position_quality;
  let h = p ? `<br>profile <b>${esc(p.name)}</b> · fence <b>${esc(fenceText(p.fence))}</b> · pose source <b>${esc(p.pose_source)}</b>`
      + ` · tolerance <b>${(p.placement_tolerance_m * 100).toFixed(1)} cm</b>`
    : `<br><b>no vehicle profile</b>`;
  if (q && q.sigma_xy_m !== null) {
    const ok = q.supports_tolerance ? "supports it" : "<b>too coarse</b>";
    h += ` · estimate 1σ <b>${(q.sigma_xy_m * 100).toFixed(1)} / ${(q.sigma_z_m * 100).toFixed(1)} cm</b> (${esc(q.source)}): ${ok}`;
  }
  if (q && q.fix && v.connected) h += `<br>${esc(q.fix)}`;
  if (v.reboot_required && v.reboot_required.length) h += `<br><b>reboot the autopilot: ${esc(v.reboot_required.join(", "))}</b>`;
  if (v.fly_refusal) h += `<br>${esc(v.fly_refusal)}`;
  return h;
}
