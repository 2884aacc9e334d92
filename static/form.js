// The "New placement" form: the localizer list (grouped, models without a key shown but disabled),
// its note, the plan options, and Run. A click on the scene image makes its job with the same body.
import { showAlert } from "./api.js";
import { $ } from "./dom.js";
import { createJob } from "./job.js";
import * as store from "./state.js";

export function fillLocalizers() {
  const sel = $("localizer");
  sel.innerHTML = "";
  const model = (l) => !["click", "replay"].includes(l.kind);
  const groups = [["Operator", (l) => l.kind === "click"], ["Stored edit", (l) => l.kind === "replay"],
                  ["Models (configured)", (l) => model(l) && l.configured], ["Models (no key set)", (l) => model(l) && !l.configured]];
  for (const [label, pred] of groups) {
    const g = document.createElement("optgroup"); g.label = label;
    for (const l of store.get("localizers").filter(pred)) {
      const o = document.createElement("option");
      o.value = l.name;
      o.textContent = l.kind === "click" ? "Click (you point)" : l.kind === "replay" ? "Replay stored edit" : `${l.name} — ${l.description}`;
      if (!l.configured) { o.disabled = true; o.textContent += ` (set ${l.key_env || "its key"})`; }
      g.append(o);
    }
    if (g.children.length) sel.append(g);
  }
  sel.value = "click";
  updateLocalizerNote();
}

export function updateLocalizerNote() {
  const name = $("localizer").value;
  const sc = store.get("scenes").find((s) => s.id === $("scene").value);
  let note = "";
  if (name === "click") note = "Run, then click the placement point on the scene image (or just click the image).";
  else if (name === "replay") note = sc && sc.has_edit ? "Replays the scene's stored edit through the marker detector." : "This scene has no stored edit.";
  else note = "The model draws a neon dot; the dot becomes the placement point. You confirm before anything flies.";
  $("localizer-note").textContent = note;
  $("run").disabled = !store.get("token") || !sc || (name === "replay" && !(sc && sc.has_edit));
}

// The POST /jobs body for this scene, instruction and plan options (empty fields: the server's defaults).
export function jobBody(localizer) {
  const opts = {};
  const num = (id) => { const v = $(id).value; return v === "" ? undefined : Number(v); };
  if (num("h_offset") !== undefined) opts.h_offset_m = num("h_offset");
  if (num("delta") !== undefined) opts.release_delta_m = num("delta");
  if (num("clearance") !== undefined) opts.clearance_m = num("clearance");
  return { scene_id: $("scene").value, instruction: $("instruction").value || null, localizer, options: opts };
}

export function bindForm() {
  $("run-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const name = $("localizer").value;
    try { await createJob(jobBody({ name, config: {} })); } catch (e) { showAlert(`Run refused: ${e.message}`); }
  });
  $("localizer").addEventListener("change", updateLocalizerNote);
}
