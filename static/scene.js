// The scene: its picker, its image (a click sets the placement point: a new job, or an override
// of the open one), the plan drawn over the image with a key to its colours, and the upload form.
import { cachedSceneDetail, get, post, postForm, sceneDetail, showAlert } from "./api.js";
import { $, imagePixel } from "./dom.js";
import { jobBody, updateLocalizerNote } from "./form.js";
import { closeJob, createJob, refreshHistory } from "./job.js";
import { markerColour, phases } from "./palette.js";
import { showObjectView } from "./segment.js";
import * as store from "./state.js";
import { show3DScene } from "./view.js";

let sceneReq = 0;      // the latest showSceneImages call: an older one's answer is dropped

export function fillScenes() {
  const sel = $("scene"), scenes = store.get("scenes");
  sel.innerHTML = "";
  for (const s of scenes) {
    const o = document.createElement("option");
    o.value = s.id; o.textContent = s.source === "capture" ? `${s.label || s.id} · captured` : s.label || s.id;
    o.dataset.source = s.source || "file";
    sel.append(o);
  }
  if (!scenes.length) {
    const o = document.createElement("option"); o.textContent = "no scenes: upload one"; o.value = ""; sel.append(o);
  }
}

export async function onSceneChange() {
  const id = $("scene").value, job = store.get("job");
  const sc = store.get("scenes").find((s) => s.id === id);
  const rec = sc && sc.recording;   // a frame taken from a recording says which and when in it
  const taken = !sc || sc.source !== "capture" ? null : rec ? `taken from recording ${rec.path.split("/").pop()} at ${rec.at_s.toFixed(3)} s`
    : `captured by camera "${sc.camera}" at ${new Date(sc.captured_at * 1000).toLocaleTimeString()}`;
  $("scene-note").textContent = sc ? [taken, sc.category && sc.category.replace(/_/g, " "), `${sc.width}x${sc.height}`, sc.note].filter(Boolean).join(" · ") : "";
  if (sc && (!job || job.scene_id !== id || job.terminal)) {
    $("instruction").value = sc.instruction || "";
    if (!job || job.scene_id !== id) { showSceneImages(id, null); show3DScene(id); }
  }
  updateLocalizerNote();
}

async function showSceneImages(sceneId, job) {
  const want = ++sceneReq;
  const d = await sceneDetail(sceneId);
  if (want !== sceneReq) return;   // a later call (another scene or job) owns the images now
  const img = $("scene-img");
  const src = d.images.color;
  if (img.dataset.src !== src) {
    img.dataset.src = src; img.dataset.loadedScene = "";
    img.onload = () => { if (img.dataset.src === src) img.dataset.loadedScene = sceneId; drawSceneOverlay(store.get("job")); };
    img.src = src;
  }
  showObjectView(sceneId, d);
  drawSceneOverlay(job);
}

// The store's "job" subscriber: the job's scene, its plan drawn over it, whether a click counts.
export function showJobScene(job) {
  if (!job) return;
  showSceneImages(job.scene_id, job);
  $("scene-img").dataset.clickable = String(job.allowed_actions.includes("override") || job.terminal);
}

async function onSceneClick(ev) {
  const img = $("scene-img"), scene = $("scene").value, job = store.get("job");
  if (!img.naturalWidth || !store.get("token")) return;
  if (img.dataset.loadedScene !== scene) { showAlert("The scene image is still loading: click again in a moment."); return; }
  const px = imagePixel(img, ev);
  try {
    if (job && job.scene_id === scene && job.allowed_actions.includes("override")) {
      const j = await post(`/api/v1/jobs/${job.id}/override`, { pixel: px, via: "page" });
      showAlert(null); store.set("job", j); refreshHistory();
    } else if (!job || job.terminal || job.scene_id !== scene || ["done", "aborted"].includes(job.state)) {
      await createJob(jobBody({ name: "click", config: { pixel: px } }));
    } else {
      showAlert(`The point cannot be changed while the job is ${job.state.replace(/_/g, " ")}.`);
    }
  } catch (e) { showAlert(`Click not used: ${e.message}`); }
}

// world point -> scene image pixel, through the scene camera (p_cam = R^T (p_world - t))
function projector(d) {
  const T = d.T_world_cam, K = d.intrinsics;
  return (p) => {
    const dx = p[0] - T[0][3], dy = p[1] - T[1][3], dz = p[2] - T[2][3];
    const x = T[0][0] * dx + T[1][0] * dy + T[2][0] * dz, y = T[0][1] * dx + T[1][1] * dy + T[2][1] * dz, z = T[0][2] * dx + T[1][2] * dy + T[2][2] * dz;
    if (z <= 0.01) return null;
    return [(K.fx * x) / z + K.cx, (K.fy * y) / z + K.cy];
  };
}

// The retract climbs back up the descent's own line (the 3D view draws it beside it): here it is
// thin and dashed over the descent, so the descent and the release under it still show.
const RETRACE = new Set(["retract"]);

