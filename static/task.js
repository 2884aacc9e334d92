// The latest multi-step task (POST /api/v1/tasks) and its steps: each step is an ordinary job that
// waits for its own confirm here, so the panel names the step running and opens its job. Polled
// (a task moves at the pace of its flights); hidden until a task exists.
import { get } from "./api.js";
import { $ } from "./dom.js";
import { openJob } from "./job.js";

const POLL_MS = 1500;
let shown = "";     // the last drawn task, as JSON: redraw only on change

function stepLine(task, s) {
  const li = document.createElement("li");
  li.className = `task-step st-${s.state}`;
  if (task.current_step === s.index) li.setAttribute("aria-current", "step");
  const what = document.createElement("span");
  what.className = "task-instr";
  what.textContent = s.instruction + (s.scene_id ? ` (${s.scene_id})` : "");
  const st = document.createElement("span");
  st.className = `state-badge st-${s.state}`;
  st.textContent = s.state + (s.state === "running" && s.job_state ? `: ${s.job_state.replace(/_/g, " ")}` : "");
  li.append(what, " ", st);
  if (s.job_id) {
    const b = document.createElement("button");
    b.type = "button"; b.className = "task-open"; b.textContent = "Open job";
    b.setAttribute("aria-label", `Open the job of step ${s.index + 1}`);
    b.addEventListener("click", () => openJob(s.job_id));
    li.append(" ", b);
  }
  if (s.message && s.state !== "running") {
    const m = document.createElement("p");
    m.className = "hint"; m.textContent = s.message;
    li.append(m);
  }
  return li;
}

function render(task) {
  const box = $("task-panel");
  const key = JSON.stringify(task);
  if (key === shown) return;
  shown = key;
  box.hidden = !task;
  if (!task) return;
  $("task-title").textContent = `${task.name || "Task " + task.id} · ${task.state}`;
  $("task-message").textContent = task.message;
  const ol = $("task-steps");
  ol.innerHTML = "";
  for (const s of task.steps) ol.append(stepLine(task, s));
}

async function poll() {
  try {
    const { tasks } = await get("/api/v1/tasks?limit=1");
    render(tasks[0] || null);
  } catch (e) { /* the task panel is a view: the alert shows real failures */ }
  setTimeout(poll, POLL_MS);
}

export function startTasks() { poll(); }
