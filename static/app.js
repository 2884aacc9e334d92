// AERMANI-PLACE operator console. State comes from the server only (REST + SSE): the page keeps
// the open job's id in the URL (#job=...) and redraws from what the server says, so a reload shows
// the same job in the same state. The token arrives once in the URL fragment (#token=..., never
// sent to the server in a URL), is kept in sessionStorage, and is sent as a bearer header.
import { explain, PHASE_ORDER, STAGES } from "./texts.js";

const $ = (id) => document.getElementById(id);
const HOLD_MS = 1500;
const S = { token: null, info: null, scenes: [], sceneDetail: {}, localizers: [], job: null, jobES: null,
            vehicle: null, lastPos: null, lastPosT: 0, flight: { phase: null, seen: [], track: null, rate: null },
            stages: {}, viewShown: null, sceneReq: 0 };

// ------------------------------------------------------------------------------------ api
function headers(json = true) {
  const h = {};
  if (json) h["Content-Type"] = "application/json";
  if (S.token) h["Authorization"] = `Bearer ${S.token}`;
  return h;
}
async function request(method, path, body, isForm = false) {
  let r;
  try {
    r = await fetch(path, { method, headers: headers(!isForm && body !== undefined), body: isForm ? body : body === undefined ? undefined : JSON.stringify(body) });
  } catch (e) {
    throw new Error(`the console server does not answer (${e.message}); is \`aermani-place serve\` still running?`);
  }
  const text = await r.text();
  let doc = null;
  try { doc = text ? JSON.parse(text) : null; } catch { doc = null; }
  if (!r.ok) {
    const why = doc && doc.detail ? doc.detail : `HTTP ${r.status}`;
    const field = doc && doc.field ? ` (${doc.field})` : "";
    const err = new Error(r.status === 401 ? `not authorised: ${why}. Open the URL that \`aermani-place serve\` printed (it carries the token).` : why + field);
    err.status = r.status; err.doc = doc;
    throw err;
  }
  return doc;
}
const get = (p) => request("GET", p);
const post = (p, b) => request("POST", p, b === undefined ? {} : b);

function showAlert(msg) {
  const a = $("alert");
  if (!msg) { a.hidden = true; a.textContent = ""; return; }
  a.textContent = msg; a.hidden = false;
}

// ------------------------------------------------------------------------------------ boot
function readHash() {
  const h = new URLSearchParams(location.hash.slice(1));
  return { token: h.get("token"), read: h.get("read"), job: h.get("job") };
}
function writeHash(jobId) {
  const h = new URLSearchParams();
  if (jobId) h.set("job", jobId);
  history.replaceState(null, "", `${location.pathname}${location.search}${jobId ? "#" + h.toString() : ""}`);
}

async function boot() {
  const hs = readHash();
  if (hs.token) sessionStorage.setItem("aermani-token", hs.token);
  S.token = sessionStorage.getItem("aermani-token");
  if (hs.read) sessionStorage.setItem("aermani-read", hs.read);
  writeHash(hs.job);
  bindControls();
  try {
    await startSession();
    S.info = await get("/api/v1/info");
    renderAccess();
    const [sc, lo] = await Promise.all([get("/api/v1/scenes"), get("/api/v1/localizers")]);
    S.scenes = sc.scenes; S.localizers = lo.localizers;
  } catch (e) { showAlert(e.message); return; }
  if (!S.token) showAlert("No token: you can watch, but not run or fly. Open the URL that `aermani-place serve` printed.");
  fillScenes(); fillLocalizers(); setup3D();
  openVehicleStream();
  await refreshHistory();
  if (hs.job) await openJob(hs.job); else { renderJob(null); await onSceneChange(); }
}

// The read cookie (HttpOnly) lets this page's event streams and images load where the console
// protects reads (bound beyond loopback); harmless on loopback. A watcher's URL carries #read=.
async function startSession() {
  const bearer = S.token || sessionStorage.getItem("aermani-read");
  if (!bearer) return;
  const r = await fetch("/api/v1/session", { method: "POST", headers: { Authorization: `Bearer ${bearer}` } });
  if (!r.ok && r.status !== 404) throw new Error(`the console refused this page's token (HTTP ${r.status}): open the URL that \`aermani-place serve\` printed`);
}
function renderAccess() {
  const el = $("access-mode"), i = S.info;
  if (!el || !i) return;
  el.textContent = i.reads_protected ? "network · reads need a token" : "loopback · reads open";
  el.className = `access ${i.reads_protected ? "access-protected" : "access-open"}`;
  el.title = i.auth;
}

