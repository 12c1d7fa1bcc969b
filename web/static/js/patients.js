import { api } from "./api.js";
import { el, fmtDate, initPage, say } from "./common.js";
import { buildPatientForm } from "./patientform.js";

const LIMIT = 10;
let offset = 0;
let total = 0;
let query = "";

const tbody = document.querySelector("#patients tbody");
const info = document.getElementById("page-info");
const prev = document.getElementById("prev");
const next = document.getElementById("next");
const pageMsg = document.getElementById("page-msg");

async function load() {
  try {
    const qs = new URLSearchParams({ q: query, offset: String(offset), limit: String(LIMIT) });
    const out = await api(`/patients?${qs}`);
    total = out.total;
    tbody.replaceChildren(
      ...out.items.map((p) =>
        el(
          "tr",
          {},
          el("td", {}, el("a", { href: `/patients/${encodeURIComponent(p.id)}` }, p.code)),
          el("td", {}, p.affected_side),
          el("td", { class: "num" }, p.session_count ?? 0),
          el("td", {}, fmtDate(p.last_session_at)),
          el("td", {}, p.archived ? el("span", { class: "badge" }, "archived") : "active"),
        ),
      ),
    );
    if (!out.items.length) tbody.append(el("tr", {}, el("td", { colspan: 5, class: "muted" }, "No patients match.")));
    const from = total ? offset + 1 : 0;
    info.textContent = `${from}–${Math.min(offset + LIMIT, total)} of ${total}`;
    prev.disabled = offset === 0;
    next.disabled = offset + LIMIT >= total;
  } catch (err) {
    say(pageMsg, err.message, "error");
  }
}

document.getElementById("search").addEventListener("submit", (ev) => {
  ev.preventDefault();
  query = document.getElementById("q").value.trim();
  offset = 0;
  load();
});
prev.addEventListener("click", () => {
  offset = Math.max(0, offset - LIMIT);
  load();
});
next.addEventListener("click", () => {
  offset += LIMIT;
  load();
});

const createForm = document.getElementById("create");
const form = buildPatientForm(createForm, {
  submitLabel: "Create patient",
  idPrefix: "new",
  values: { upper_arm_length_m: 0.3, shoulder_offset_m: 0.1, arm_weight_n: 30, affected_side: "left" },
});
createForm.addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const body = form.read();
  if (!body) return;
  try {
    const p = await api("/patients", { method: "POST", body });
    say(form.msg, `Created ${p.code}.`, "ok");
    location.assign(`/patients/${encodeURIComponent(p.id)}`);
  } catch (err) {
    say(form.msg, err.message, "error");
  }
});

initPage({ title: "Patients" }).then(load);
