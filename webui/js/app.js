// teachbench web UI: a hash router over the pages.
import { $, $$, api, drawServing, REVIEWER_KEY } from "./api.js";
import * as camera from "./pages/camera.js";
import * as demos from "./pages/demos.js";
import * as jobs from "./pages/jobs.js";
import * as models from "./pages/models.js";
import * as pipeline from "./pages/pipeline.js";
import * as targets from "./pages/targets.js";
import * as view3d from "./pages/view3d.js";

const PAGES = { demos, targets, pipeline, jobs, models, "3d": view3d, camera };

const TITLES = { demos: "Demos", targets: "Targets", pipeline: "Pipeline", jobs: "Jobs", models: "Models", "3d": "3D view", camera: "Camera" };
let current = { page: null, hash: "" };
let routes = 0; // which navigation is the latest: a slower, older page must not report over it

async function route() {
  const [path, query] = (location.hash.replace(/^#\//, "") || "demos").split("?");
  const [asked, id] = path.split("/");
  const name = asked in PAGES ? asked : "demos"; // an unknown route shows Demos, and says so in the nav
  const page = PAGES[name];
  // A page with unsaved edits may keep the user: then the address goes back to where they were.
  if (current.page?.leave && current.page !== page && !current.page.leave()) {
    history.replaceState(null, "", current.hash);
    return;
  }
  current = { page, hash: location.hash };
  const mine = ++routes;
  document.title = `${TITLES[name]} · teachbench`;
  $$("#nav a").forEach((a) => {
    a.classList.toggle("active", a.dataset.page === name);
    if (a.dataset.page === name) a.setAttribute("aria-current", "page");
    else a.removeAttribute("aria-current");
  });
  drawServing();
  try {
    await page.render($("#page"), id, new URLSearchParams(query ?? ""));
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

$("#reviewer").value = localStorage.getItem(REVIEWER_KEY) ?? "";
$("#reviewer").onchange = (e) => localStorage.setItem(REVIEWER_KEY, e.target.value.trim());

window.addEventListener("hashchange", route);
health();
route();