function fillScenes() {
  const sel = $("scene");
  sel.innerHTML = "";
  for (const s of S.scenes) {
    const o = document.createElement("option");
    o.value = s.id; o.textContent = s.label || s.id;
    sel.append(o);
  }
  if (!S.scenes.length) {
    const o = document.createElement("option"); o.textContent = "no scenes: upload one"; o.value = ""; sel.append(o);
  }
}

function fillLocalizers() {
  const sel = $("localizer");
  sel.innerHTML = "";
  const groups = [["Operator", (l) => l.kind === "click"], ["Stored edit", (l) => l.kind === "replay"],
                  ["Models (configured)", (l) => !["click", "replay"].includes(l.kind) && l.configured],
                  ["Models (no key set)", (l) => !["click", "replay"].includes(l.kind) && !l.configured]];
  for (const [label, pred] of groups) {
    const g = document.createElement("optgroup"); g.label = label;
    for (const l of S.localizers.filter(pred)) {
      const o = document.createElement("option");
      o.value = l.name;
      o.textContent = l.kind === "click" ? "Click (you point)" : l.kind === "replay" ? "Replay stored edit" : `${l.name} — ${l.description}`;
      if (!l.configured) { o.disabled = true; o.textContent += ` (set ${l.key_env || "its key"})`; }
      g.append(o);
    }
    if (g.children.length) sel.append(g);
  }
  sel.value = "click";
  updateLocalizerNote();
}

function updateLocalizerNote() {
  const name = $("localizer").value;
  const sc = S.scenes.find((s) => s.id === $("scene").value);
  let note = "";
  if (name === "click") note = "Run, then click the placement point on the scene image (or just click the image).";
  else if (name === "replay") note = sc && sc.has_edit ? "Replays the scene's stored edit through the marker detector." : "This scene has no stored edit.";
  else note = "The model draws a neon dot; the dot becomes the placement point. You confirm before anything flies.";
  $("localizer-note").textContent = note;
  $("run").disabled = !S.token || !sc || (name === "replay" && !(sc && sc.has_edit));
}

async function onSceneChange() {
  const id = $("scene").value;
  const sc = S.scenes.find((s) => s.id === id);
  $("scene-note").textContent = sc ? [sc.category && sc.category.replace(/_/g, " "), `${sc.width}x${sc.height}`, sc.note].filter(Boolean).join(" · ") : "";
  if (sc && (!S.job || S.job.scene_id !== id || S.job.terminal)) {
    $("instruction").value = sc.instruction || "";
    if (!S.job || S.job.scene_id !== id) showSceneImages(id, null);
  }
  updateLocalizerNote();
}

async function sceneDetail(id) {
  if (!S.sceneDetail[id]) S.sceneDetail[id] = await get(`/api/v1/scenes/${encodeURIComponent(id)}`);
  return S.sceneDetail[id];
}

async function showSceneImages(sceneId, job) {
  const want = ++S.sceneReq;
  const d = await sceneDetail(sceneId);
  if (want !== S.sceneReq) return;   // a later call (another scene or job) owns the images now
  const img = $("scene-img");
  const src = d.images.color;
  if (img.dataset.src !== src) {
    img.dataset.src = src; img.dataset.loadedScene = "";
    img.onload = () => { if (img.dataset.src === src) img.dataset.loadedScene = sceneId; drawSceneOverlay(S.job); };
    img.src = src;
  }
  const obj = $("object-card");
  obj.hidden = !d.has_object;
  if (d.has_object) {
    const o = $("object-img");
    const osrc = d.has_object_mask ? `${d.images.object_mask_overlay}?v=${Date.now()}` : d.images.object_color;
    if (o.dataset.scene !== sceneId) { o.dataset.scene = sceneId; o.src = osrc; }
  }
  drawSceneOverlay(job);
}

