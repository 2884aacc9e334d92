// Small helpers every panel uses: element lookup, HTML escaping, number formatting, image pixels.
export const $ = (id) => document.getElementById(id);

export function esc(s) {
  return String(s ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" }[c]));
}

export const fmt = (a, n = 3) => (a ? `(${a.map((x) => Number(x).toFixed(n)).join(", ")})` : "–");

// A pointer event on a scaled <img> -> the pixel (u right, v down) of the image itself, clamped inside it.
export function imagePixel(img, ev) {
  const r = img.getBoundingClientRect();
  const u = ((ev.clientX - r.left) / r.width) * img.naturalWidth;
  const v = ((ev.clientY - r.top) / r.height) * img.naturalHeight;
  return [Math.max(0, Math.min(img.naturalWidth - 1, u)), Math.max(0, Math.min(img.naturalHeight - 1, v))];
}
