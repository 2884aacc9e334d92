// The flight panel: the phases as they are flown (from the job's event stream while it flies, from
// the stored execution after), live facts, and the outcome with its height plot.
import { $, esc, fmt } from "./dom.js";
import * as store from "./state.js";
import { PHASE_ORDER, withoutCode } from "./texts.js";

let flight = null;     // what the live stream said about the flight in progress
let lastPos = null;
export function resetFlight() { flight = { phase: null, seen: [], track: null, rate: null }; }
resetFlight();

export function onFlightEvent(d) {
  const f = flight;
  if (d.kind === "phase") { f.phase = d.phase; if (!f.seen.includes(d.phase)) f.seen.push(d.phase); }
  else if (d.kind === "tracking_error") f.track = d.error_m;
  else if (d.kind === "setpoint_rate") f.rate = d;
  else if (d.kind === "position") lastPos = d;
  else if (d.kind === "release") f.release = d;
  renderFlight(store.get("job"));
}

function renderPhases(job) {
  const f = flight, ol = $("phases");
  const ex = job && job.execution;
  const flown = (ex && ex.result && ex.result.phases) || f.seen;
  const order = [...PHASE_ORDER];
  for (const p of flown) if (!order.includes(p)) order.push(p);
  ol.innerHTML = "";
  if (!(job && (job.state === "executing" || ex))) return;
  for (const p of order) {
    const li = document.createElement("li");
    li.textContent = p;
    if (p === f.phase && job.state === "executing") li.className = "now";
    else if (flown.includes(p)) li.className = ["abort", "link_lost"].includes(p) ? "bad" : "past";
    ol.append(li);
  }
}

function renderFacts(job) {
  const f = flight, ex = job && job.execution, rows = [];
  if (job && job.state === "executing") {
    rows.push(["Phase", f.phase || "starting"]);
    if (lastPos) rows.push(["Gripper at", `${fmt(lastPos.p_gripper_world, 2)} m`]);
    if (f.rate) rows.push(["Setpoints", `${f.rate.rate_hz.toFixed(1)} Hz (max gap ${f.rate.max_gap_ms.toFixed(0)} ms)`]);
    if (f.track !== null && f.track !== undefined) rows.push(["Tracking error", `${(f.track * 100).toFixed(1)} cm`]);
  }
  $("flight-facts").innerHTML = rows.map(([k, v]) => `<dt>${k}</dt><dd>${esc(v)}</dd>`).join("")
    || (!ex && !(job && job.state === "executing") ? '<p class="empty">No flight yet: confirm a plan to fly it.</p>' : "");
}

function renderOutcome(job) {
  const ex = job && job.execution, out = $("outcome"), plot = $("height-plot");
  if (!(ex && ex.result)) { out.innerHTML = ""; plot.innerHTML = ""; plot.dataset.src = ""; return; }
  const r = ex.result, o = ex.outcome || {};
  const ok = r.status === "done";
  const lines = [`<p class="${ok ? "ok" : "bad"}" data-testid="outcome-status">${esc(r.status)}: ${esc(withoutCode(r.status, r.message))}</p>`, "<dl class=\"facts\">"];
  if (r.release_error_m !== null && r.release_error_m !== undefined) lines.push(`<dt>Release error</dt><dd data-testid="release-error">${(r.release_error_m * 100).toFixed(1)} cm from the plan</dd>`);
  if (o.rest_p_world) lines.push(`<dt>Came to rest</dt><dd>${fmt(o.rest_p_world, 3)} m${o.simulated ? " (simulated drop)" : ""}, ${(o.rest_error_m * 100).toFixed(1)} cm from P*</dd>`);
  const v = ex.verification;
  if (v) {
    const after = v.images && v.images.after ? ` <a href="${esc(v.images.after)}" target="_blank" rel="noopener">capture</a>` : "";
    lines.push(`<dt>Checked by looking</dt><dd data-testid="verification" class="${v.seen ? "ok" : "bad"}">${esc(v.message)}${after}</dd>`);
  }
  lines.push(`<dt>Setpoints</dt><dd>${r.setpoint_rate_hz} Hz, p99 ${r.setpoint_interval_p99_ms} ms, max gap ${r.max_gap_ms} ms</dd>`);
  lines.push(`<dt>Flight</dt><dd>${r.duration_s} s</dd></dl>`);
  out.innerHTML = lines.join("");
  if (o.height_plot && plot.dataset.src !== o.height_plot) {
    plot.dataset.src = o.height_plot;
    fetch(o.height_plot).then((x) => (x.ok ? x.text() : "")).then((svg) => { plot.innerHTML = svg; });
  }
}

export function renderFlight(job) {
  renderPhases(job);
  renderFacts(job);
  renderOutcome(job);
}