// ------------------------------------------------------------------------------------ jobs
async function refreshHistory() {
  try {
    const { jobs } = await get("/api/v1/jobs?limit=30");
    const ul = $("history");
    ul.innerHTML = "";
    if (!jobs.length) { ul.innerHTML = '<li class="empty">No jobs yet.</li>'; return; }
    for (const j of jobs) {
      const li = document.createElement("li");
      const b = document.createElement("button");
      b.type = "button";
      if (S.job && S.job.id === j.id) b.setAttribute("aria-current", "true");
      const t = new Date(j.created_at * 1000).toLocaleTimeString();
      b.innerHTML = `<span class="h-title"></span><span class="state-badge st-${j.state}">${j.state.replace(/_/g, " ")}</span><span class="h-meta"></span>`;
      b.querySelector(".h-title").textContent = j.instruction;
      b.querySelector(".h-meta").textContent = `${t} · ${j.scene_id} · ${j.localizer.name}${j.revision ? " · rev " + j.revision : ""}`;
      b.addEventListener("click", () => openJob(j.id));
      li.append(b); ul.append(li);
    }
  } catch (e) { /* the history is a convenience; the alert shows real failures */ }
}

async function openJob(id) {
  let job;
  try { job = await get(`/api/v1/jobs/${encodeURIComponent(id)}`); } catch (e) { showAlert(`cannot open job ${id}: ${e.message}`); return; }
  S.stages = {}; S.flight = { phase: null, seen: [], track: null, rate: null };
  writeHash(job.id);
  if ($("scene").value !== job.scene_id) $("scene").value = job.scene_id;
  $("instruction").value = job.instruction;
  renderJob(job);
  followJob(job.id);
  refreshHistory();
}

function followJob(id) {
  if (S.jobES) S.jobES.close();
  const es = new EventSource(`/api/v1/jobs/${encodeURIComponent(id)}/events`);
  S.jobES = es;
  const onJob = (ev) => { const d = JSON.parse(ev.data); const job = d.job || d; if (job.id === id) mergeJob(job); };
  es.addEventListener("snapshot", onJob);
  es.addEventListener("state", (ev) => { onJob(ev); refreshHistory(); });
  es.addEventListener("stage", (ev) => {
    const d = JSON.parse(ev.data);
    if (d.state === "running" && S.job && S.job.state !== "localizing") return;   // a late event of work already done
    S.stages[d.stage] = d; renderStages();
  });
  es.addEventListener("vehicle", (ev) => onFlightEvent(JSON.parse(ev.data)));
  es.addEventListener("abort_requested", (ev) => { const d = JSON.parse(ev.data); setStatusBox("aborting", `Abort sent: the vehicle will ${d.action}.`, "", false); });
  es.addEventListener("notice", (ev) => showAlert(JSON.parse(ev.data).message));
  es.onerror = () => { if (es.readyState === EventSource.CLOSED && S.jobES === es) S.jobES = null; };
}

function mergeJob(job) {
  // every state event carries the whole job (history aside, which the page does not draw): render
  // it as is, unless an answer we already drew is newer (a POST's reply can overtake the stream)
  if (S.job && S.job.id === job.id && S.job.updated_at > job.updated_at) return;
  renderJob(job);
}

function renderJob(job) {
  S.job = job;
  const title = $("job-title"), badge = $("job-state");
  if (!job) {
    title.textContent = "No job open"; badge.textContent = ""; badge.className = "state-badge";
    renderStages(); renderPlan(null); renderConfirm(null); renderFlight(null); setStatusBox(null);
    $("edit-img").hidden = true; $("edit-empty").hidden = false;
    updateAbort(); return;
  }
  title.textContent = `“${job.instruction}”`;
  badge.textContent = job.state.replace(/_/g, " ");
  badge.className = `state-badge st-${job.state}`;
  badge.dataset.state = job.state;
  // the stored record of the current revision is the truth; live stage events only fill in while
  // a localization runs (before any record of it exists)
  if (job.state === "localizing") { if (!S.stages.localize) S.stages.localize = { state: "running" }; }
  else if (job.revision > 0) S.stages = { ...(job.stages || {}) };
  renderStages();
  showSceneImages(job.scene_id, job);
  renderEdit(job);
  renderPlan(job);
  renderConfirm(job);
  renderFlight(job);
  renderStatus(job);
  updateAbort();
  $("scene-img").dataset.clickable = String(job.allowed_actions.includes("override") || job.terminal);
  show3D(job);
}

