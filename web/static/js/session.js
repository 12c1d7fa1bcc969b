import { api, config, runtimeSocketUrl, toLogin } from "./api.js";
import { colour, LineChart } from "./chart.js";
import { el, fmt, fmtDate, initPage, onRuntimeMode, pathId, reportRuntimeMode, say } from "./common.js";

const rawId = pathId("sessions");
let sessionId = rawId === "new" ? null : rawId;
let session = null;
const pageMsg = document.getElementById("page-msg");
const runMsg = document.getElementById("run-msg");
const taskForm = document.getElementById("task-form");

// ---------------------------------------------------------------- task planning

const TASKS = {
  reach_game: "Reaching game",
  position_sine: "Sine tracking",
  min_jerk: "Minimum-jerk reaches",
  zero_force: "Zero force (free movement)",
};

function numberField(name, label, value, { min, max, step, hint } = {}) {
  const id = `task-${name}`;
  return el(
    "div",
    { "data-field": name },
    el("label", { for: id }, label),
    el("input", { id, name, type: "number", value, min, max, step, inputmode: "decimal" }),
    hint ? el("p", { class: "hint" }, hint) : null,
  );
}

function buildTaskForm() {
  const kind = el("select", { id: "task-kind", name: "kind" });
  for (const [k, label] of Object.entries(TASKS)) kind.append(el("option", { value: k }, label));
  const targetSet = el("select", { id: "task-target_set", name: "target_set" });
  for (const [v, label] of [["centre_out", "Centre-out (8 targets)"], ["grid", "Grid of the workspace"], ["random", "Random in range"]]) {
    targetSet.append(el("option", { value: v }, label));
  }
  const game = el(
    "fieldset",
    { "data-for": "reach_game min_jerk" },
    el("legend", {}, "Targets"),
    el("div", { "data-for": "reach_game" }, el("label", { for: "task-target_set" }, "Target set"), targetSet),
    el(
      "div",
      { class: "form-grid" },
      numberField("reach_range_m", "Reach range (m)", 0.15, { min: 0.03, max: 0.35, step: 0.01, hint: "Distance from the grid centre to the targets." }),
      numberField("n_targets", "Number of targets", 16, { min: 1, max: 200, step: 1 }),
      numberField("target_time_s", "Time per target (s)", 6, { min: 1, max: 60, step: 0.5 }),
    ),
  );
  const sine = el(
    "fieldset",
    { "data-for": "position_sine" },
    el("legend", {}, "Sine"),
    el(
      "div",
      { class: "form-grid" },
      numberField("amplitude_m", "Amplitude (m)", 0.05, { min: 0.005, max: 0.2, step: 0.005 }),
      numberField("frequency_hz", "Frequency (Hz)", 0.5, { min: 0.05, max: 2, step: 0.05 }),
    ),
  );
  const assist = el(
    "fieldset",
    { "data-for": "reach_game position_sine min_jerk" },
    el("legend", {}, "Assistance"),
    el(
      "div",
      { class: "form-grid" },
      numberField("kp_scale", "Stiffness gain K_P (× default)", 1, { min: 0, max: 2, step: 0.05, hint: "Lower gives the patient more to do." }),
      numberField("kd_scale", "Damping gain K_D (× default)", 1, { min: 0, max: 2, step: 0.05 }),
      numberField("forgetting", "Forgetting rate (1/s)", 0, { min: 0, max: 1, step: 0.01, hint: "Slowly reduces the learned assistance." }),
    ),
  );
  const common = el("div", { class: "form-grid" }, numberField("duration_s", "Duration (s)", 120, { min: 5, max: 3600, step: 5 }));
  const err = el("div", { id: "task-msg", role: "alert", hidden: true });
  const buttons = el(
    "p",
    { class: "row" },
    el("button", { type: "submit", id: "plan" }, "Plan session"),
    el("button", { type: "button", class: "secondary", id: "apply-live", hidden: true }, "Apply to the running task"),
  );
  taskForm.replaceChildren(el("label", { for: "task-kind" }, "Task"), kind, game, sine, assist, common, err, buttons);
  kind.addEventListener("change", showRelevant);
  showRelevant();
}

