// The confirm bar: says what will fly (target, height, duration) and flies it only after a
// deliberate 1.5 s press and hold (mouse, Space or Enter); a single click or an early release
// never confirms. The request names the revision shown, so what was shown is what runs.
import { post, showAlert } from "./api.js";
import { $, fmt } from "./dom.js";
import * as store from "./state.js";
import { fenceText } from "./vehicle.js";

const HOLD_MS = 1500;
const HINT = "Press and hold for 1.5 s (mouse, Space or Enter) to fly.";
let hold = null;       // the press in progress: { raf, done }

function refusal(job, v) {
  const can = job && job.allowed_actions.includes("confirm") && job.result && job.result.status === "ok";
  if (!job) return "Nothing to confirm.";
  if (job.state === "executing") return `Flying revision ${job.execution ? job.execution.revision : job.revision}.`;
  if (!can) return job.state === "done" ? "Done." : "Nothing to confirm: no flyable plan.";
  if (!v || !v.connected) return "No vehicle connected: the plan cannot be flown.";
  if (v.holder_job_id && v.holder_job_id !== job.id) return `The vehicle is flying job ${v.holder_job_id}.`;
  if (v.can_fly === false) return v.fly_refusal;
  if (v.ready === false) return "The vehicle is still coming up (pose source, parameters): wait for READY.";
  if (v.position_quality && v.position_quality.supports_tolerance === false) return v.position_quality.fix;
  if (!store.get("token")) return "No token: open the URL that `aermani-place serve` printed.";
  return "";
}

// The transit stretch the scene camera did not see free is named before the hold, with where it is drawn.
export function unseenText(plan) {
  const m = plan && plan.unseen_transit_m;
  return m > 0.005 ? ` ${m.toFixed(2)} m of the transit crosses space the camera has not seen (dashed crimson on the scene image and in 3D).` : "";
}

export function renderConfirm(job) {
  const btn = $("confirm"), what = $("confirm-what");
  const v = store.get("vehicle");
  const reason = refusal(job, v);
  if (reason) { btn.disabled = true; what.textContent = reason; return; }
  const r = job.result;
  const veh = v.simulated ? "the simulated vehicle" : `the vehicle at ${v.url}`;
  const p = v.profile;
  const prof = p ? ` with profile "${p.name}" (fence ${fenceText(p.fence)}, pose source ${p.pose_source}, `
    + `tolerance ${(p.placement_tolerance_m * 100).toFixed(1)} cm)` : "";
  what.textContent = `Fly revision ${job.revision} on ${veh}${prof}: go to ${Number(r.plan.approach_p_world[2] - r.release_p_world[2]).toFixed(2)} m above the point, `
    + `descend, release at ${fmt(r.release_p_world, 2)} m, climb${r.plan.returns_to_start ? ", fly back to the viewpoint and look" : ""}. `
    + `About ${r.plan.duration_s.toFixed(0)} s.`
    + unseenText(r.plan);
  btn.disabled = false;
  btn.dataset.revision = String(job.revision);
  if (!hold) $("confirm-hint").textContent = HINT;
}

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
  if (!hold) return;
  cancelAnimationFrame(hold.raf);
  const wasDone = hold.done;
  hold = null;
  $("confirm").querySelector(".fill").style.width = "0";
  if (early && !wasDone) $("confirm-hint").textContent = "Released too early: press and HOLD for 1.5 s to fly.";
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
  const c = $("confirm");
  c.addEventListener("pointerdown", (ev) => { ev.preventDefault(); startHold(); });
  c.addEventListener("pointerup", () => endHold(true));
  c.addEventListener("pointerleave", () => endHold(true));
  c.addEventListener("keydown", (ev) => { if ((ev.key === " " || ev.key === "Enter") && !ev.repeat) { ev.preventDefault(); startHold(); } });
  c.addEventListener("keyup", (ev) => { if (ev.key === " " || ev.key === "Enter") endHold(true); });
  c.addEventListener("click", (ev) => ev.preventDefault());  // a single click never confirms
}
