// The API client: JSON in and out, errors as plain-language messages; a signed-in browser's writes
// carry its CSRF token, and a server without accounts that guards writes asks for its token once.
const TOKEN_KEY = "teachbench.token";
let csrf = null; // the signed-in session's (GET /api/auth/state); its cookie is HttpOnly, out of reach
let signInNeeded = () => {}; // what to do when the server says to sign in (app.js shows the sign-in page)
export const onSignInNeeded = (fn) => (signInNeeded = fn);

// `code`: what kind of refusal the server says it is (e.g. "duplicate_motion"), to act on instead of the wording.
export class ApiError extends Error {
  constructor(message, code = null, status = 0) {
    super(message);
    this.code = code;
    this.status = status;
  }
}

// `ifMatch`: the ETag the change was made on (the server answers 412 when the row changed since);
// an answer's ETag comes back as its `etag` field.
export async function api(path, { method = "GET", body, form, blob = false, ifMatch } = {}) {
  const headers = {};
  if (ifMatch) headers["If-Match"] = ifMatch;
  const token = localStorage.getItem(TOKEN_KEY);
  if (token) headers.Authorization = `Bearer ${token}`;
  if (method !== "GET" && csrf) headers["X-CSRF-Token"] = csrf;
  let payload;
  if (form) payload = form;
  else if (body !== undefined) {
    headers["Content-Type"] = "application/json";
    payload = JSON.stringify(body);
  }
  const response = await fetch(path, { method, headers, body: payload });
  if (response.status === 401 && !path.startsWith("/api/auth/")) {
    // A wrong password is the sign-in form's to say; any other 401 means this tab must sign in.
    const state = await (await fetch("/api/auth/state")).json();
    if (state.logins) {
      if (token) localStorage.removeItem(TOKEN_KEY); // a server token from before its accounts
      signInNeeded();
    } else if (method !== "GET") {
      const given = prompt("This server needs an access token for changes. Token:");
      if (given) {
        localStorage.setItem(TOKEN_KEY, given);
        return api(path, { method, body, form, blob, ifMatch });
      }
    }
  }
  if (response.status === 204) return null;
  if (blob && response.ok) return response.blob(); // a file to save, e.g. an export
  const type = response.headers.get("content-type") ?? "";
  const data = type.includes("json") ? await response.json() : await response.text();
  if (!response.ok) throw new ApiError(describe(data, response), data?.code ?? null, response.status);
  const etag = response.headers.get("etag");
  if (etag && data && typeof data === "object") data.etag = etag;
  return data;
}

function describe(data, response) {
  const detail = data?.detail;
  if (Array.isArray(detail)) {
    // FastAPI's validation errors: name each field and what is wrong with it.
    return detail.map((d) => `${d.loc.filter((l) => l !== "body").join(".")}: ${d.msg}`).join("; ");
  }
  return detail ?? `${response.status} ${response.statusText}`;
}

// Who this tab is (GET /api/auth/state: whether logins are on, the user and role, the CSRF token),
// asked once per page load and again after signing in or out.
let authOnce = null;
export function auth() {
  authOnce ??= api("/api/auth/state").then((state) => {
    csrf = state.csrf;
    return state;
  });
  return authOnce;
}
export function forgetAuth() {
  authOnce = null;
  csrf = null;
}
const RANKS = { viewer: 0, teacher: 1, reviewer: 2, admin: 3 };
// Whether the signed-in user's role is ``role`` or above (the server checks it again: this only
// keeps the UI from offering what would be refused).
export async function may(role) {
  const { user } = await auth();
  return Boolean(user) && RANKS[user.role] >= RANKS[role];
}

// What the server knows that the UI would otherwise copy (GET /api/facts: the arms' joints, the
// statuses, the export formats, the report's figures), fetched once per page load.
let factsOnce = null;
export function facts() {
  factsOnce ??= api("/api/facts").catch((error) => {
    factsOnce = null; // a server that was away: ask again next time
    throw error;
  });
  return factsOnce;
}

// Every `ms` while the page that asked is shown: stops when its `signal` aborts (the router aborts
// it when the user leaves the page), so no timer outlives its page.
export function every(ms, fn, signal) {
  const timer = setInterval(fn, ms);
  signal.addEventListener("abort", () => clearInterval(timer), { once: true });
}

export const $ = (selector, root = document) => root.querySelector(selector);
export const $$ = (selector, root = document) => [...root.querySelectorAll(selector)];

export function html(strings, ...values) {
  return strings.reduce((out, s, i) => out + s + (i < values.length ? escape(values[i]) : ""), "");
}

export function raw(text) {
  return { raw: text };
}

function escape(value) {
  if (value && typeof value === "object" && "raw" in value) return value.raw;
  return String(value ?? "").replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}

// `action`: {label, run} for a button in the toast (e.g. Undo); the toast then stays a little longer.
export function toast(message, kind = "ok", action = null) {
  const box = $("#toast");
  box.textContent = message;
  box.className = kind;
  if (action) {
    const button = Object.assign(document.createElement("button"), { type: "button", textContent: action.label });
    button.onclick = () => { box.hidden = true; action.run(); };
    box.append(" ", button);
  }
  box.hidden = false;
  clearTimeout(toast.timer);
  toast.timer = setTimeout(() => (box.hidden = true), kind === "error" || action ? 8000 : 3000);
}

export function showError(where, error) {
  where.textContent = error.message;
  where.className = "error";
}

export async function showIn3d(request) {
  await api("/api/view/show", { method: "POST", body: request });
  location.hash = "#/3d";
}

const ROLE_NAMES = { left: "left", right: "right", selector: "hand selector" };

// The header's line on what predict serves (which model, since when, why on hover): drawn on
// every page, and again by a page that has just changed it.
export async function drawServing() {
  const line = $("#serving");
  try {
    const serving = (await api("/api/serving")).data;
    line.innerHTML = "";
    line.append("serving: ");
    serving.forEach((s, i) => {
      const part = document.createElement(s.model_id ? "a" : "span");
      part.textContent = s.model_id ? `${ROLE_NAMES[s.role]} ${s.kind.toUpperCase()} #${s.model_id}` : `${ROLE_NAMES[s.role]} none`;
      if (s.model_id) part.href = `#/models/${s.model_id}`;
      part.title = s.model_id ? `since ${new Date(s.since).toLocaleString()}: ${s.reason}` : s.reason;
      line.append(...(i ? [" · ", part] : [part]));
    });
  } catch (error) {
    line.textContent = `serving: unknown (${error.message})`;
  }
}
