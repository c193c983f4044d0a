// The simulated mouth camera: render at any head angle, see the mark detected; detect in a photo.
import { $, api, html, raw } from "../api.js";

export async function render(root) {
  const robot = await api("/api/robot");
  root.innerHTML = html`<section class="wide"><h2>Simulated mouth camera</h2>
    <div class="toolbar"><label>Cube <select id="placement"><option value="">no cube</option>${raw(robot.placements.map((p, i) => `<option value="${i}">${i}: x ${p[0].toFixed(3)}, y ${p[1].toFixed(3)}</option>`).join(""))}</select></label>
      <label>Head pitch <input id="pitch" type="range" step="0.01" min="${robot.head.lower[0]}" max="${robot.head.upper[0]}" value="0"><output id="pitch-out"></output></label>
      <label>Head yaw <input id="yaw" type="range" step="0.01" min="${robot.head.lower[1]}" max="${robot.head.upper[1]}" value="0.45"><output id="yaw-out"></output></label>
      <label>Resolution <select id="resolution"><option>320x240</option><option selected>640x480</option></select></label></div>
    <div class="frame"><img id="camera" alt="mouth camera render"><div id="cross" hidden></div></div>
    <p id="detection" class="mono"></p>
    <h3>Detect the mark in a photo</h3><label for="photo">A photo from the mouth camera (PNG or JPEG)</label> <input id="photo" type="file" accept="image/png,image/jpeg"><p id="photo-result" class="mono"></p></section>`;
  $("#placement").value = "20";
  // Live while a slider moves: one render in flight at a time, the newest position drawn next.
  for (const id of ["#pitch", "#yaw"]) $(id).addEventListener("input", showLive);
  for (const id of ["#placement", "#resolution"]) $(id).addEventListener("change", showLive);
  $("#photo").addEventListener("change", detectPhoto);
  await showLive();
}

async function detect(blob, name, missingOk = false) {
  const form = new FormData();
  form.append("image", blob, name);
  return api(`/api/robot/detect${missingOk ? "?missing_ok=true" : ""}`, { method: "POST", form });
}

let rendering = false;
let again = false;

async function showLive() {
  if (rendering) {
    again = true;
    return;
  }
  rendering = true;
  try {
    do {
      again = false;
      await showCamera();
    } while (again);
  } finally {
    rendering = false;
  }
}

async function showCamera() {
  const params = new URLSearchParams({ head_pitch: $("#pitch").value, head_yaw: $("#yaw").value, resolution: $("#resolution").value });
  if ($("#placement").value !== "") params.set("placement", $("#placement").value);
  $("#pitch-out").value = Number($("#pitch").value).toFixed(2);
  $("#yaw-out").value = Number($("#yaw").value).toFixed(2);
  const response = await fetch(`/api/robot/camera.png?${params}`);
  if (!response.ok) {
    $("#detection").textContent = (await response.json()).detail;
    $("#detection").className = "mono error";
    return;
  }
  const blob = await response.blob();
  $("#camera").src = URL.createObjectURL(blob);
  try {
    const mark = await detect(blob, "render.png", true); // no mark in view is an answer, not an error
    $("#cross").hidden = !mark.found;
    if (mark.found) Object.assign($("#cross").style, { left: `${mark.cx * 100}%`, top: `${mark.cy * 100}%` }); // of the frame, at any resolution
    $("#detection").textContent = mark.found ? `mark at Cx = ${mark.cx.toFixed(4)}, Cy = ${mark.cy.toFixed(4)} (${mark.area_px} px)` : `no mark in view: ${mark.reason}`;
    $("#detection").className = "mono";
  } catch (error) {
    $("#cross").hidden = true;
    $("#detection").textContent = error.message;
    $("#detection").className = "mono error";
  }
}

async function detectPhoto() {
  const file = $("#photo").files[0];
  if (!file) return;
  try {
    const mark = await detect(file, file.name);
    $("#photo-result").textContent = `${file.name}: Cx = ${mark.cx.toFixed(4)}, Cy = ${mark.cy.toFixed(4)}`;
    $("#photo-result").className = "mono";
  } catch (error) {
    $("#photo-result").textContent = `${file.name}: ${error.message}`;
    $("#photo-result").className = "mono error";
  }
}
