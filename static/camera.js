// The drone's camera: a low-rate live preview (the next frame is asked for only once the last one
// has loaded, and not while the page is hidden: the server renders on demand) and Capture, which
// stores the current frame as a scene, selects it and shows it in the 3D view. A recording as the
// camera has a time slider instead of the live preview (recording.js); Capture takes its time.
import { get, post, showAlert } from "./api.js";
import { $ } from "./dom.js";
import { bindGoto } from "./goto.js";
import { closeJob } from "./job.js";
import { recordingTime, setupRecording } from "./recording.js";
import { fillScenes, onSceneChange } from "./scene.js";
import * as store from "./state.js";

const PREVIEW_EVERY_MS = 700;   // ~1.4 frames/s: enough to aim, cheap for a 2-core host
let timer = null;
let recording = false;

function nextPreview(url) {
  clearTimeout(timer);
  timer = setTimeout(() => {
    const v = store.get("vehicle");
    // hidden page, or a flight: no new frame asked for (the render shares the host with the flight)
    if (document.hidden || (v && v.holder_job_id && !v.holder_job_id.startsWith("move-"))) return nextPreview(url);
    const img = $("camera-preview");
    img.onload = () => { $("camera-preview-empty").hidden = true; nextPreview(url); };
    img.onerror = () => { $("camera-preview-empty").hidden = false; nextPreview(url); };
    img.src = `${url}?t=${Date.now()}`;
  }, PREVIEW_EVERY_MS);
}

function sayStatus(cam) {
  const bits = [`camera "${cam.id}"`];
  if (cam.source === "recording") {
    bits[0] = `recording ${cam.recording.split("/").pop()} (${cam.recording_kind}, ${cam.duration_s.toFixed(3)} s)`;
    bits.push("placed by its own poses");
  } else bits.push(cam.pose_samples ? `${cam.pose_samples} poses from the vehicle` : "no vehicle pose yet");
  if (cam.last_error) bits.push(cam.last_error);
  $("camera-status").textContent = bits.join(" · ");
}

async function capture() {
  const btn = $("capture");
  btn.disabled = true;
  $("camera-status").textContent = "capturing…";
  try {
    const out = await post("/api/v1/scenes/capture", recording ? { at_s: recordingTime() } : {});
    const { scenes } = await get("/api/v1/scenes");
    store.set("scenes", scenes);
    if (store.get("job")) closeJob();
    fillScenes();
    $("scene").value = out.scene.id;
    await onSceneChange();
    const at = out.scene.recording ? ` at ${out.scene.recording.at_s.toFixed(3)} s` : "";
    $("camera-status").textContent = `captured ${out.scene.label}${at} (${out.timings_ms.total.toFixed(0)} ms): click the scene image to place`;
    showAlert(null);
  } catch (e) {
    $("camera-status").textContent = `capture refused: ${e.message}`;
    showAlert(`Capture refused: ${e.message}`);
  } finally { btn.disabled = !store.get("token"); }
}

export async function setupCamera() {
  let cam;
  try { cam = await get("/api/v1/camera"); } catch { return; }
  if (!cam.configured) return;     // the vehicle profile names no camera: the panel stays hidden
  $("camera-card").hidden = false;
  $("capture").disabled = !store.get("token");
  $("capture").addEventListener("click", capture);
  bindGoto();
  sayStatus(cam);
  recording = cam.source === "recording";
  if (recording) setupRecording(cam);
  else nextPreview(cam.preview);
}
