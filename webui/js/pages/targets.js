// Targets: J_T with its observations (camera thumbnails with the detected mark drawn on them).
import { $, $$, api, html, raw, toast } from "../api.js";

export async function render(root) {
  root.innerHTML = html`<section class="wide"><h2>Target records</h2>
    <p class="hint">Each target is a taught grasp posture J<sub>T</sub> with observations of the red mark (Cx, Cy in 0..1 of the image; head pitch and yaw in rad).</p>
    <div id="targets-list"></div></section>`;
  await load();
}

async function load() {
  const list = $("#targets-list");
  try {
    const page = await api("/api/targets?limit=500");
    if (!page.count) {
      list.innerHTML = `<p class="empty">No targets yet: capture one in the 3D view (Teach → Capture target), post one to /api/targets, or start with the example data.</p>`;
      return;
    }
    list.innerHTML = page.data.map(card).join("");
    $$("form.add-obs", list).forEach((form) => (form.onsubmit = (e) => addObservation(e, form)));
  } catch (error) {
    list.innerHTML = html`<p class="error">${error.message}</p>`;
  }
}

function card(t) {
  const observations = t.observations.map((o) => {
    const mark = html`<i class="mark" style="left:${(o.cx * 100).toFixed(1)}%;top:${(o.cy * 100).toFixed(1)}%"></i>`;
    const image = o.image ? html`<img src="/api/targets/${t.id}/observations/${o.id}/image" alt="observation ${o.id}">` : `<div class="noimg">no image</div>`;
    return html`<figure class="obs"><div class="thumb">${raw(image)}${raw(mark)}</div><figcaption>Cx ${o.cx.toFixed(3)} Cy ${o.cy.toFixed(3)}<br>Hp ${o.head_pitch.toFixed(2)} Hy ${o.head_yaw.toFixed(2)} ${o.detected ? "· detected" : ""}</figcaption></figure>`;
  });
  const mm = (v) => (1000 * v).toFixed(0);
  const where = t.cube_xy ? ` · cube at x ${mm(t.cube_xy[0])}, y ${mm(t.cube_xy[1])} mm` : "";
  return html`<article class="target"><h3>Target ${t.id} <small>${t.arm} arm · grasp point x ${mm(t.grasp_point[0])}, y ${mm(t.grasp_point[1])}, z ${mm(t.grasp_point[2])} mm${where}</small></h3>
    <table class="joints"><tr><th>J<sub>T</sub></th>${raw(t.joint_names.map((n) => html`<th>${n}</th>`).join(""))}</tr>
      <tr><td>rad</td>${raw(t.joints.map((v) => html`<td class="mono">${v.toFixed(3)}</td>`).join(""))}</tr></table>
    ${raw(t.notes ? html`<p>${t.notes}</p>` : "")}
    <div class="obs-row">${raw(observations.join(""))}</div>
    <form class="add-obs" data-id="${t.id}"><label>Add an observation from a photo <input type="file" name="image" accept="image/png,image/jpeg" required></label>
      <label>head pitch (rad, when the photo was taken) <input name="head_pitch" type="number" step="0.001" required></label>
      <label>head yaw (rad) <input name="head_yaw" type="number" step="0.001" required></label>
      <button>upload</button> <span class="msg"></span></form></article>`;
}

async function addObservation(e, form) {
  e.preventDefault();
  try {
    await api(`/api/targets/${form.dataset.id}/observations`, { method: "POST", form: new FormData(form) });
    toast("observation added");
    await load();
  } catch (error) {
    $(".msg", form).textContent = error.message;
    $(".msg", form).className = "msg error";
  }
}
