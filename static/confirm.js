// The confirm bar: says what will fly (target, height, duration) and flies it only after a
// deliberate 1.5 s press and hold (mouse, Space or Enter); a single click or an early release
// never confirms. The request names the revision shown, so what was shown is what runs.
import { post, showAlert } from "./api.js";
import { $, fmt } from "./dom.js";
import * as store from "./state.js";
import { turnText } from "./texts.js";
import { fenceText } from "./vehicle.js";

const HOLD_MS = 1500;
const HINT = "Press and hold for 1.5 s (mouse, Space or Enter) to fly.";
let hold = null;       // the Confirm button's hold (bindHold)

function refusal(job, v) {
  const can = job && job.allowed_actions.includes("confirm") && job.result && job.result.status === "ok";
  if (!job) return "Nothing to confirm.";
  if (job.state === "executing") return `Flying revision ${job.execution ? job.execution.revision : job.revision}.`;
  if (!can) return job.state === "done" ? "Done." : "Nothing to confirm: no flyable plan.";
  if (!v || !v.connected) return "No vehicle connected: the plan cannot be flown.";
  if (v.holder_job_id && v.holder_job_id.startsWith("move-")) return "The vehicle is moving to a viewpoint: wait for it or cancel the move.";
  if (v.holder_job_id && v.holder_job_id !== job.id) return `The vehicle is flying job ${v.holder_job_id}.`;
  if (v.can_fly === false) return v.fly_refusal;
  if (v.ready === false) return "The vehicle is still coming up (pose source, parameters): wait for READY.";
  if (v.position_quality && v.position_quality.supports_tolerance === false) return v.position_quality.fix;
  if (!store.get("token")) return "No token: open the URL that `aermani-place serve` printed.";
  return "";
}

// A planner's request to confirm this revision, and the operator's Decline (nothing flies; the
// planner waiting on the answer is told). Both are about the current revision only.
function renderDecision(job) {
  const req = $("confirm-request"), dec = $("decline");
  const open = job && job.state === "awaiting_confirmation";
  const r = open && job.confirmation_request && job.confirmation_request.revision === job.revision ? job.confirmation_request : null;
  const d = open && job.declined && job.declined.revision === job.revision ? job.declined : null;
  req.hidden = !r && !d;
  if (d) req.textContent = `You declined revision ${d.revision}: ${d.reason}.`;
  else if (r) req.textContent = `${r.by} asks you to confirm revision ${r.revision}${r.note ? `: ${r.note}` : "."}`;
  dec.disabled = !open || !!d || !store.get("token");
  dec.dataset.revision = open ? String(job.revision) : "";
}

async function sendDecline() {
  const job = store.get("job"), rev = Number($("decline").dataset.revision);
  if (!job || !$("decline").dataset.revision) return;
  try {
    const j = await post(`/api/v1/jobs/${job.id}/decline`, { plan_revision: rev, reason: "declined by the operator in the console" });
    showAlert(null); store.set("job", j);
  } catch (e) { showAlert(`Decline refused: ${e.message}`); }
}

// The transit stretch the scene camera did not see free is named before the hold, with where it is drawn.
export function unseenText(plan) {
  const m = plan && plan.unseen_transit_m;
  return m > 0.005 ? ` ${m.toFixed(2)} m of the transit crosses space the camera has not seen (dashed crimson on the scene image and in 3D).` : "";
}

