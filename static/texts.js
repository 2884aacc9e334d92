// Words for the operator: what a status means and what to do about it.
export const STAGES = ["localize", "ground", "object", "scene", "refine", "plan"];
export const PHASE_ORDER = ["offboard", "takeoff", "transit", "settle", "descent", "release", "retract", "hold"];

const TODO = {
  no_marker: "The model drew no dot. Run again, pick another model, or click the placement point on the scene image.",
  ambiguous_marker: "The edit has more than one candidate dot. Click the right one on the scene image, or run again.",
  faint_marker: "The dot is too faint to trust. Click the point on the scene image, or run again.",
  scene_distorted: "The model changed the scene, not only added a dot. Run again or pick another model, or click the point.",
  object_hallucinated: "The model added an object to the scene. Run again or pick another model, or click the point.",
  marker_out_of_view: "The model put the dot where its edit shows none of your image (it cropped or padded the view). Retry asking for the input's framing, pick another model, or click the point.",
  editor_error: "The model call failed. Retry, or pick another model, or click the point.",
  editor_blocked: "The provider's safety filter refused the image. Pick another model or click the point.",
  editor_timeout: "The model did not answer in time. Retry, or click the point.",
  editor_auth: "The model's key was refused. Fix the key in the server's environment, or click the point.",
  editor_quota: "The provider's quota is used up. Wait, pick another model, or click the point.",
  editor_malformed: "The model's answer could not be read. Retry or pick another model, or click the point.",
  no_depth: "There is no depth reading at that point. Click a nearby point on a surface the camera saw.",
  off_surface: "That point is not on a surface the object can rest on. Click a flat, visible surface.",
  no_collision_free_point: "No free spot for the object near that point. Click a more open spot.",
  plan_failed: "No safe path to that point. Click another point, or raise the approach height.",
  no_object: "No object under that click or box. Click the object itself, or drag a box around it.",
  ambiguous_object: "More than one object fits that prompt. Click the object itself.",
  bad_prompt: "That prompt cannot be used here (outside the image, or a name this segmenter cannot read). Click the object.",
  segmenter_error: "The segmenter failed. Retry, or pick another segmenter.",
  position_quality: "The vehicle's position estimate cannot place within the tolerance: fly with motion capture, VIO or RTK (a pose source), or coarsen the tolerance.",
  setpoint_stall: "The vehicle stopped receiving setpoints; it was put in Hold. Check the link, then re-plan and confirm.",
  invalid_input: "The input was refused. Read the message, fix it, and try again.",
  interrupted: "The console stopped while this job was running; nothing was resumed. Click the scene image to plan again, then confirm.",
  aborted: "The job was aborted. Start a new one when ready.",
};

export function explain(status, message) {
  return TODO[status] || (message ? "" : "Something went wrong: see the message.");
}

// messages from the executor often begin with their status ("aborted: operator abort"); shown
// beside that status, the repeat is dropped
export function withoutCode(code, message) {
  const m = String(message ?? ""), p = `${code}: `;
  return code && m.startsWith(p) ? m.slice(p.length) : m;
}

const MADE_BY = { localizer: "by the localizer", page: "click on this page", "3d": "click in the 3D view", api: "API call", replay: "replay" };
export function madeBy(m) {
  if (!m) return "origin not recorded";
  return (MADE_BY[m.via] || m.via) + (m.session ? ` · view session ${m.session}` : "");
}

// The object's yaw in a plan (refinement's), and what it says about it.
const REASONS = { held: "as held", turned_to_fit: "turned to fit", aligned_with_container: "along the container",
  turned_and_moved: "turned and moved", kept: "kept (instruction)", operator: "set by you" };

export function yawOf(r) {
  const rf = r && r.refinement;
  return rf && typeof rf.yaw_deg === "number" ? { yaw: rf.yaw_deg, turn: rf.turn_deg || 0, reason: rf.yaw_reason } : null;
}

export function yawReason(reason) { return REASONS[reason] || reason || ""; }

// "turn +35° (to yaw 125° world) in the transit, " for Confirm's text; "" when the plan does not turn
export function turnText(r) {
  const y = yawOf(r);
  if (!y || Math.abs(y.turn) < 0.5) return "";
  return `turn ${y.turn > 0 ? "+" : ""}${y.turn.toFixed(0)}° (to yaw ${y.yaw.toFixed(0)}° world) in the transit, `;
}

