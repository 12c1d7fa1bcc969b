import { api, ApiError } from "./api.js";
import { LineChart } from "./chart.js";
import { el, fmtDate, initPage, pathId, say } from "./common.js";
import { drawImpairmentMap } from "./heatmap.js";
import { buildPatientForm } from "./patientform.js";

const patientId = pathId("patients");
const pageMsg = document.getElementById("page-msg");

const METRICS = [
  ["mean_movement_time_s", "Movement time (s)"],
  ["mean_peak_speed_m_s", "Peak speed (m/s)"],
  ["success_rate", "Success rate"],
  ["mean_sparc", "SPARC (smoothness)"],
  ["mean_ldlj", "LDLJ (jerk)"],
  ["mean_path_length_ratio", "Path length ratio"],
  ["mean_robot_force_n", "Mean robot force (N)"],
];

async function loadProfile() {
  const p = await api(`/patients/${encodeURIComponent(patientId)}`);
  document.getElementById("title").textContent = `Patient ${p.code}`;
  document.title = `Patient ${p.code} – Pneu-WREX`;
  const formNode = document.getElementById("profile");
  const form = buildPatientForm(formNode, { submitLabel: "Save profile", values: p, idPrefix: "edit" });
  formNode.append(
    el("p", { class: "hint" }, `Created ${fmtDate(p.created_at)}, updated ${fmtDate(p.updated_at)}${p.archived ? " · archived" : ""}`),
  );
  formNode.addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const body = form.read();
    if (!body) return;
    try {
      await api(`/patients/${encodeURIComponent(patientId)}`, { method: "PATCH", body });
      say(form.msg, "Saved.", "ok");
    } catch (err) {
      say(form.msg, err.message, "error");
    }
  });
}

async function loadSessions() {
  const sessions = await api(`/patients/${encodeURIComponent(patientId)}/sessions`);
  const tbody = document.querySelector("#sessions tbody");
  tbody.replaceChildren(
    ...sessions.map((s) => {
      const open = s.status === "planned" || s.status === "running" ? `/sessions/${s.id}` : `/sessions/${s.id}/review`;
      const trials = Array.isArray(s.trials) ? s.trials.length : s.trial_count ?? s.n_trials ?? "–";
      return el(
        "tr",
        {},
        el("td", {}, fmtDate(s.started_at || s.planned_at)),
        el("td", {}, s.task ? s.task.kind : "–"),
        el("td", {}, el("span", { class: `badge ${s.status}` }, s.status)),
        el("td", { class: "num" }, trials),
        el("td", {}, el("a", { href: open }, s.status === "planned" || s.status === "running" ? "Open" : "Review")),
      );
    }),
  );
  if (!sessions.length) tbody.append(el("tr", {}, el("td", { colspan: 5, class: "muted" }, "No sessions yet.")));
}

async function loadProgress() {
  const out = await api(`/patients/${encodeURIComponent(patientId)}/progress`);
  const rows = out.sessions || [];
  document.getElementById("progress-empty").hidden = rows.length > 0;
  const box = document.getElementById("progress");
  box.replaceChildren();
  if (!rows.length) return;
  const xs = rows.map((_, i) => i + 1);
  for (const [key, label] of METRICS) {
    const canvas = el("canvas", { class: "chart", role: "img", "aria-label": `${label} per session` });
    box.append(el("figure", { class: "heat-slice" }, canvas));
    const chart = new LineChart(canvas, { series: [{ label }], xLabel: "session", yLabel: "", window: null, integerX: true });
    chart.setData(xs, [rows.map((r) => (r[key] === null || r[key] === undefined ? NaN : r[key]))]);
  }
}

async function loadMap() {
  const meta = document.getElementById("map-meta");
  const box = document.getElementById("map");
  try {
    const map = await api(`/patients/${encodeURIComponent(patientId)}/impairment-map`);
    const s = map.summary || {};
    meta.textContent = `From session ${map.session_id}, ${fmtDate(map.created_at)}. Mean |F| ${(s.mean_abs_force_n ?? NaN).toFixed(1)} N, max |F| ${(s.max_abs_force_n ?? NaN).toFixed(1)} N.`;
    drawImpairmentMap(box, map);
  } catch (err) {
    if (err instanceof ApiError && err.status === 404) {
      meta.textContent = "No impairment map yet: it is learned during the first assisted session.";
      box.replaceChildren();
    } else throw err;
  }
}

document.getElementById("new-session").addEventListener("click", () => {
  location.assign(`/sessions/new?patient_id=${encodeURIComponent(patientId)}`);
});

initPage({ title: "Patient" }).then(async () => {
  for (const part of [loadProfile, loadSessions, loadProgress, loadMap]) {
    try {
      await part();
    } catch (err) {
      say(pageMsg, err.message, "error");
    }
  }
});
