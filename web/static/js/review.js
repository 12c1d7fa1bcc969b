import { api, apiUrl, token } from "./api.js";
import { drawPath, LineChart } from "./chart.js";
import { el, fmt, fmtDate, initPage, pathId, say } from "./common.js";

const sessionId = pathId("sessions");

// Names a clinician reads, with units, for the session metrics the API returns.
const METRIC_LABELS = {
  success_rate: "Success rate",
  mean_reaction_time_s: "Reaction time (s)",
  mean_movement_time_s: "Movement time (s)",
  mean_path_length_ratio: "Path length ratio",
  mean_peak_speed_m_s: "Peak speed (m/s)",
  mean_speed_metric: "Speed metric",
  mean_n_speed_peaks: "Speed peaks",
  mean_initial_direction_error_deg: "Initial direction error (°)",
  mean_sparc: "SPARC",
  mean_ldlj: "LDLJ",
  mean_robot_force_n: "Robot force (N)",
  mean_robot_work_share: "Robot work share",
};
const pageMsg = document.getElementById("page-msg");
const speedChart = new LineChart(document.getElementById("speed"), {
  series: [{ label: "hand speed" }],
  xLabel: "t (s)",
  yLabel: "speed (m/s)",
  window: null,
});

async function showTrial(trial, row) {
  for (const r of document.querySelectorAll("#trials tr.selected")) r.classList.remove("selected");
  row.classList.add("selected");
  document.getElementById("trial-no").textContent = String(trial.index);
  try {
    const s = await api(`/sessions/${encodeURIComponent(sessionId)}/trials/${encodeURIComponent(trial.id)}/samples`);
    const t0 = s.t_s.length ? s.t_s[0] : 0;
    speedChart.setData(s.t_s.map((t) => t - t0), [s.speed_m_s]);
    drawPath(document.getElementById("path"), s.x_m.map((p) => [p[0], p[1]]), {
      start: s.start_m ? [s.start_m[0], s.start_m[1]] : null,
      target: s.target_m ? [s.target_m[0], s.target_m[1]] : null,
    });
  } catch (err) {
    say(pageMsg, err.message, "error");
  }
}

async function load() {
  const s = await api(`/sessions/${encodeURIComponent(sessionId)}`);
  document.getElementById("title").textContent = `Session ${s.id} review · ${s.task ? s.task.kind : ""}`;
  document.getElementById("session-link").href = `/sessions/${encodeURIComponent(s.id)}`;
  document.getElementById("patient-link").href = `/patients/${encodeURIComponent(s.patient_id)}`;
  const summary = document.getElementById("summary");
  const m = s.metrics || {};
  const cells = [
    ["Status", s.status],
    ["Started", fmtDate(s.started_at)],
    ["Ended", fmtDate(s.ended_at)],
    ["Trials", (s.trials || []).length],
    ...Object.entries(m)
      .filter(([k]) => k !== "trials")
      .map(([k, v]) => [METRIC_LABELS[k] || k.replaceAll("_", " "), typeof v === "number" ? fmt(v, 3) : v ?? "–"]),
  ];
  summary.replaceChildren(...cells.map(([k, v]) => el("div", {}, el("span", {}, k), el("strong", {}, v))));
  const csv = document.getElementById("csv");
  csv.href = await apiUrl(`/sessions/${encodeURIComponent(s.id)}/export.csv`);
  csv.setAttribute("download", `session-${s.id}.csv`);
  // The export needs the bearer token, which a plain link cannot send: fetch it, then
  // hand the browser the file.
  csv.addEventListener("click", async (ev) => {
    ev.preventDefault();
    const resp = await fetch(csv.href, { headers: { Authorization: `Bearer ${token()}` } });
    if (!resp.ok) {
      say(pageMsg, `Export failed (${resp.status}).`, "error");
      return;
    }
    const url = URL.createObjectURL(await resp.blob());
    const a = el("a", { href: url, download: `session-${s.id}.csv` });
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10000);
  });
  const tbody = document.querySelector("#trials tbody");
  const trials = s.trials || [];
  tbody.replaceChildren();
  for (const tr of trials) {
    const row = el(
      "tr",
      {},
      el("td", { class: "num" }, tr.index),
      el("td", {}, tr.reached ? "yes" : "no"),
      el("td", { class: "num" }, fmt(tr.reaction_time_s, 2)),
      el("td", { class: "num" }, fmt(tr.movement_time_s, 2)),
      el("td", { class: "num" }, fmt(tr.peak_speed_m_s, 3)),
      el("td", { class: "num" }, fmt(tr.path_length_ratio, 2)),
      el("td", { class: "num" }, fmt(tr.sparc, 2)),
      el("td", { class: "num" }, fmt(tr.ldlj, 2)),
      el("td", { class: "num" }, fmt(tr.initial_direction_error_deg, 1)),
      el("td", { class: "num" }, fmt(tr.mean_robot_force_n, 1)),
    );
    const btn = el("button", { type: "button", class: "secondary", onclick: () => showTrial(tr, row) }, "Show");
    row.append(el("td", {}, btn));
    tbody.append(row);
  }
  if (!trials.length) tbody.append(el("tr", {}, el("td", { colspan: 11, class: "muted" }, "No trials recorded.")));
  else showTrial(trials[0], tbody.firstElementChild);
}

initPage({ title: "Session review" }).then(() => load().catch((err) => say(pageMsg, err.message, "error")));
