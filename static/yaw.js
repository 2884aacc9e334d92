// The object's yaw: what refinement chose (or the operator set), and the keys and buttons that set
// another - each a new plan revision from the same point, like a click override. "[" turns the
// object 15 deg counter-clockwise seen from above (+ yaw, world frame), "]" clockwise; the field
// takes a yaw in degrees (Enter or "Set yaw"). Keys count only outside text fields.
import { post, showAlert } from "./api.js";
import { $ } from "./dom.js";
import { refreshHistory } from "./job.js";
import * as store from "./state.js";
import { yawOf, yawReason } from "./texts.js";

const STEP_DEG = 15;
const wrap = (a) => { const w = ((a % 360) + 360) % 360; return w > 180 ? w - 360 : w; };

function canTurn(job) {
  return job && store.get("token") && job.allowed_actions.includes("override") && Array.isArray(job.pixel);
}

export function renderYaw(job) {
  const box = $("yaw-ctl");
  if (!canTurn(job)) { box.hidden = true; return; }
  box.hidden = false;
  const y = yawOf(job.result);
  const input = $("yaw-input");
  if (y && document.activeElement !== input) input.value = String(Math.round(y.yaw * 10) / 10);
  $("yaw-now").textContent = y ? `${y.yaw.toFixed(1)}° world · turn ${y.turn > 0 ? "+" : ""}${y.turn.toFixed(1)}° · ${yawReason(y.reason)}`
    : "no yaw in this plan";
}

async function setYaw(yawDeg) {
  const job = store.get("job");
  if (!canTurn(job) || !Number.isFinite(yawDeg)) return;
  try {
    const j = await post(`/api/v1/jobs/${job.id}/override`, { yaw_deg: wrap(yawDeg), via: "page" });
    showAlert(null); store.set("job", j); refreshHistory();
  } catch (e) { showAlert(`Yaw not used: ${e.message}`); }
}

function turnBy(stepDeg) {
  const job = store.get("job"), y = yawOf(job && job.result);
  const from = y ? y.yaw : Number($("yaw-input").value);
  if (Number.isFinite(from)) setYaw(from + stepDeg);
}

export function bindYaw() {
  $("yaw-left").addEventListener("click", () => turnBy(STEP_DEG));
  $("yaw-right").addEventListener("click", () => turnBy(-STEP_DEG));
  $("yaw-set").addEventListener("click", () => setYaw(Number($("yaw-input").value)));
  $("yaw-input").addEventListener("keydown", (ev) => { if (ev.key === "Enter") { ev.preventDefault(); setYaw(Number(ev.target.value)); } });
  document.addEventListener("keydown", (ev) => {
    if (ev.repeat || ev.ctrlKey || ev.metaKey || ev.altKey || ev.target.closest("input, textarea, select")) return;
    if (ev.key === "[") { ev.preventDefault(); turnBy(STEP_DEG); } else if (ev.key === "]") { ev.preventDefault(); turnBy(-STEP_DEG); }
  });
}
