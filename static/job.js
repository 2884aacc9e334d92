// The open job: opening one (from the history, the URL or a new run), following its event stream,
// and drawing its own panels (title and state, stages, the model's edit, the plan, the status box).
// The other panels (scene overlay, confirm, flight, abort, 3D view) subscribe to the store's "job".
import { get, post, showAlert } from "./api.js";
import { $, esc, fmt } from "./dom.js";
import { onFlightEvent, resetFlight } from "./flight.js";
import * as store from "./state.js";
import { explain, madeBy, STAGES, withoutCode, yawOf, yawReason } from "./texts.js";

let stages = {};       // stage -> its last event or stored record
let jobES = null;      // the open job's event stream

export async function refreshHistory() {
  try {
    const { jobs } = await get("/api/v1/jobs?limit=30");
    const ul = $("history"), open = store.get("job");
    ul.innerHTML = "";
    if (!jobs.length) { ul.innerHTML = '<li class="empty">No jobs yet.</li>'; return; }
    for (const j of jobs) {
      const li = document.createElement("li");
      const b = document.createElement("button");
      b.type = "button";
      if (open && open.id === j.id) b.setAttribute("aria-current", "true");
      const t = new Date(j.created_at * 1000).toLocaleTimeString();
      b.innerHTML = `<span class="h-title"></span><span class="state-badge st-${j.state}">${j.state.replace(/_/g, " ")}</span><span class="h-meta"></span>`;
      b.querySelector(".h-title").textContent = j.instruction;
      b.querySelector(".h-meta").textContent = `${t} · ${j.scene_id} · ${j.localizer.name}${j.revision ? " · rev " + j.revision : ""}`;
      b.addEventListener("click", () => openJob(j.id));
      li.append(b); ul.append(li);
    }
  } catch (e) { /* the history is a convenience; the alert shows real failures */ }
}

function startJob(job) {
  stages = {}; resetFlight();
  store.writeHash(job.id);
}

export async function openJob(id) {
  let job;
  try { job = await get(`/api/v1/jobs/${encodeURIComponent(id)}`); } catch (e) { showAlert(`cannot open job ${id}: ${e.message}`); return; }
  startJob(job);
  if ($("scene").value !== job.scene_id) $("scene").value = job.scene_id;
  $("instruction").value = job.instruction;
  store.set("job", job);
  followJob(job.id);
  refreshHistory();
}

export async function createJob(body) {
  const job = await post("/api/v1/jobs", body);
  showAlert(null);
  startJob(job);
  store.set("job", job); followJob(job.id); refreshHistory();
  return job;
}

// Another scene chosen: the job shown belongs to the old one, so the page lets it go.
export function closeJob() {
  if (jobES) jobES.close();
  store.set("job", null);
  store.writeHash(null);
}

function followJob(id) {
  if (jobES) jobES.close();
  const es = new EventSource(`/api/v1/jobs/${encodeURIComponent(id)}/events`);
  jobES = es;
  const onJob = (ev) => { const d = JSON.parse(ev.data); const job = d.job || d; if (job.id === id) mergeJob(job); };
  es.addEventListener("snapshot", onJob);
  es.addEventListener("state", (ev) => { onJob(ev); refreshHistory(); });
  es.addEventListener("stage", (ev) => {
    const d = JSON.parse(ev.data), open = store.get("job");
    if (d.state === "running" && open && open.state !== "localizing") return;   // a late event of work already done
    stages[d.stage] = d; renderStages();
  });
  es.addEventListener("confirmation", onJob);   // a planner asked for a confirm, or the operator declined
  es.addEventListener("vehicle", (ev) => onFlightEvent(JSON.parse(ev.data)));
  es.addEventListener("abort_requested", (ev) => { const d = JSON.parse(ev.data); setStatusBox("aborting", `Abort sent: the vehicle will ${d.action}.`, "", false); });
  es.addEventListener("notice", (ev) => showAlert(JSON.parse(ev.data).message));
  es.onerror = () => { if (es.readyState === EventSource.CLOSED && jobES === es) jobES = null; };
}

function mergeJob(job) {
  // every state event carries the whole job (history aside, which the page does not draw): render
  // it as is, unless an answer we already drew is newer (a POST's reply can overtake the stream)
  const open = store.get("job");
  if (open && open.id === job.id && open.updated_at > job.updated_at) return;
  store.set("job", job);
}

// The store's first "job" subscriber: this job's own panels.
export function renderJob(job) {
  const title = $("job-title"), badge = $("job-state");
  if (!job) {
    title.textContent = "No job open"; badge.textContent = ""; badge.className = "state-badge";
    renderStages(); renderPlan(null); setStatusBox(null);
    $("edit-img").hidden = true; $("edit-empty").hidden = false;
    return;
  }
  title.textContent = `“${job.instruction}”`;
  badge.textContent = job.state.replace(/_/g, " ");
  badge.className = `state-badge st-${job.state}`;
  badge.dataset.state = job.state;
  // the stored record of the current revision is the truth; live stage events only fill in while
  // a localization runs (before any record of it exists)
  if (job.state === "localizing") { if (!stages.localize) stages.localize = { state: "running" }; }
  else if (job.revision > 0) stages = { ...(job.stages || {}) };
  renderStages();
  renderEdit(job);
  renderPlan(job);
  renderStatus(job);
}