function renderStages() {
  const ol = $("stages");
  ol.innerHTML = "";
  for (const s of STAGES) {
    const st = S.stages[s] || {};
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

const fmt = (a, n = 3) => (a ? `(${a.map((x) => Number(x).toFixed(n)).join(", ")})` : "–");

const MADE_BY = { localizer: "by the localizer", page: "click on this page", "3d": "click in the 3D view", api: "API call", replay: "replay" };
function madeBy(m) {
  if (!m) return "origin not recorded";
  return (MADE_BY[m.via] || m.via) + (m.session ? ` · view session ${m.session}` : "");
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
  if (moved !== null) rows.push(["Refinement", `${(moved * 100).toFixed(1)} cm: ${esc(rf.message || "")}`]);
  if (r.plan) {
    rows.push(["Duration", `${r.plan.duration_s.toFixed(1)} s (${esc(r.plan.planner)} path)`]);
    rows.push(["Release at", `${fmt(r.release_p_world)} m, t = ${Number(r.t_release_s).toFixed(1)} s`]);
    rows.push(["Approach", `${fmt(r.plan.approach_p_world)} m`]);
  }
  if (r.pe_cm !== undefined) rows.push(["vs ground truth", `${r.pe_cm.toFixed(2)} cm`]);
  box.innerHTML = `<dl>${rows.map(([k, v]) => `<dt>${k}</dt><dd>${v}</dd>`).join("")}</dl>`;
}

function esc(s) { return String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c])); }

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

// messages from the executor often begin with their status ("aborted: operator abort"); shown
// beside that status, the repeat is dropped
function withoutCode(code, message) {
  const m = String(message ?? ""), p = `${code}: `;
  return code && m.startsWith(p) ? m.slice(p.length) : m;
}