function showRelevant() {
  const kind = taskForm.elements.kind.value;
  for (const node of taskForm.querySelectorAll("[data-for]")) node.hidden = !node.dataset.for.split(" ").includes(kind);
}

function num(name) {
  const input = taskForm.elements[name];
  const v = Number(input.value);
  const bad = input.value.trim() === "" || !Number.isFinite(v) || (input.min !== "" && v < Number(input.min)) || (input.max !== "" && v > Number(input.max));
  input.setAttribute("aria-invalid", bad ? "true" : "false");
  if (bad) throw new Error(`${taskForm.querySelector(`label[for=task-${name}]`).textContent}: between ${input.min} and ${input.max}.`);
  return v;
}

/** The task as the API takes it: {kind, options}. Throws with a message on a bad field. */
function readTask() {
  const kind = taskForm.elements.kind.value;
  const options = { duration_s: num("duration_s") };
  if (kind !== "zero_force") {
    options.assistance = { kp_scale: num("kp_scale"), kd_scale: num("kd_scale") };
    options.forgetting = num("forgetting");
  }
  if (kind === "reach_game" || kind === "min_jerk") {
    options.reach_range_m = num("reach_range_m");
    options.n_targets = Math.round(num("n_targets"));
    options.target_time_s = num("target_time_s");
  }
  if (kind === "reach_game") options.target_set = taskForm.elements.target_set.value;
  if (kind === "position_sine") {
    options.amplitude_m = num("amplitude_m");
    options.frequency_hz = num("frequency_hz");
  }
  return { kind, options };
}

function fillTask(task) {
  if (!task) return;
  taskForm.elements.kind.value = task.kind;
  const o = task.options || {};
  const flat = { ...o, ...(o.assistance || {}) };
  for (const [k, v] of Object.entries(flat)) {
    const input = taskForm.elements[k];
    if (input && typeof v !== "object") input.value = v;
  }
  showRelevant();
}

buildTaskForm();

taskForm.addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const msg = document.getElementById("task-msg");
  let task;
  try {
    task = readTask();
  } catch (err) {
    say(msg, err.message, "error");
    return;
  }
  const patientId = new URLSearchParams(location.search).get("patient_id");
  try {
    const s = await api("/sessions", { method: "POST", body: { patient_id: isNaN(Number(patientId)) ? patientId : Number(patientId), task } });
    sessionId = String(s.id);
    history.replaceState(null, "", `/sessions/${encodeURIComponent(sessionId)}`);
    say(msg, "Session planned. Press Start when the patient is ready.", "ok");
    showSession(s);
  } catch (err) {
    say(msg, err.message, "error");
  }
});

// ---------------------------------------------------------------- session state

function showSession(s) {
  session = s;
  document.body.classList.remove("planning");
  document.getElementById("title").textContent = `Session ${s.id} · ${TASKS[s.task?.kind] || s.task?.kind || ""}`;
  fillTask(s.task);
  const planned = s.status === "planned";
  for (const node of taskForm.querySelectorAll("input, select")) node.disabled = !planned && s.status !== "running";
  document.getElementById("plan").hidden = true;
  document.getElementById("apply-live").hidden = s.status !== "running";
  document.getElementById("start").disabled = s.status !== "planned";
  const review = document.getElementById("review-link");
  review.href = `/sessions/${encodeURIComponent(s.id)}/review`;
  review.hidden = false;
}

async function reloadSession() {
  if (!sessionId) return;
  showSession(await api(`/sessions/${encodeURIComponent(sessionId)}`));
}

async function runtimeCall(path, body, okText) {
  try {
    await api(path, { method: "POST", body });
    say(runMsg, okText, "ok");
  } catch (err) {
    say(runMsg, err.message, "error");
  }
  await reloadSession().catch(() => {});
}

document.getElementById("start").addEventListener("click", () =>
  runtimeCall("/runtime/start", { session_id: isNaN(Number(sessionId)) ? sessionId : Number(sessionId) }, "Session started."),
);
document.getElementById("stop").addEventListener("click", () => runtimeCall("/runtime/stop", undefined, "Session stopped."));
document.getElementById("reset").addEventListener("click", () => runtimeCall("/runtime/reset", undefined, "Runtime reset: ready."));

// ---------------------------------------------------------------- live data

