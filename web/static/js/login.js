import { api, setToken } from "./api.js";
import { say } from "./common.js";

const form = document.getElementById("login");
const msg = document.getElementById("login-msg");

form.addEventListener("submit", async (ev) => {
  ev.preventDefault();
  const email = form.email.value.trim();
  const password = form.password.value;
  if (!email || !password) {
    say(msg, "Enter your email and password.", "error");
    (email ? form.password : form.email).focus();
    return;
  }
  say(msg, "");
  try {
    const out = await api("/auth/login", { method: "POST", body: { email, password }, auth: false });
    setToken(out.access_token);
    const next = new URLSearchParams(location.search).get("next");
    // Only same-site paths: never bounce a clinician to another origin.
    location.assign(next && next.startsWith("/") && !next.startsWith("//") ? next : "/patients");
  } catch (err) {
    say(msg, err.message, "error");
    form.password.select();
  }
});
