// The console's REST API as the page uses it: the bearer token on every call, one error shape
// turned into a sentence the operator can act on (RFC 9457 problem details: detail + field), the
// session cookie for reads, and the scene details (fixed per scene until the page stores a mask).
import { $ } from "./dom.js";
import * as store from "./state.js";

function headers(json) {
  const h = {};
  if (json) h["Content-Type"] = "application/json";
  const token = store.get("token");
  if (token) h["Authorization"] = `Bearer ${token}`;
  return h;
}

export async function request(method, path, body, isForm = false) {
  let r;
  try {
    r = await fetch(path, { method, headers: headers(!isForm && body !== undefined), body: isForm ? body : body === undefined ? undefined : JSON.stringify(body) });
  } catch (e) {
    throw new Error(`the console server does not answer (${e.message}); is \`aermani-place serve\` still running?`);
  }
  const text = await r.text();
  let doc = null;
  try { doc = text ? JSON.parse(text) : null; } catch { doc = null; }
  if (!r.ok) {
    const why = doc && doc.detail ? doc.detail : `HTTP ${r.status}`;
    const field = doc && doc.field ? ` (${doc.field})` : "";
    const err = new Error(r.status === 401 ? `not authorised: ${why}. Open the URL that \`aermani-place serve\` printed (it carries the token).` : why + field);
    err.status = r.status; err.doc = doc;
    throw err;
  }
  return doc;
}
export const get = (p) => request("GET", p);
export const post = (p, b) => request("POST", p, b === undefined ? {} : b);
export const postForm = (p, form) => request("POST", p, form, true);

export function showAlert(msg) {
  const a = $("alert");
  if (!msg) { a.hidden = true; a.textContent = ""; return; }
  a.textContent = msg; a.hidden = false;
}

// The read cookie (HttpOnly) lets this page's event streams and images load where the console
// protects reads (bound beyond loopback); harmless on loopback. A watcher's URL carries #read=.
export async function startSession() {
  const bearer = store.get("token") || sessionStorage.getItem("aermani-read");
  if (!bearer) return;
  const r = await fetch("/api/v1/session", { method: "POST", headers: { Authorization: `Bearer ${bearer}` } });
  if (!r.ok && r.status !== 404) throw new Error(`the console refused this page's token (HTTP ${r.status}): open the URL that \`aermani-place serve\` printed`);
}

const details = {};
export async function sceneDetail(id) {
  if (!details[id]) details[id] = await get(`/api/v1/scenes/${encodeURIComponent(id)}`);
  return details[id];
}
export const cachedSceneDetail = (id) => details[id];
export function forgetSceneDetail(id) { delete details[id]; }
