// Abort (Esc): always visible, one press. It cancels a localization, drops a plan, or stops the
// flight (the vehicle holds or climbs); with no job open it aborts whichever job flies the vehicle.
import { post, showAlert } from "./api.js";
import { $ } from "./dom.js";
import { setStatusBox } from "./job.js";
import * as store from "./state.js";

const vehicleAction = () => { const v = store.get("vehicle"); return v ? v.abort_action : "hold"; };

export function updateAbort() {
  const b = $("abort"), job = store.get("job"), v = store.get("vehicle");
  const active = job && job.allowed_actions.includes("abort");
  b.setAttribute("aria-disabled", String(!active && !(v && v.holder_job_id)));
  b.title = active ? (job.state === "executing" ? `Abort the flight: the vehicle will ${vehicleAction()} (Esc)` : "Abort this job (Esc)")
                   : "Nothing to abort now (Esc)";
}

async function doAbort() {
  const job = store.get("job"), v = store.get("vehicle");
  const target = job && job.allowed_actions.includes("abort") ? job.id : v && v.holder_job_id;
  if (!target) { showAlert("Nothing to abort: no job is running or flying."); return; }
  try {
    const j = await post(`/api/v1/jobs/${target}/abort`, { reason: "operator abort (console)" });
    const open = store.get("job");
    if (open && open.id === j.id) store.set("job", j);
    setStatusBox("abort", j.state === "executing" ? `Abort sent: the vehicle will ${vehicleAction()}.` : "Job aborted.", "", false);
  } catch (e) { showAlert(`Abort failed: ${e.message}`); }
}

export function bindAbort() {
  $("abort").addEventListener("click", doAbort);
  document.addEventListener("keydown", (ev) => {
    if (ev.key === "Escape") { ev.preventDefault(); doAbort(); }
  });
}
