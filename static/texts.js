// Words for the operator: what a status means and what to do about it.
export const STAGES = ["localize", "ground", "object", "scene", "refine", "plan"];
export const PHASE_ORDER = ["offboard", "takeoff", "transit", "settle", "descent", "release", "retract", "hold"];

const TODO = {
  no_marker: "The model drew no dot. Run again, pick another model, or click the placement point on the scene image.",
  ambiguous_marker: "The edit has more than one candidate dot. Click the right one on the scene image, or run again.",
  faint_marker: "The dot is too faint to trust. Click the point on the scene image, or run again.",
  scene_distorted: "The model changed the scene, not only added a dot. Run again or pick another model, or click the point.",
  object_hallucinated: "The model added an object to the scene. Run again or pick another model, or click the point.",
  marker_outside_edit: "The model cropped the view where it put the dot. Pick another model or click the point.",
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
  invalid_input: "The input was refused. Read the message, fix it, and try again.",
  interrupted: "The console stopped while this job was running; nothing was resumed. Click the scene image to plan again, then confirm.",
  aborted: "The job was aborted. Start a new one when ready.",
};

export function explain(status, message) {
  return TODO[status] || (message ? "" : "Something went wrong: see the message.");
}
