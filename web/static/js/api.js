// Thin client for the pneuwrex JSON API: bearer token in sessionStorage, errors as
// exceptions carrying the API's {"detail"} message, and a redirect to sign-in on 401.

const TOKEN_KEY = "pneuwrex.token";
let configPromise = null;

/** The console's config: {api_base, viewer_port}. Fetched once per page. */
export function config() {
  if (!configPromise) {
    configPromise = fetch("/console/config.json")
      .then((r) => (r.ok ? r.json() : { api_base: "/api/v1", viewer_port: 8080 }))
      .catch(() => ({ api_base: "/api/v1", viewer_port: 8080 }));
  }
  return configPromise;
}

export function token() {
  return sessionStorage.getItem(TOKEN_KEY);
}

export function setToken(value) {
  if (value) sessionStorage.setItem(TOKEN_KEY, value);
  else sessionStorage.removeItem(TOKEN_KEY);
}

/** Send the browser to sign-in, remembering where it was. */
export function toLogin() {
  const here = location.pathname + location.search;
  const next = here.startsWith("/login") ? "/patients" : here;
  location.assign("/login?next=" + encodeURIComponent(next));
}

/** Redirect to sign-in at once when there is no token. */
export function requireToken() {
  if (!token()) {
    toLogin();
    return false;
  }
  return true;
}

export class ApiError extends Error {
  constructor(status, detail) {
    super(detail);
    this.status = status;
    this.detail = detail;
  }
}

/** Turn FastAPI's error bodies (a string or a list of validation errors) into text. */
export function detailText(body, status) {
  const d = body && body.detail;
  if (typeof d === "string") return d;
  if (Array.isArray(d)) {
    return d
      .map((e) => {
        const loc = Array.isArray(e.loc) ? e.loc.filter((p) => p !== "body").join(".") : "";
        return loc ? `${loc}: ${e.msg}` : e.msg;
      })
      .join("; ");
  }
  return `request failed (${status})`;
}

/**
 * Call the API. `path` is relative to api_base ("/patients"). Returns parsed JSON (or
 * null for an empty body). Throws ApiError; on 401 it also sends the browser to sign-in.
 */
export async function api(path, { method = "GET", body, auth = true } = {}) {
  const cfg = await config();
  const headers = { Accept: "application/json" };
  if (body !== undefined) headers["Content-Type"] = "application/json";
  const t = token();
  if (auth && t) headers.Authorization = `Bearer ${t}`;
  const resp = await fetch(cfg.api_base + path, {
    method,
    headers,
    body: body === undefined ? undefined : JSON.stringify(body),
  });
  const text = await resp.text();
  let data = null;
  if (text) {
    try {
      data = JSON.parse(text);
    } catch {
      data = { detail: text };
    }
  }
  if (resp.status === 401 && auth) {
    setToken(null);
    toLogin();
    throw new ApiError(401, detailText(data, 401));
  }
  if (!resp.ok) throw new ApiError(resp.status, detailText(data, resp.status));
  return data;
}

/** Absolute URL of an API path (for links such as the CSV export). */
export async function apiUrl(path) {
  const cfg = await config();
  return cfg.api_base + path;
}

/** ws:// or wss:// URL of the runtime stream with the token in the query. */
export async function runtimeSocketUrl() {
  const cfg = await config();
  const proto = location.protocol === "https:" ? "wss:" : "ws:";
  return `${proto}//${location.host}${cfg.api_base}/runtime/ws?token=${encodeURIComponent(token() || "")}`;
}
