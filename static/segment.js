// The held object's view and its mask: a click on the object (or a box dragged around it)
// segments it on the server, which stores the mask with the scene for that scene's next jobs.
import { forgetSceneDetail, post } from "./api.js";
import { $, imagePixel } from "./dom.js";
import * as store from "./state.js";

let drag = null;       // the press on the object image: where it started

export function showObjectView(sceneId, d) {
  $("object-card").hidden = !d.has_object;
  if (!d.has_object) return;
  const o = $("object-img");
  const src = d.has_object_mask ? `${d.images.object_mask_overlay}?v=${Date.now()}` : d.images.object_color;
  if (o.dataset.scene !== sceneId) { o.dataset.scene = sceneId; o.src = src; }
}

function objectDown(ev) {
  const img = $("object-img");
  if (!img.naturalWidth) return;
  drag = { p0: imagePixel(img, ev), x0: ev.clientX, y0: ev.clientY };
}

async function objectUp(ev) {
  const img = $("object-img");
  if (!drag || !store.get("token")) { drag = null; return; }
  const p1 = imagePixel(img, ev);
  const moved = Math.hypot(ev.clientX - drag.x0, ev.clientY - drag.y0) > 6;
  const body = moved ? { box: [Math.min(drag.p0[0], p1[0]), Math.min(drag.p0[1], p1[1]), Math.max(drag.p0[0], p1[0]), Math.max(drag.p0[1], p1[1])] }
                     : { points: [drag.p0] };
  drag = null;
  const sid = $("scene").value, status = $("segment-status");
  status.textContent = "segmenting…";
  try {
    const r = await post(`/api/v1/scenes/${encodeURIComponent(sid)}/segment`, { ...body, backend: "tabletop", save: true });
    status.textContent = r.status === "ok" ? `mask stored (${r.mask_pixels} px, ${r.backend}); new jobs on this scene use it` : `${r.status}: ${r.message}`;
    if (r.saved) { forgetSceneDetail(sid); img.src = `${r.overlay_url}?v=${Date.now()}`; }
  } catch (e) { status.textContent = `segmentation refused: ${e.message}`; }
}

export function bindSegment() {
  const o = $("object-img");
  o.addEventListener("pointerdown", (ev) => { ev.preventDefault(); objectDown(ev); });
  o.addEventListener("pointerup", objectUp);
}
