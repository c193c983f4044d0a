// teachbench web UI: a hash router over the pages.
import { $, $$, api } from "./api.js";
import * as camera from "./pages/camera.js";
import * as demos from "./pages/demos.js";
import * as jobs from "./pages/jobs.js";
import * as models from "./pages/models.js";
import * as pipeline from "./pages/pipeline.js";
import * as targets from "./pages/targets.js";
import * as view3d from "./pages/view3d.js";

const PAGES = { demos, targets, pipeline, jobs, models, "3d": view3d, camera };

async function route() {
  const [name, id] = (location.hash.replace(/^#\//, "") || "demos").split("/");
  const page = PAGES[name] ?? demos;
  $$("#nav a").forEach((a) => a.classList.toggle("active", a.dataset.page === name));
  try {
    await page.render($("#page"), id);
  } catch (error) {
    $("#page").innerHTML = "";
    const p = document.createElement("p");
    p.className = "error";
    p.textContent = `This page could not load: ${error.message}`;
    $("#page").appendChild(p);
  }
}

async function health() {
  try {
    const h = await api("/api/health");
    $("#health").textContent = h.status === "ok" ? "server ok" : h.status;
  } catch {
    $("#health").textContent = "server unreachable";
    $("#health").classList.add("bad");
  }
}

window.addEventListener("hashchange", route);
health();
route();