export function renderConfirm(job) {
  renderDecision(job);
  const btn = $("confirm"), what = $("confirm-what");
  const v = store.get("vehicle");
  const reason = refusal(job, v);
  if (reason) { btn.disabled = true; what.textContent = reason; return; }
  const r = job.result;
  const veh = v.simulated ? "the simulated vehicle" : `the vehicle at ${v.url}`;
  const p = v.profile;
  const prof = p ? ` with profile "${p.name}" (fence ${fenceText(p.fence)}, pose source ${p.pose_source}, `
    + `tolerance ${(p.placement_tolerance_m * 100).toFixed(1)} cm)` : "";
  what.textContent = `Fly revision ${job.revision} on ${veh}${prof}: ${turnText(r)}go to ${Number(r.plan.approach_p_world[2] - r.release_p_world[2]).toFixed(2)} m above the point, `
    + `descend, release at ${fmt(r.release_p_world, 2)} m, climb${r.plan.returns_to_start ? ", fly back to the viewpoint and look" : ""}. `
    + `About ${r.plan.duration_s.toFixed(0)} s.`
    + unseenText(r.plan);
  btn.disabled = false;
  btn.dataset.revision = String(job.revision);
  if (!hold || !hold.active()) $("confirm-hint").textContent = HINT;
}

// A deliberate press and hold of HOLD_MS on `btn` (mouse, Space or Enter) calls done(dataset as it
// was at the press); a single click or an early release never does. Shared by every hold-to-confirm
// button (this bar's Confirm, the camera panel's Confirm move).
export function bindHold(btn, hint, done, early = "Released too early: press and HOLD for 1.5 s to fly.") {
  let h = null;
  const start = () => {
    if (btn.disabled || h) return;
    const data = { ...btn.dataset }, fill = btn.querySelector(".fill"), t0 = performance.now();
    h = { raf: 0, done: false };
    btn.classList.add("holding");   // styled, and how a test knows the hold is still running
    const step = () => {
      const f = Math.min(1, (performance.now() - t0) / HOLD_MS);
      fill.style.width = `${f * 100}%`;
      if (f >= 1) { h.done = true; end(false); done(data); return; }
      h.raf = requestAnimationFrame(step);
    };
    hint.textContent = "Keep holding…";
    h.raf = requestAnimationFrame(step);
  };
  const end = (wasEarly = true) => {
    if (!h) return;
    cancelAnimationFrame(h.raf);
    const wasDone = h.done;
    h = null;
    btn.classList.remove("holding");
    btn.querySelector(".fill").style.width = "0";
    if (wasEarly && !wasDone) hint.textContent = early;
  };
  // The pointer is captured for the hold: the page moving under a still pointer (telemetry text
  // re-wrapping, a panel re-rendering) must not end it; the operator moving off the button does.
  btn.addEventListener("pointerdown", (ev) => {
    ev.preventDefault();
    if (btn.disabled) return;
    try { btn.setPointerCapture(ev.pointerId); } catch { /* a synthetic event without a live pointer */ }
    start();
  });
  btn.addEventListener("pointerup", () => end(true));
  btn.addEventListener("pointercancel", () => end(true));
  btn.addEventListener("lostpointercapture", () => end(true));
  btn.addEventListener("pointermove", (ev) => {
    if (!h) return;
    const r = btn.getBoundingClientRect();
    if (ev.clientX < r.left || ev.clientX > r.right || ev.clientY < r.top || ev.clientY > r.bottom) end(true);
  });
  btn.addEventListener("keydown", (ev) => { if ((ev.key === " " || ev.key === "Enter") && !ev.repeat) { ev.preventDefault(); start(); } });
  btn.addEventListener("keyup", (ev) => { if (ev.key === " " || ev.key === "Enter") end(true); });
  btn.addEventListener("click", (ev) => ev.preventDefault());  // a single click never confirms
  return { active: () => h !== null };
}

async function sendConfirm(rev) {
  const job = store.get("job");
  if (!job) return;
  $("confirm").disabled = true;
  $("confirm-hint").textContent = "Confirmed: sending the plan to the vehicle…";
  try {
    const j = await post(`/api/v1/jobs/${job.id}/confirm`, { plan_revision: rev });
    showAlert(null); store.set("job", j);
  } catch (e) { showAlert(`Confirm refused: ${e.message}`); renderConfirm(store.get("job")); }
}

export function bindConfirm() {
  $("decline").addEventListener("click", sendDecline);
  hold = bindHold($("confirm"), $("confirm-hint"), (d) => sendConfirm(Number(d.revision)));
}
