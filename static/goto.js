// Go to a viewpoint (the camera panel): "Plan move" asks the console for a move of the vehicle from
// where it is to x, y, z (and a heading) - nothing moves - and says what would fly; only the same
// 1.5 s press and hold as Confirm (confirm.js's bindHold) on "Confirm move" flies it.
import { post, showAlert } from "./api.js";
import { bindHold } from "./confirm.js";
import { $ } from "./dom.js";
import * as store from "./state.js";

const HINT = "Press and hold for 1.5 s (mouse, Space or Enter) to fly it; nothing moves until then.";
let hold = null;

function num(id) {
  const s = $(id).value.trim();
  return s === "" ? null : Number(s);
}

const xyz = (p) => `(${p.map((x) => x.toFixed(2)).join(", ")})`;

function renderMove(m) {
  const btn = $("goto-confirm"), what = $("goto-what");
  const pending = m && m.state === "pending";
  btn.disabled = !pending || !store.get("token");
  btn.dataset.move = pending ? m.id : "";
  if (!m) return;
  const v = store.get("vehicle");
  const veh = v && v.simulated ? "the simulated vehicle" : "the vehicle";
  const yaw = m.yaw_deg === null || m.yaw_deg === undefined ? "" : `, heading ${m.yaw_deg.toFixed(0)}°`;
  if (pending) {
    what.textContent = `Move ${veh} to ${xyz(m.position_m)} m${yaw}, about ${Math.max(1, Math.round(m.duration_s))} s.`;
    if (!hold.active()) $("goto-hint").textContent = HINT;
  } else if (m.state === "flying") {
    what.textContent = `Moving ${veh} to ${xyz(m.position_m)} m…`;
    $("goto-hint").textContent = "Abort: Cancel move (it stops where it is and holds).";
  } else what.textContent = `Move to ${xyz(m.position_m)} m: ${m.state} (${m.message}).`;
  $("goto-cancel").disabled = !(pending || m.state === "flying") || !store.get("token");
  $("goto-cancel").dataset.move = m.id;
}

async function planMove(ev) {
  ev.preventDefault();
  const p = ["goto-x", "goto-y", "goto-z"].map(num), yaw = num("goto-yaw");
  if (p.some((x) => x === null || !Number.isFinite(x))) { $("goto-what").textContent = "Give x, y and z in metres."; return; }
  try {
    renderMove(await post("/api/v1/vehicle/goto", yaw === null ? { position_m: p } : { position_m: p, yaw_deg: yaw }));
    showAlert(null);
  } catch (e) { renderMove(null); $("goto-what").textContent = `Move refused: ${e.message}`; }
}

async function act(id, verb) {
  if (!id) return;
  try { renderMove(await post(`/api/v1/vehicle/goto/${id}/${verb}`)); showAlert(null); } catch (e) {
    $("goto-what").textContent = `${verb === "confirm" ? "Confirm" : "Cancel"} refused: ${e.message}`;
    showAlert(`Move ${verb} refused: ${e.message}`);
  }
}

export function bindGoto() {
  const v = store.get("vehicle");
  $("goto-form").addEventListener("submit", planMove);
  hold = bindHold($("goto-confirm"), $("goto-hint"), (d) => act(d.move, "confirm"),
                  "Released too early: press and HOLD for 1.5 s to move.");
  $("goto-cancel").addEventListener("click", () => act($("goto-cancel").dataset.move, "cancel"));
  store.on("vehicle", (veh) => renderMove(veh && veh.move));
  $("goto-plan").disabled = !store.get("token");
  renderMove(v && v.move);
}