// The trajectory by phase, the point (P_init's pixel, ringed) and P* where refinement moved it;
// each ring has a black edge so it reads on any scene colour.
function drawSceneOverlay(job) {
  const svg = $("scene-overlay"), legend = $("scene-legend");
  const d = job && cachedSceneDetail(job.scene_id);
  if (!d || !job.result) { svg.innerHTML = ""; legend.classList.add("idle"); return; }
  const W = d.intrinsics.width, H = d.intrinsics.height;
  svg.setAttribute("viewBox", `0 0 ${W} ${H}`);
  const proj = projector(d), r = job.result, parts = [];
  const R = Math.max(8, W * 0.018);
  if (r.trajectory && r.trajectory.length) {
    const colour = Object.fromEntries(phases().map((p) => [p.name, p.colour]));
    let prev = null;
    for (const s of r.trajectory) {
      const q = proj(s.p_world);
      const style = RETRACE.has(s.phase) ? `stroke-width="${R / 8}" stroke-dasharray="${R / 3} ${R / 4}"` : `stroke-width="${R / 4}" stroke-linecap="round"`;
      if (q && prev) parts.push(`<line x1="${prev[0]}" y1="${prev[1]}" x2="${q[0]}" y2="${q[1]}" stroke="${colour[s.phase] || "#fff"}" ${style} opacity=".9"/>`);
      prev = q;
    }
  }
  // the transit's stretches through space the scene camera did not see free, under the path
  const unseen = (r.plan && r.plan.unseen_spans_world) || [];
  for (const [a, b] of unseen) {
    const qa = proj(a), qb = proj(b);
    if (qa && qb) parts.unshift(`<line x1="${qa[0]}" y1="${qa[1]}" x2="${qb[0]}" y2="${qb[1]}" stroke="${markerColour("unseen")}" stroke-width="${R * 0.7}" stroke-dasharray="${R / 2} ${R / 3}" opacity=".85"/>`);
  }
  const un = legend.querySelector('[data-key="unseen"]');
  if (un) un.hidden = !unseen.length;
  // the object's outline where it will rest, at its yaw (what a turn changes)
  const fp = (r.footprint_world || []).map(proj);
  if (fp.length >= 3 && fp.every(Boolean)) {
    const pts = fp.map((q) => `${q[0].toFixed(1)},${q[1].toFixed(1)}`).join(" ");
    parts.push(`<polygon points="${pts}" fill="none" stroke="#000" stroke-width="${R / 3}" stroke-linejoin="round"/><polygon class="footprint" points="${pts}" fill="none" stroke="${markerColour("p_star")}" stroke-width="${R / 6}" stroke-linejoin="round"/>`);
  }
  const pi = r.p_init_world && proj(r.p_init_world), ps = r.p_star_world && proj(r.p_star_world);
  if (r.pixel) parts.push(`<circle cx="${r.pixel[0]}" cy="${r.pixel[1]}" r="${R}" fill="none" stroke="#000" stroke-width="${R / 3}"/><circle cx="${r.pixel[0]}" cy="${r.pixel[1]}" r="${R}" fill="none" stroke="${markerColour("p_init")}" stroke-width="${R / 5}"/>`);
  if (ps && pi && Math.hypot(ps[0] - pi[0], ps[1] - pi[1]) > 2) parts.push(`<circle cx="${ps[0]}" cy="${ps[1]}" r="${R / 2}" fill="${markerColour("p_star")}" stroke="#000" stroke-width="2"/>`);
  svg.innerHTML = parts.join("");
  legend.classList.toggle("idle", !parts.length);
}

// The key under the scene image, in the palette's order; kept in place (only hidden) while no
// plan is drawn, so the page below does not jump when the first plan appears.
export function renderLegend() {
  const ul = $("scene-legend");
  ul.innerHTML = "";
  const item = (cls, colour, text, key) => {
    const li = document.createElement("li"), sw = document.createElement("span");
    if (key) { li.dataset.key = key; li.hidden = true; }
    sw.className = `swatch ${cls}`; sw.setAttribute("aria-hidden", "true");
    sw.style.setProperty("--c", colour);
    li.append(sw, text); ul.append(li);
  };
  for (const p of phases()) item(RETRACE.has(p.name) ? "sw-line sw-dash" : "sw-line", p.colour, p.name);
  item("sw-ring", markerColour("p_init"), "P_init");
  item("sw-dot", markerColour("p_star"), "P*");
  item("sw-line sw-dash", markerColour("unseen"), "unseen transit", "unseen");
}

export function bindScene() {
  $("scene").addEventListener("change", () => {
    const job = store.get("job");
    if (job && job.scene_id !== $("scene").value) closeJob();
    onSceneChange();
  });
  $("scene-img").addEventListener("click", onSceneClick);
  $("upload-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const fd = new FormData(ev.target);
    for (const [k, v] of [...fd.entries()]) if ((v instanceof File && !v.size) || v === "") fd.delete(k);
    try {
      const sc = await postForm("/api/v1/scenes", fd);
      const { scenes } = await get("/api/v1/scenes");
      store.set("scenes", scenes); fillScenes(); $("scene").value = sc.id; onSceneChange();
      showAlert(null);
    } catch (e) { showAlert(`Upload refused: ${e.message}`); }
  });
}
