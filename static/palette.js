// The plan's colours have one source: the server's /api/v1/info (`phases` in drawing order with
// their colours, `colours` for the markers), the same table the 3D view draws with, so a phase
// is the same colour on the scene image and in 3D. The copy below is used only when a server's
// info lacks those fields (a console older than them).
import * as store from "./state.js";

const FALLBACK_PHASES = [
  { name: "transit", colour: "#6e5aff" },
  { name: "descent", colour: "#ff6e00" },
  { name: "release", colour: "#eb00eb" },
  { name: "retract", colour: "#28c828" },
];
const FALLBACK_COLOURS = { p_init: "#ffc800", p_star: "#00d2ff", unseen: "#ff2a6e" };
// colours go into SVG attributes and styles: only plain hex is taken from the wire
const HEX = /^#[0-9a-f]{6}$/i;

export function phases() {
  const p = (store.get("info") || {}).phases;
  const ok = Array.isArray(p) && p.length && p.every((x) => x && typeof x.name === "string" && HEX.test(x.colour));
  return ok ? p : FALLBACK_PHASES;
}

export function markerColour(key) {
  const c = ((store.get("info") || {}).colours || {})[key];
  return HEX.test(c || "") ? c : FALLBACK_COLOURS[key];
}