const AXES = ["x", "y", "z"];
const charts = {
  pos: new LineChart(document.getElementById("chart-pos"), {
    series: [
      ...AXES.map((a, i) => ({ label: `${a}`, colour: colour(i) })),
      ...AXES.map((a, i) => ({ label: `${a} desired`, colour: colour(i), dash: [5, 4] })),
    ],
    yLabel: "position (m)",
  }),
  force: new LineChart(document.getElementById("chart-force"), {
    series: AXES.map((a) => ({ label: `F_${a}` })),
    yLabel: "robot force (N)",
  }),
  pressure: new LineChart(document.getElementById("chart-pressure"), {
    series: [0, 1, 2, 3].flatMap((k) => [
      { label: `${k + 1}A`, colour: colour(k) },
      { label: `${k + 1}B`, colour: colour(k), dash: [4, 3] },
    ]),
    yLabel: "pressure (kPa)",
  }),
};

const live = document.getElementById("live");
const liveCells = {};
for (const [key, label] of [
  ["t", "Time (s)"], ["x", "Hand x (m)"], ["y", "Hand y (m)"], ["z", "Hand z (m)"], ["err", "Tracking error (mm)"],
  ["force", "|Robot force| (N)"], ["score", "Score"], ["reached", "Reached / shown"], ["left", "Time left (s)"], ["rate", "Updates/s"],
]) {
  const value = el("strong", { id: `live-${key}` }, "–");
  liveCells[key] = value;
  live.append(el("div", {}, el("span", {}, label), value));
}
let messages = 0;
let rateWindow = [];
let lastAlarmCount = -1;

function onMessage(m) {
  messages += 1;
  live.dataset.messages = String(messages);
  const now = performance.now();
  rateWindow.push(now);
  while (rateWindow.length && rateWindow[0] < now - 2000) rateWindow.shift();
  const t = m.t_s;
  const xh = m.x_hat || [];
  const xd = m.x_des || [];
  charts.pos.push(t, [xh[0], xh[1], xh[2], xd[0], xd[1], xd[2]]);
  const F = m.F_des || [];
  charts.force.push(t, [F[0], F[1], F[2]]);
  charts.pressure.push(t, (m.p_chamber_kpa || []).slice(0, 8));
  liveCells.t.textContent = fmt(t, 1);
  liveCells.x.textContent = fmt(xh[0], 3);
  liveCells.y.textContent = fmt(xh[1], 3);
  liveCells.z.textContent = fmt(xh[2], 3);
  const e = Math.hypot(xh[0] - xd[0], xh[1] - xd[1], xh[2] - xd[2]);
  liveCells.err.textContent = fmt(e * 1000, 1);
  liveCells.force.textContent = fmt(Math.hypot(F[0] || 0, F[1] || 0, F[2] || 0), 1);
  const g = m.game;
  liveCells.score.textContent = g ? String(g.score ?? "–") : "–";
  liveCells.reached.textContent = g ? `${g.reached ?? 0} / ${g.shown ?? 0}` : "–";
  liveCells.left.textContent = g ? fmt(g.time_left_s, 1) : "–";
  liveCells.rate.textContent = String(Math.round(rateWindow.length / 2));
  setMode(m.mode);
  document.getElementById("supervisor").textContent = m.supervisor ?? "–";
  const exact = m.zeroing === "done" && m.zeroing_supply_shut ? " (supply shut: exact)" : "";
  document.getElementById("zeroing").textContent = (m.zeroing ?? "–") + exact;
  if (m.task_pending) {
    say(runMsg, "Zeroing the pressure sensors (valves vented); the task starts when it is done.", "info");
  }
  if (m.session_id !== undefined && m.session_id !== null && sessionId && String(m.session_id) !== String(sessionId) && m.mode === "active") {
    say(runMsg, `Another session (${m.session_id}) is running on the robot.`, "info");
  }
  if (typeof m.alarms_active === "number" && m.alarms_active !== lastAlarmCount) {
    lastAlarmCount = m.alarms_active;
    loadAlarms();
  }
}

