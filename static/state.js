// The page's shared state in one place: the operator's token and what the server last said (info,
// scenes, localizers, the open job, the vehicle). Read with get(), change with set(): set() tells
// the renderers that subscribed with on(), so a job from a POST's reply, from the job's event
// stream or from the confirm bar is drawn by the same code in the same order. State that one
// module alone needs (the hold in progress, the open event stream) stays inside that module.
const state = Object.seal({ token: null, info: null, scenes: [], localizers: [], job: null, vehicle: null });
const listeners = {};

function known(key) {
  if (!(key in state)) throw new Error(`the page has no state "${key}"`);
  return key;
}

export function get(key) { return state[known(key)]; }

export function set(key, value) {
  state[known(key)] = value;
  for (const fn of listeners[key] || []) fn(value);
}

export function on(key, fn) { (listeners[known(key)] ||= []).push(fn); }

// The URL fragment is state too: the open job's id (#job=...) so a reload shows the same job; the
// token (#token=...) and a watcher's read token (#read=...) arrive there once and are then dropped
// from the address bar (a fragment never reaches a server log).
export function readHash() {
  const h = new URLSearchParams(location.hash.slice(1));
  return { token: h.get("token"), read: h.get("read"), job: h.get("job") };
}

export function writeHash(jobId) {
  const h = new URLSearchParams();
  if (jobId) h.set("job", jobId);
  history.replaceState(null, "", `${location.pathname}${location.search}${jobId ? "#" + h.toString() : ""}`);
}