function renderStages() {
  const ol = $("stages");
  ol.innerHTML = "";
  for (const s of STAGES) {
    const st = stages[s] || {};
    const li = document.createElement("li");
    li.className = st.state || "";
    const ms = st.ms !== undefined && st.state !== "running" ? `${Number(st.ms).toFixed(st.ms < 10 ? 1 : 0)} ms` : st.state === "running" ? "running…" : "";
    li.innerHTML = `<span class="dot" aria-hidden="true"></span><span class="name"></span><span class="ms"></span>`;
    li.querySelector(".name").textContent = s;
    li.querySelector(".ms").textContent = ms;
    li.setAttribute("aria-label", `${s}: ${st.state || "pending"} ${ms}`);
    ol.append(li);
  }
}

function renderEdit(job) {
  const img = $("edit-img"), empty = $("edit-empty");
  if (job.revision > 0 && job.localizer.name !== "click") {
    const src = `/api/v1/jobs/${job.id}/artefacts/overlay.png?revision=${job.revision}`;
    if (img.dataset.src !== src) { img.dataset.src = src; img.src = src; }
    img.hidden = false; empty.hidden = true;
  } else {
    img.hidden = true; empty.hidden = false;
    empty.textContent = job.localizer.name === "click" ? "Click mode: no model edit." : job.state === "localizing" ? "Waiting for the model's edit…" : "No edit.";
  }
}

function renderPlan(job) {
  const box = $("plan");
  const r = job && job.result;
  if (!r || !job.revision) { box.innerHTML = `<p class="empty">${job && job.state === "created" ? "Click the scene image to make a plan." : "No plan yet."}</p>`; return; }
  const rf = r.refinement || {};
  const moved = rf.offset_m ? Math.hypot(...rf.offset_m) : null;
  const rows = [
    ["Revision", `<span class="rev" data-testid="plan-revision">${job.revision}</span> (${esc(r.source || "")}, ${esc(madeBy(r.made_by))})`],
    ["Status", `<span class="code">${esc(r.status)}</span>`],
    ["Pixel", fmt(r.pixel, 0)],
    ["P_init", fmt(r.p_init_world)],
    ["P*", fmt(r.p_star_world)],
  ];
  if (r.scene_sensor) rows.push(["Depth sensor", `${esc(r.scene_sensor)} model`]);
  const y = yawOf(r);
  if (y) rows.push(["Yaw", `<span data-testid="plan-yaw">${y.yaw.toFixed(1)}°</span> world (turn ${y.turn > 0 ? "+" : ""}${y.turn.toFixed(1)}°, ${esc(yawReason(y.reason))})`]);
  if (moved !== null) rows.push(["Refinement", `${(moved * 100).toFixed(1)} cm: ${esc(rf.message || "")}`]);
  if (r.plan) {
    rows.push(["Duration", `${r.plan.duration_s.toFixed(1)} s (${esc(r.plan.planner)} path)`]);
    rows.push(["Release at", `${fmt(r.release_p_world)} m, t = ${Number(r.t_release_s).toFixed(1)} s`]);
    rows.push(["Approach", `${fmt(r.plan.approach_p_world)} m`]);
    if (r.plan.unseen_transit_m > 0.005) rows.push(["Unseen transit", `<span class="warn">${r.plan.unseen_transit_m.toFixed(2)} m through space the camera has not seen</span>`]);
  }
  if (r.pe_cm !== undefined) rows.push(["vs ground truth", `${r.pe_cm.toFixed(2)} cm`]);
  box.innerHTML = `<dl>${rows.map(([k, v]) => `<dt>${k}</dt><dd>${v}</dd>`).join("")}</dl>`;
}

function renderStatus(job) {
  const st = job.status;
  if (job.state === "failed" || job.state === "interrupted" || (job.state === "aborted" && job.message)) {
    const e = explain(st || job.state, job.message);
    setStatusBox(st || job.state, job.message || "", e, false);
  } else if (job.state === "done") {
    setStatusBox("done", job.message || "placed", "", true);
  } else if (job.state === "created" && job.localizer.name === "click") {
    setStatusBox("waiting", "Waiting for your click on the scene image.", "", true);
  } else setStatusBox(null);
}

export function setStatusBox(code, message, todo, ok) {
  const b = $("status-box");
  if (!code) { b.hidden = true; b.innerHTML = ""; return; }
  b.hidden = false;
  b.className = `status-box${ok ? " ok" : ""}`;
  b.setAttribute("role", ok ? "status" : "alert");
  b.innerHTML = `<div><span class="code"></span> <span class="msg"></span></div>${todo ? '<p class="todo"></p>' : ""}`;
  b.querySelector(".code").textContent = code;
  b.querySelector(".msg").textContent = withoutCode(code, message);
  if (todo) b.querySelector(".todo").textContent = todo;
}