let shownMode = null;
function setMode(mode) {
  if (!mode) return;
  reportRuntimeMode(mode);
  if (mode === shownMode) return;
  const prevMode = shownMode;
  shownMode = mode;
  const badge = document.getElementById("mode");
  badge.textContent = mode;
  badge.className = `badge ${mode}`;
  document.getElementById("stop").disabled = mode !== "active";
  document.getElementById("reset").disabled = !(mode === "fault" || mode === "estopped");
  if (prevMode === "active" && mode !== "active") reloadSession().catch(() => {});
}
onRuntimeMode(setMode);

function frame() {
  for (const c of Object.values(charts)) c.draw();
  requestAnimationFrame(frame);
}

let backoff = 500;
async function connect() {
  const ws = new WebSocket(await runtimeSocketUrl());
  ws.addEventListener("open", () => {
    backoff = 500;
  });
  ws.addEventListener("message", (ev) => {
    try {
      onMessage(JSON.parse(ev.data));
    } catch {
      /* a malformed frame is skipped, the next one follows in 30 ms */
    }
  });
  ws.addEventListener("close", (ev) => {
    if (ev.code === 1008 || ev.code === 4401 || ev.code === 4001) {
      toLogin();
      return;
    }
    setTimeout(connect, backoff);
    backoff = Math.min(backoff * 2, 5000);
  });
}

// ---------------------------------------------------------------- alarms

/** When an alarm happened: its wall-clock time, and the runtime clock if given in seconds. */
function alarmTime(a) {
  const parts = [];
  if (a.created_at) parts.push(fmtDate(a.created_at));
  if (typeof a.t === "number") parts.push(`runtime t = ${a.t.toFixed(1)} s`);
  else if (a.t) parts.push(fmtDate(a.t));
  return parts.join(" · ");
}

async function loadAlarms() {
  const box = document.getElementById("alarms");
  try {
    const alarms = await api("/alarms?active=true");
    if (!alarms.length) {
      box.replaceChildren(el("p", { class: "hint" }, "No active alarms."));
      return;
    }
    box.replaceChildren(
      ...alarms.map((a) =>
        el(
          "div",
          { class: "alarm", role: a.priority === "high" ? "alert" : undefined },
          el("div", {}, el("span", { class: `badge ${a.priority}` }, a.priority), " ", el("strong", {}, a.kind), ": ", a.message, el("br"), el("span", { class: "hint" }, alarmTime(a))),
          a.acknowledged_at
            ? el("span", { class: "hint" }, `acknowledged ${fmtDate(a.acknowledged_at)}`)
            : el(
                "button",
                {
                  type: "button",
                  class: "secondary",
                  onclick: async () => {
                    try {
                      await api(`/alarms/${encodeURIComponent(a.id)}/ack`, { method: "POST" });
                    } catch (err) {
                      say(pageMsg, err.message, "error");
                    }
                    loadAlarms();
                  },
                },
                "Acknowledge",
              ),
        ),
      ),
    );
  } catch (err) {
    say(pageMsg, err.message, "error");
  }
}

document.getElementById("apply-live").addEventListener("click", async () => {
  const msg = document.getElementById("task-msg");
  try {
    await api("/runtime/task", { method: "POST", body: readTask() });
    say(msg, "Applied to the running task.", "ok");
  } catch (err) {
    say(msg, err.message, "error");
  }
});

// ---------------------------------------------------------------- start-up

async function setViewer() {
  const cfg = await config();
  let port = cfg.viewer_port;
  try {
    const rt = await api("/runtime");
    port = rt.viewer_port ?? rt.viewer?.port ?? port;
    setMode(rt.mode);
    document.getElementById("supervisor").textContent = rt.supervisor ?? "–";
  } catch {
    /* the header poll reports errors; the viewer still gets the configured port */
  }
  document.getElementById("viewer").src = `${location.protocol}//${location.hostname}:${port}/`;
}

initPage({ title: "Session", stopAlwaysVisible: true }).then(async (me) => {
  if (me === null && !sessionStorage.getItem("pneuwrex.token")) return;
  try {
    if (sessionId) await reloadSession();
    else {
      document.getElementById("title").textContent = "Plan a session";
      document.body.classList.add("planning");
      document.getElementById("start").disabled = true;
      document.getElementById("review-link").hidden = true;
    }
  } catch (err) {
    say(pageMsg, err.message, "error");
  }
  setViewer();
  loadAlarms();
  setInterval(loadAlarms, 5000);
  connect();
  requestAnimationFrame(frame);
});
