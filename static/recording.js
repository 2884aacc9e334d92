// A recording as the drone's camera: its time slider scrubs the preview (throttled: one frame
// asked for at a time, the newest slider value next, so a fast drag costs a few decodes, not one
// per pixel) and Capture takes the frame at the slider's time.
import { $ } from "./dom.js";

const MIN_GAP_MS = 120;   // between preview requests while the slider moves
let loading = false;
let wanted = null;        // the slider time not yet shown
let lastAsk = 0;

const fmtS = (s) => `${Number(s).toFixed(3)} s`;

export function recordingTime() {
  return Number($("recording-time").value);
}

let frameAt = null;        // the time of the frame shown (the nearest to the slider's)

function say() {
  const max = Number($("recording-time").max);
  $("recording-time-value").textContent = `${fmtS(recordingTime())} / ${fmtS(max)}`;
  $("recording-time").setAttribute("aria-valuetext", `${fmtS(recordingTime())} of ${fmtS(max)}`);
  $("recording-frame").textContent = frameAt === null ? "" : `showing the frame at ${frameAt.toFixed(3)} s`;
}

// fetched rather than set as the img's src: the response says which frame the time gave
async function load(url) {
  if (loading || wanted === null) return;
  const wait = MIN_GAP_MS - (Date.now() - lastAsk);
  if (wait > 0) { setTimeout(() => load(url), wait); return; }
  const at = wanted;
  wanted = null;
  loading = true;
  lastAsk = Date.now();
  const img = $("camera-preview");
  let ok = false;
  try {
    const r = await fetch(`${url}?at_s=${at}`, { cache: "no-store" });
    if (r.ok) {
      const old = img.src;
      img.src = URL.createObjectURL(await r.blob());
      await img.decode();
      if (old.startsWith("blob:")) URL.revokeObjectURL(old);
      frameAt = Number(r.headers.get("X-Frame-At-S"));
      img.dataset.atS = String(at);
      ok = true;
    } else {
      const doc = await r.json().catch(() => null);
      $("camera-status").textContent = `no frame at ${fmtS(at)}: ${doc && doc.detail ? doc.detail : `HTTP ${r.status}`}`;
    }
  } catch (e) {
    $("camera-status").textContent = `the preview did not load: ${e.message}`;
  }
  loading = false;
  $("camera-preview-empty").hidden = ok;
  say();
  load(url);
}

export function setupRecording(cam) {
  const slider = $("recording-time");
  slider.max = String(cam.duration_s);
  slider.value = String(cam.at_s || 0);
  $("recording-row").hidden = false;
  $("camera-h").textContent = "Drone camera: recording";
  $("camera-preview").alt = "The recording's frame at the slider's time";
  say();
  const ask = () => { say(); wanted = recordingTime(); load(cam.preview); };
  slider.addEventListener("input", ask);
  ask();
}
