// teachbench web UI: a hash router over the pages.
import { $, $$, api, auth, drawServing, forgetAuth, html, onSignInNeeded, toast } from "./api.js";
import * as accounts from "./pages/accounts.js";
import * as camera from "./pages/camera.js";
import * as demos from "./pages/demos.js";
import * as jobs from "./pages/jobs.js";
import * as models from "./pages/models.js";
import * as pipeline from "./pages/pipeline.js";
import * as robot from "./pages/robot.js";
import * as targets from "./pages/targets.js";
import * as view3d from "./pages/view3d.js";

// Every page once: its route, its title (the nav's link and the tab's title) and its module.
// A page module has `render(root, id, query, signal)`, and may have `leave()` (false: the user
// chose to stay); `signal` aborts when the page is left, and ends what the page started (listeners
// on the document, timers, event streams).
const PAGES = [
  ["demos", "Demos", demos],
  ["targets", "Targets", targets],
  ["pipeline", "Pipeline", pipeline],
  ["jobs", "Jobs", jobs],
  ["models", "Models", models],
  ["robot", "Robot", robot],
  ["3d", "3D view", view3d],
  ["camera", "Camera", camera],
  ["accounts", "Accounts", accounts],
];
const BY_ROUTE = Object.fromEntries(PAGES.map(([route, title, page]) => [route, { title, page }]));
$("#nav").innerHTML = PAGES.map(([route, title]) => html`<a href="#/${route}" data-page="${route}">${title}</a>`).join("");
let current = { page: null, hash: "", left: new AbortController() };
let routes = 0; // which navigation is the latest: a slower, older page must not report over it

async function route() {
  const [path, query] = (location.hash.replace(/^#\//, "") || "demos").split("?");
  const [asked, id] = path.split("/");
  const name = asked in BY_ROUTE ? asked : "demos"; // an unknown route shows Demos, and says so in the nav
  const { title, page } = BY_ROUTE[name];
  // A page with unsaved edits may keep the user: then the address goes back to where they were.
  if (current.page?.leave && current.page !== page && !current.page.leave()) {
    history.replaceState(null, "", current.hash);
    return;
  }
  current.left.abort();
  current = { page, hash: location.hash, left: new AbortController() };
  const mine = ++routes;
  document.title = `${title} · teachbench`;
  $$("#nav a").forEach((a) => {
    a.classList.toggle("active", a.dataset.page === name);
    if (a.dataset.page === name) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  });
  const state = await auth().catch(() => null);
  if (mine !== routes) return; // a later navigation (a hash change during sign-in) draws the page
  if (state?.logins && !state.user) {
    showSignIn();
    return;
  }
  drawUser(state);
  drawServing();
  // Each navigation draws into a root of its own: a slower render of a page already left then
  // writes into a detached element, never over the page the user is on now.
  const root = document.createElement("div");
  $("#page").replaceChildren(root);
  try {
    await page.render(root, id, new URLSearchParams(query ?? ""), current.left.signal);
  } catch (error) {
    if (mine !== routes) return; // the user has moved on; this page's half-finished render is moot
    $("#page").innerHTML = "";
    const p = document.createElement("p");
    p.className = "error";
    p.textContent = `This page could not load: ${error.message}`;
    $("#page").appendChild(p);
  }
}

// Checked again and again: a server that goes away (or comes back) shows in the header.
const HEALTH_EVERY_MS = 10_000;

async function health() {
  try {
    const h = await api("/api/health");
    $("#health").textContent = h.status === "ok" ? "server ok" : h.status;
    $("#health").classList.toggle("bad", h.status !== "ok");
  } catch {
    $("#health").textContent = "server unreachable";
    $("#health").classList.add("bad");
  }
}
setInterval(health, HEALTH_EVERY_MS);

// The robot's STOP is on every page while a motion runs there (the Robot page shows it at once).
const MOTION_EVERY_MS = 1000;

async function motion() {
  try {
    $("#robot-stop").hidden = !(await api("/api/link")).motion;
  } catch {
    // the health pill says when the server is away
  }
}
setInterval(motion, MOTION_EVERY_MS);
$("#robot-stop").onclick = () => robot.stopMotion();

// Who is signed in, in the header, with Sign out; nothing without accounts (one local user).
function drawUser(state) {
  const box = $("#user");
  box.hidden = !state?.logins;
  if (!state?.user) return;
  $("#user-name").textContent = `${state.user.name} · ${state.user.role}`;
}

$("#sign-out").onclick = async () => {
  await api("/api/auth/logout", { method: "POST" }).catch(() => null);
  forgetAuth();
  showSignIn();
};

// The sign-in page: the rest of the app is not drawn until the server knows who this is.
function showSignIn() {
  forgetAuth();
  $("#user").hidden = true;
  if ($("#signin-form")) return; // already asked (the header's polls hear 401s too): what is typed stays
  $("#page").innerHTML = html`<section class="signin"><h2>Sign in</h2>
    <p class="hint">This teachbench has accounts: sign in to see and teach. (Ask the lab's admin for one.)</p>
    <form id="signin-form"><label>name <input name="name" autocomplete="username" required maxlength="64"></label>
    <label>password <input name="password" type="password" autocomplete="current-password" required></label>
    <button class="primary">Sign in</button> <span class="msg" role="alert"></span></form></section>`;
  $("#signin-form").onsubmit = async (e) => {
    e.preventDefault();
    const form = e.target;
    try {
      await api("/api/auth/login", { method: "POST", body: { name: form.name.value, password: form.password.value } });
      forgetAuth();
      toast(`signed in as ${form.name.value}`);
      await route();
    } catch (error) {
      $(".msg", form).textContent = error.message;
    }
  };
}
onSignInNeeded(showSignIn);

window.addEventListener("hashchange", route);
health();
route();
