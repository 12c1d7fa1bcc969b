// Shared page furniture: the header, the sign-out link, the STOP button, small helpers.
import { api, requireToken, setToken } from "./api.js";

/** Create an element: el("td", {class: "num"}, "3.2"). */
export function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (v === undefined || v === null || v === false) continue;
    if (k === "class") node.className = v;
    else if (k === "text") node.textContent = v;
    else if (k.startsWith("on")) node.addEventListener(k.slice(2), v);
    else node.setAttribute(k, v === true ? "" : v);
  }
  for (const c of children) {
    if (c === null || c === undefined) continue;
    node.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return node;
}

/** Number formatting that shows a dash for missing values. */
export function fmt(v, digits = 2, unit = "") {
  if (v === null || v === undefined || Number.isNaN(v)) return "–";
  const s = Number(v).toFixed(digits);
  return unit ? `${s} ${unit}` : s;
}

export function fmtDate(iso) {
  if (!iso) return "–";
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return iso;
  return d.toLocaleString(undefined, { dateStyle: "medium", timeStyle: "short" });
}

/** The id in /patients/{id} or /sessions/{id}/review. */
export function pathId(prefix) {
  const parts = location.pathname.split("/").filter(Boolean);
  const i = parts.indexOf(prefix);
  return i >= 0 && parts.length > i + 1 ? decodeURIComponent(parts[i + 1]) : null;
}

/** Show a message in a live region (role=status or role=alert). */
export function say(node, text, kind = "info") {
  node.textContent = text || "";
  node.dataset.kind = kind;
  node.hidden = !text;
}

// ---------------------------------------------------------------- the STOP button

const ESTOP_ACTIVE_MODES = new Set(["active"]);
let stopButton = null;
let stopNote = null;
let runtimeMode = null;
let stopAlways = false;
const modeListeners = [];

function isTextEntry(target) {
  if (!target || !(target instanceof Element)) return false;
  if (target.isContentEditable) return true;
  const tag = target.tagName;
  if (tag === "TEXTAREA" || tag === "SELECT") return true;
  if (tag !== "INPUT") return false;
  const type = (target.getAttribute("type") || "text").toLowerCase();
  return !["button", "submit", "checkbox", "radio", "range", "reset"].includes(type);
}

/** E-stop the robot now. Resolves when the API answered (or failed loudly). */
export async function emergencyStop() {
  if (stopNote) stopNote.textContent = "Stopping…";
  try {
    await api("/runtime/estop", { method: "POST" });
    if (stopNote) stopNote.textContent = "E-stop sent: valves vented";
    setMode("estopped");
  } catch (err) {
    if (stopNote) stopNote.textContent = `E-STOP FAILED: ${err.message}. Use the hardware stop.`;
  }
}

function updateStopVisibility() {
  if (!stopButton) return;
  const show = stopAlways || ESTOP_ACTIVE_MODES.has(runtimeMode);
  stopButton.parentElement.hidden = !show;
  document.body.classList.toggle("has-stop", show);
}

function setMode(mode) {
  if (mode === runtimeMode) return;
  runtimeMode = mode;
  // The note about the last e-stop belongs to that stop: clear it once the runtime
  // has been reset (or a new task runs).
  if (stopNote && (mode === "inactive" || mode === "active")) stopNote.textContent = "";
  updateStopVisibility();
  for (const fn of modeListeners) fn(mode);
}

/** Let a page learn the runtime's mode as the header polls it (or as the page pushes it). */
export function onRuntimeMode(fn) {
  modeListeners.push(fn);
  if (runtimeMode) fn(runtimeMode);
}

/** A page with a live stream may report the mode it sees, faster than the poll. */
export function reportRuntimeMode(mode) {
  setMode(mode);
}

function installStop() {
  const box = el("div", { class: "estop-box", hidden: true });
  stopButton = el(
    "button",
    {
      type: "button",
      id: "estop",
      class: "estop",
      "aria-keyshortcuts": "Escape Space",
      title: "Emergency stop (Escape or Space)",
      onclick: () => emergencyStop(),
    },
    "STOP",
  );
  stopNote = el("span", { class: "estop-note", role: "status", "aria-live": "assertive" });
  box.append(stopButton, el("span", { class: "estop-keys" }, "Esc / Space"), stopNote);
  document.body.append(box);
  document.addEventListener(
    "keydown",
    (ev) => {
      if (!stopButton || box.hidden) return;
      const isEsc = ev.key === "Escape";
      const isSpace = ev.key === " " || ev.code === "Space";
      if (isEsc || (isSpace && !isTextEntry(ev.target))) {
        ev.preventDefault();
        emergencyStop();
      }
    },
    true,
  );
}

async function pollRuntime() {
  try {
    const rt = await api("/runtime");
    if (rt && rt.mode) setMode(rt.mode);
  } catch {
    // The header poll is best effort; a 401 already redirected to sign-in.
  }
}

// ---------------------------------------------------------------- header

/**
 * Set up a signed-in page: check the token, draw the header, install the STOP button.
 * `stopAlwaysVisible` keeps the button on screen even before the runtime reports "active"
 * (the session page).
 */
export async function initPage({ title, stopAlwaysVisible = false } = {}) {
  if (!requireToken()) return null;
  stopAlways = stopAlwaysVisible;
  const header = document.querySelector("header.top");
  if (header) {
    const nav = el(
      "nav",
      { "aria-label": "Main" },
      el("a", { href: "/patients", class: "brand" }, "Pneu-WREX console"),
      el("a", { href: "/patients" }, "Patients"),
    );
    const who = el("span", { class: "who", id: "who" });
    const out = el(
      "button",
      {
        type: "button",
        class: "link",
        onclick: async () => {
          try {
            await api("/auth/logout", { method: "POST" });
          } catch {
            /* signing out locally is enough */
          }
          setToken(null);
          location.assign("/login");
        },
      },
      "Sign out",
    );
    header.replaceChildren(nav, el("div", { class: "user" }, who, out));
  }
  if (title) document.title = `${title} – Pneu-WREX`;
  installStop();
  updateStopVisibility();
  pollRuntime();
  setInterval(pollRuntime, 1000);
  try {
    const me = await api("/auth/me");
    const whoNode = document.getElementById("who");
    if (whoNode && me) whoNode.textContent = `${me.email}${me.clinic ? " · " + me.clinic.name : ""}`;
    return me;
  } catch {
    return null;
  }
}