function setStatusBox(code, message, todo, ok) {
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

// ------------------------------------------------------------------------------------ confirm (press and hold)
function renderConfirm(job) {
  const btn = $("confirm"), what = $("confirm-what");
  const can = job && job.allowed_actions.includes("confirm") && job.result && job.result.status === "ok";
  const v = S.vehicle;
  let reason = "";
  if (!job) reason = "Nothing to confirm.";
  else if (job.state === "executing") reason = `Flying revision ${job.execution ? job.execution.revision : job.revision}.`;
  else if (!can) reason = job.state === "done" ? "Done." : "Nothing to confirm: no flyable plan.";
  else if (!v || !v.connected) reason = "No vehicle connected: the plan cannot be flown.";
  else if (v.holder_job_id && v.holder_job_id !== job.id) reason = `The vehicle is flying job ${v.holder_job_id}.`;
  else if (!S.token) reason = "No token: open the URL that `aermani-place serve` printed.";
  if (reason) {
    btn.disabled = true; what.textContent = reason;
    return;
  }
  const r = job.result;
  const veh = v.simulated ? "the simulated vehicle" : `the vehicle at ${v.url}`;
  what.textContent = `Fly revision ${job.revision} on ${veh}: go to ${Number(r.plan.approach_p_world[2] - r.release_p_world[2]).toFixed(2)} m above the point, `
    + `descend, release at ${fmt(r.release_p_world, 2)} m, climb. About ${r.plan.duration_s.toFixed(0)} s.`;
  btn.disabled = false;
  btn.dataset.revision = String(job.revision);
  if (!hold) $("confirm-hint").textContent = "Press and hold for 1.5 s (mouse, Space or Enter) to fly.";
}

let hold = null;
function startHold() {
  const btn = $("confirm");
  if (btn.disabled || hold) return;
  const rev = Number(btn.dataset.revision);
  const fill = btn.querySelector(".fill");
  const t0 = performance.now();
  hold = { raf: 0, done: false };
  const step = () => {
    const f = Math.min(1, (performance.now() - t0) / HOLD_MS);
    fill.style.width = `${f * 100}%`;
    if (f >= 1) { hold.done = true; endHold(false); sendConfirm(rev); return; }
    hold.raf = requestAnimationFrame(step);
  };
  $("confirm-hint").textContent = "Keep holding…";
  hold.raf = requestAnimationFrame(step);
}
function endHold(early = true) {
  const btn = $("confirm");
  if (!hold) return;
  cancelAnimationFrame(hold.raf);
  const wasDone = hold.done;
  hold = null;
  btn.querySelector(".fill").style.width = "0";
  if (early && !wasDone) $("confirm-hint").textContent = "Released too early: press and HOLD for 1.5 s to fly.";
}
async function sendConfirm(rev) {
  if (!S.job) return;
  $("confirm").disabled = true;
  $("confirm-hint").textContent = "Confirmed: sending the plan to the vehicle…";
  try {
    const job = await post(`/api/v1/jobs/${S.job.id}/confirm`, { plan_revision: rev });
    showAlert(null); renderJob(job);
  } catch (e) { showAlert(`Confirm refused: ${e.message}`); renderConfirm(S.job); }
}

// ------------------------------------------------------------------------------------ flight
function onFlightEvent(d) {
  const f = S.flight;
  if (d.kind === "phase") { f.phase = d.phase; if (!f.seen.includes(d.phase)) f.seen.push(d.phase); }
  else if (d.kind === "tracking_error") f.track = d.error_m;
  else if (d.kind === "setpoint_rate") f.rate = d;
  else if (d.kind === "position") S.lastPos = d;
  else if (d.kind === "release") f.release = d;
  renderFlight(S.job);
}

function renderFlight(job) {
  const f = S.flight;
  const ol = $("phases");
  const ex = job && job.execution;
  const flown = (ex && ex.result && ex.result.phases) || f.seen;
  const order = [...PHASE_ORDER];
  for (const p of flown) if (!order.includes(p)) order.push(p);
  ol.innerHTML = "";
  if (job && (job.state === "executing" || ex)) {
    for (const p of order) {
      const li = document.createElement("li");
      li.textContent = p;
      if (p === f.phase && job.state === "executing") li.className = "now";
      else if (flown.includes(p)) li.className = ["abort", "link_lost"].includes(p) ? "bad" : "past";
      ol.append(li);
    }
  }
  const facts = $("flight-facts");
  const pos = S.lastPos;
  const rows = [];
  if (job && job.state === "executing") {
    rows.push(["Phase", f.phase || "starting"]);
    if (pos) rows.push(["Gripper at", `${fmt(pos.p_gripper_world, 2)} m`]);
    if (f.rate) rows.push(["Setpoints", `${f.rate.rate_hz.toFixed(1)} Hz (max gap ${f.rate.max_gap_ms.toFixed(0)} ms)`]);
    if (f.track !== null && f.track !== undefined) rows.push(["Tracking error", `${(f.track * 100).toFixed(1)} cm`]);
  }
  facts.innerHTML = rows.map(([k, v]) => `<dt>${k}</dt><dd>${esc(v)}</dd>`).join("")
    || (!ex && !(job && job.state === "executing") ? '<p class="empty">No flight yet: confirm a plan to fly it.</p>' : "");
  const out = $("outcome"), plot = $("height-plot");
  if (ex && ex.result) {
    const r = ex.result, o = ex.outcome || {};
    const ok = r.status === "done";
    const lines = [`<p class="${ok ? "ok" : "bad"}" data-testid="outcome-status">${esc(r.status)}: ${esc(withoutCode(r.status, r.message))}</p>`, "<dl class=\"facts\">"];
    if (r.release_error_m !== null && r.release_error_m !== undefined) lines.push(`<dt>Release error</dt><dd data-testid="release-error">${(r.release_error_m * 100).toFixed(1)} cm from the plan</dd>`);
    if (o.rest_p_world) lines.push(`<dt>Came to rest</dt><dd>${fmt(o.rest_p_world, 3)} m${o.simulated ? " (simulated drop)" : ""}, ${(o.rest_error_m * 100).toFixed(1)} cm from P*</dd>`);
    lines.push(`<dt>Setpoints</dt><dd>${r.setpoint_rate_hz} Hz, p99 ${r.setpoint_interval_p99_ms} ms, max gap ${r.max_gap_ms} ms</dd>`);
    lines.push(`<dt>Flight</dt><dd>${r.duration_s} s</dd></dl>`);
    out.innerHTML = lines.join("");
    if (o.height_plot && plot.dataset.src !== o.height_plot) {
      plot.dataset.src = o.height_plot;
      fetch(o.height_plot).then((x) => (x.ok ? x.text() : "")).then((svg) => { plot.innerHTML = svg; });
    }
  } else { out.innerHTML = ""; plot.innerHTML = ""; plot.dataset.src = ""; }
}

// ------------------------------------------------------------------------------------ vehicle
function openVehicleStream() {
  const es = new EventSource("/api/v1/vehicle/events");
  es.addEventListener("vehicle", (ev) => { S.vehicle = JSON.parse(ev.data); S.lastPosT = performance.now(); renderVehicle(); if (S.job) renderConfirm(S.job); });
  const patch = (k, f) => es.addEventListener(k, (ev) => { const d = JSON.parse(ev.data); if (S.vehicle) f(d); renderVehicle(); });
  patch("position", (d) => { S.vehicle.p_body_world = d.p_body_world; S.vehicle.p_gripper_world = d.p_gripper_world; S.vehicle.link_ok = true; S.lastPosT = performance.now(); });
  patch("flight_mode", (d) => { S.vehicle.flight_mode = d.mode; });
  patch("armed", (d) => { S.vehicle.armed = d.armed; });
  patch("battery", (d) => { S.vehicle.battery = d; });
  patch("link", (d) => { S.vehicle.link_ok = d.ok; });
  es.onerror = () => { S.streamDown = es.readyState !== EventSource.OPEN; renderVehicle(); };
  es.onopen = () => {
    const wasDown = S.streamDown;
    S.streamDown = false; renderVehicle();
    if (wasDown) setup3D();    // the console came back: its old 3D tickets are gone with it
  };
  setInterval(renderVehicle, 1000);
}

function renderVehicle() {
  const v = S.vehicle, ind = $("vehicle-indicator"), word = $("vehicle-word"), det = $("vehicle-detail");
  let cls = "ind-unknown", w = "NO VEHICLE", d = "plans only: nothing can fly";
  const stale = v && v.connected && performance.now() - S.lastPosT > 1500;
  if (S.streamDown) { cls = "ind-bad"; w = "CONSOLE LINK LOST"; d = "the page lost the server; state may be old"; }
  else if (v && v.connected) {
    if (!v.link_ok || stale) { cls = "ind-bad"; w = "LINK LOST"; d = `no telemetry for ${((performance.now() - S.lastPosT) / 1000).toFixed(1)} s`; }
    else if (v.holder_job_id) { cls = "ind-busy"; w = "FLYING"; d = `job ${v.holder_job_id}`; }
    else { cls = "ind-ok"; w = v.armed ? "READY · ARMED" : "READY"; d = `${v.simulated ? "simulated vehicle" : v.url} · ${v.flight_mode || "?"}`; }
  }
  ind.className = `indicator ${cls}`; word.textContent = w; det.textContent = d;
  const facts = $("vehicle-facts");
  if (v && v.connected) {
    const b = v.battery ? `${v.battery.remaining_percent.toFixed(0)} %` : "–";
    facts.innerHTML = `mode <b>${esc(v.flight_mode || "–")}</b> · ${v.armed ? "<b>armed</b>" : "disarmed"} · gripper <b>${esc(fmt(v.p_gripper_world, 2))}</b> m · battery <b>${b}</b>`;
  } else facts.textContent = v && v.last_error ? `last error: ${v.last_error}` : "";
}

// ------------------------------------------------------------------------------------ abort
function updateAbort() {
  const b = $("abort");
  const job = S.job;
  const active = job && job.allowed_actions.includes("abort");
  b.setAttribute("aria-disabled", String(!active && !(S.vehicle && S.vehicle.holder_job_id)));
  b.title = active ? (job.state === "executing" ? `Abort the flight: the vehicle will ${S.vehicle ? S.vehicle.abort_action : "hold"} (Esc)` : "Abort this job (Esc)")
                   : "Nothing to abort now (Esc)";
}
async function doAbort() {
  const job = S.job;
  const target = job && job.allowed_actions.includes("abort") ? job.id : S.vehicle && S.vehicle.holder_job_id;
  if (!target) { showAlert("Nothing to abort: no job is running or flying."); return; }
  try {
    const j = await post(`/api/v1/jobs/${target}/abort`, { reason: "operator abort (console)" });
    if (S.job && S.job.id === j.id) renderJob(j);
    setStatusBox("abort", j.state === "executing" ? `Abort sent: the vehicle will ${S.vehicle ? S.vehicle.abort_action : "hold"}.` : "Job aborted.", "", false);
  } catch (e) { showAlert(`Abort failed: ${e.message}`); }
}

// ------------------------------------------------------------------------------------ scene clicks
function imagePixel(img, ev) {
  const r = img.getBoundingClientRect();
  const u = ((ev.clientX - r.left) / r.width) * img.naturalWidth;
  const v = ((ev.clientY - r.top) / r.height) * img.naturalHeight;
  return [Math.max(0, Math.min(img.naturalWidth - 1, u)), Math.max(0, Math.min(img.naturalHeight - 1, v))];
}

async function onSceneClick(ev) {
  const img = $("scene-img");
  if (!img.naturalWidth || !S.token) return;
  if (img.dataset.loadedScene !== $("scene").value) { showAlert("The scene image is still loading: click again in a moment."); return; }
  const px = imagePixel(img, ev);
  const job = S.job;
  try {
    if (job && job.scene_id === $("scene").value && job.allowed_actions.includes("override")) {
      const j = await post(`/api/v1/jobs/${job.id}/override`, { pixel: px, via: "page" });
      showAlert(null); renderJob(j); refreshHistory();
    } else if (!job || job.terminal || job.scene_id !== $("scene").value || ["done", "aborted"].includes(job.state)) {
      await createJob({ name: "click", config: { pixel: px } });
    } else {
      showAlert(`The point cannot be changed while the job is ${job.state.replace(/_/g, " ")}.`);
    }
  } catch (e) { showAlert(`Click not used: ${e.message}`); }
}

function drawSceneOverlay(job) {
  const svg = $("scene-overlay"), img = $("scene-img");
  const d = job && S.sceneDetail[job.scene_id];
  if (!d || !job.result) { svg.innerHTML = ""; return; }
  const W = d.intrinsics.width, H = d.intrinsics.height;
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  const proj = projector(d);
  const r = job.result;
  const parts = [];
  const R = Math.max(8, W * 0.018);
  if (r.trajectory && r.trajectory.length) {
    const colors = { transit: "#58a6ff", descent: "#f0883e", release: "#3fb950", retract: "#a371f7" };
    let prev = null;
    for (const s of r.trajectory) {
      const q = proj(s.p_world);
      if (q && prev) parts.push(`<line x1="${prev[0]}" y1="${prev[1]}" x2="${q[0]}" y2="${q[1]}" stroke="${colors[s.phase] || "#fff"}" stroke-width="${R / 4}" stroke-linecap="round" opacity=".9"/>`);
      prev = q;
    }
  }
  const pi = r.p_init_world && proj(r.p_init_world), ps = r.p_star_world && proj(r.p_star_world);
  if (r.pixel) parts.push(`<circle cx="${r.pixel[0]}" cy="${r.pixel[1]}" r="${R}" fill="none" stroke="#000" stroke-width="${R / 3}"/><circle cx="${r.pixel[0]}" cy="${r.pixel[1]}" r="${R}" fill="none" stroke="#ff00ff" stroke-width="${R / 5}"/>`);
  if (ps && pi && Math.hypot(ps[0] - pi[0], ps[1] - pi[1]) > 2) parts.push(`<circle cx="${ps[0]}" cy="${ps[1]}" r="${R / 2}" fill="#ffd33d" stroke="#000" stroke-width="2"/>`);
  svg.innerHTML = parts.join("");
  void img;
}

function projector(d) {
  const T = d.T_world_cam, K = d.intrinsics;
  // p_cam = R^T (p_world - t)
  return (p) => {
    const dx = p[0] - T[0][3], dy = p[1] - T[1][3], dz = p[2] - T[2][3];
    const x = T[0][0] * dx + T[1][0] * dy + T[2][0] * dz, y = T[0][1] * dx + T[1][1] * dy + T[2][1] * dz, z = T[0][2] * dx + T[1][2] * dy + T[2][2] * dz;
    if (z <= 0.01) return null;
    return [(K.fx * x) / z + K.cx, (K.fy * y) / z + K.cy];
  };
}

// ------------------------------------------------------------------------------------ object segmentation
let drag = null;
function objectDown(ev) {
  const img = $("object-img");
  if (!img.naturalWidth) return;
  drag = { p0: imagePixel(img, ev), x0: ev.clientX, y0: ev.clientY };
}
async function objectUp(ev) {
  const img = $("object-img");
  if (!drag || !S.token) { drag = null; return; }
  const p1 = imagePixel(img, ev);
  const moved = Math.hypot(ev.clientX - drag.x0, ev.clientY - drag.y0) > 6;
  const body = moved ? { box: [Math.min(drag.p0[0], p1[0]), Math.min(drag.p0[1], p1[1]), Math.max(drag.p0[0], p1[0]), Math.max(drag.p0[1], p1[1])] }
                     : { points: [drag.p0] };
  drag = null;
  const sid = $("scene").value;
  $("segment-status").textContent = "segmenting…";
  try {
    const r = await post(`/api/v1/scenes/${encodeURIComponent(sid)}/segment`, { ...body, backend: "tabletop", save: true });
    $("segment-status").textContent = r.status === "ok" ? `mask stored (${r.mask_pixels} px, ${r.backend}); new jobs on this scene use it` : `${r.status}: ${r.message}`;
    if (r.saved) { delete S.sceneDetail[sid]; img.src = `${r.overlay_url}?v=${Date.now()}`; }
  } catch (e) { $("segment-status").textContent = `segmentation refused: ${e.message}`; }
}

// ------------------------------------------------------------------------------------ 3D view
function webglAvailable() {
  try { const c = document.createElement("canvas"); return !!(c.getContext("webgl2") || c.getContext("webgl")); } catch { return false; }
}
// The 3D view comes through the console's own origin (/view3d/t/<ticket>/): a ticket from an
// authenticated POST opens its WebSocket, since a browser cannot send the token on one.
async function setup3D() {
  const frame = $("view3d"), off = $("view3d-off");
  const say = (text, note) => { frame.hidden = true; off.hidden = false; off.textContent = text; if (note) $("view3d-note").textContent = note; };
  if (!S.info || !S.info.view3d) return say("3D view off on this server; everything else works.");
  if (!webglAvailable()) return say("3D view unavailable: this browser has no WebGL. Everything else on this page works.", "disabled");
  if (!S.token) return say("3D view needs the operator's token: open the URL that `aermani-place serve` printed.", "no token");
  try {
    const t = await post("/api/v1/view3d/ticket");
    frame.src = `${t.path}?hideViserLogo`;
    frame.hidden = false; off.hidden = true;
    S.viewShown = null;
    $("view3d-note").textContent = `click the scene here to override the point too · view session ${t.session}`;
  } catch (e) { say(`3D view not opened: ${e.message}`, "not opened"); }
}
async function show3D(job) {
  if (!job || !S.token || !S.info || !S.info.view3d) return;
  const key = `${job.id}:${job.revision}`;
  if (S.viewShown === key) return;
  S.viewShown = key;
  try { await post("/api/v1/view", { job_id: job.id }); } catch { S.viewShown = null; }
}

// ------------------------------------------------------------------------------------ run
async function createJob(localizer) {
  const opts = {};
  const num = (id) => { const v = $(id).value; return v === "" ? undefined : Number(v); };
  if (num("h_offset") !== undefined) opts.h_offset_m = num("h_offset");
  if (num("delta") !== undefined) opts.release_delta_m = num("delta");
  if (num("clearance") !== undefined) opts.clearance_m = num("clearance");
  const body = { scene_id: $("scene").value, instruction: $("instruction").value || null, localizer, options: opts };
  const job = await post("/api/v1/jobs", body);
  showAlert(null);
  S.stages = {}; S.flight = { phase: null, seen: [], track: null, rate: null };
  writeHash(job.id);
  renderJob(job); followJob(job.id); refreshHistory();
  return job;
}

function bindControls() {
  $("run-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const name = $("localizer").value;
    try { await createJob({ name, config: {} }); } catch (e) { showAlert(`Run refused: ${e.message}`); }
  });
  $("scene").addEventListener("change", () => { if (S.job && S.job.scene_id !== $("scene").value) { if (S.jobES) S.jobES.close(); renderJob(null); writeHash(null); } onSceneChange(); });
  $("localizer").addEventListener("change", updateLocalizerNote);
  $("scene-img").addEventListener("click", onSceneClick);
  $("abort").addEventListener("click", doAbort);
  document.addEventListener("keydown", (ev) => {
    if (ev.key === "Escape") { ev.preventDefault(); doAbort(); }
  });
  const c = $("confirm");
  c.addEventListener("pointerdown", (ev) => { ev.preventDefault(); startHold(); });
  c.addEventListener("pointerup", () => endHold(true));
  c.addEventListener("pointerleave", () => endHold(true));
  c.addEventListener("keydown", (ev) => { if ((ev.key === " " || ev.key === "Enter") && !ev.repeat) { ev.preventDefault(); startHold(); } });
  c.addEventListener("keyup", (ev) => { if (ev.key === " " || ev.key === "Enter") endHold(true); });
  c.addEventListener("click", (ev) => ev.preventDefault());  // a single click never confirms
  const o = $("object-img");
  o.addEventListener("pointerdown", (ev) => { ev.preventDefault(); objectDown(ev); });
  o.addEventListener("pointerup", objectUp);
  $("upload-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const fd = new FormData(ev.target);
    for (const [k, v] of [...fd.entries()]) if ((v instanceof File && !v.size) || v === "") fd.delete(k);
    try {
      const sc = await request("POST", "/api/v1/scenes", fd, true);
      const { scenes } = await get("/api/v1/scenes");
      S.scenes = scenes; fillScenes(); $("scene").value = sc.id; onSceneChange();
      showAlert(null);
    } catch (e) { showAlert(`Upload refused: ${e.message}`); }
  });
}

boot();
