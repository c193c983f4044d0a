// Targets: J_T with its observations (camera thumbnails with the detected mark drawn on them).
import { $, $$, api, html, raw, showIn3d, toast } from "../api.js";
import { linePlot } from "../plot.js";

const STEPS = 50; // every demo of a grasp drawn on one normalised time axis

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
    $$("button.grasp-demos", list).forEach((b) => (b.onclick = () => showGraspDemos(page.data.find((t) => t.id === Number(b.dataset.id)), $(".grasp-panel", b.closest("article")))));
    $$("button.delete-obs", list).forEach((b) => (b.onclick = () => deleteObservation(Number(b.dataset.target), Number(b.dataset.id))));
    $$("button.delete-target", list).forEach((b) => (b.onclick = () => deleteTarget(Number(b.dataset.id))));
  } catch (error) {
    list.innerHTML = html`<p class="error">${error.message}</p>`;
  }
}

function card(t) {
  const observations = t.observations.map((o) => {
    const mark = html`<i class="mark" style="left:${(o.cx * 100).toFixed(1)}%;top:${(o.cy * 100).toFixed(1)}%"></i>`;
    const image = o.image ? html`<img src="/api/targets/${t.id}/observations/${o.id}/image" alt="observation ${o.id}">` : `<div class="noimg">no image</div>`;
    const odd = o.warning ? html` <span class="badge warn" title="${o.warning}">⚠ ${o.offset_mm.toFixed(0)} mm off</span>` : "";
    return html`<figure class="obs"><div class="thumb">${raw(image)}${raw(mark)}</div><figcaption>Cx ${o.cx.toFixed(3)} Cy ${o.cy.toFixed(3)}<br>Hp ${o.head_pitch.toFixed(2)} Hy ${o.head_yaw.toFixed(2)} ${o.detected ? "· detected" : ""}${raw(odd)}
      <button type="button" class="delete-obs" data-target="${t.id}" data-id="${o.id}" aria-label="delete observation ${o.id}">delete</button></figcaption></figure>`;
  });
  const mm = (v) => (1000 * v).toFixed(0);
  const where = t.cube_xy ? ` · cube at x ${mm(t.cube_xy[0])}, y ${mm(t.cube_xy[1])} mm` : "";
  return html`<article class="target"><h3>Target ${t.id} <small>${t.arm} arm · grasp point x ${mm(t.grasp_point[0])}, y ${mm(t.grasp_point[1])}, z ${mm(t.grasp_point[2])} mm${where}</small></h3>
    <table class="joints"><tr><th>J<sub>T</sub></th>${raw(t.joint_names.map((n) => html`<th>${n}</th>`).join(""))}</tr>
      <tr><td>rad</td>${raw(t.joints.map((v) => html`<td class="mono">${v.toFixed(3)}</td>`).join(""))}</tr></table>
    ${raw(t.notes ? html`<p>${t.notes}</p>` : "")}
    <div class="obs-row">${raw(observations.join(""))}</div>
    <button class="grasp-demos" data-id="${t.id}">All demos of this grasp</button> <button class="delete-target" data-id="${t.id}">Delete target</button><div class="grasp-panel"></div>
    <form class="add-obs" data-id="${t.id}"><label>Add an observation from a photo <input type="file" name="image" accept="image/png,image/jpeg" required></label>
      <label>head pitch (rad, when the photo was taken) <input name="head_pitch" type="number" step="0.001" required></label>
      <label>head yaw (rad) <input name="head_yaw" type="number" step="0.001" required></label>
      <button>upload</button> <span class="msg"></span></form></article>`;
}

async function addObservation(e, form) {
  e.preventDefault();
  try {
    const added = await api(`/api/targets/${form.dataset.id}/observations`, { method: "POST", form: new FormData(form) });
    toast(added.warning ? `observation added, but ${added.warning}` : "observation added", added.warning ? "error" : "ok");
    await load();
  } catch (error) {
    $(".msg", form).textContent = error.message;
    $(".msg", form).className = "msg error";
  }
}

async function deleteObservation(targetId, id) {
  if (!confirm(`Delete observation ${id} of target ${targetId}? Models trained on it keep their copy; new ones will not see it.`)) return;
  try {
    await api(`/api/targets/${targetId}/observations/${id}`, { method: "DELETE" });
    toast(`observation ${id} deleted`);
    await load();
  } catch (error) {
    toast(error.message, "error");
  }
}

// What depends on a target is shown before it goes: the demos that end at its grasp would be
// counted as another target's (or none), which moves templates and odd-demo scores.
async function deleteTarget(id) {
  try {
    const demos = (await api(`/api/targets/${id}/demos`)).count;
    const depends = demos ? ` ${demos} demos end at this grasp: they would be counted as the nearest other target's.` : "";
    if (!confirm(`Delete target ${id} and its observations?${depends}`)) return;
    await api(`/api/targets/${id}`, { method: "DELETE" });
    toast(`target ${id} deleted`);
    await load();
  } catch (error) {
    toast(error.message, "error");
  }
}

// Every demo of one grasp on one plot with their template and its spread; click a curve to open it.
async function showGraspDemos(target, panel) {
  try {
    const demos = (await api(`/api/targets/${target.id}/demos`)).data;
    if (!demos.length) {
      panel.innerHTML = `<p class="empty">No demos end at this grasp.</p>`;
      return;
    }
    const template = await api("/api/templates", { method: "POST", body: { demo_ids: demos.map((d) => d.id) } });
    const full = await Promise.all(demos.map((d) => api(`/api/demos/${d.id}?max_points=400&span=motion`)));
    panel.innerHTML = html`<label>Joint <select class="joint">${raw(target.joint_names.map((n, j) => html`<option value="${j}">${n}</option>`).join(""))}</select></label>
      <button class="template3d">Show them in 3D</button><div class="grasp-plot"></div>
      <p class="hint">${demos.length} demos (template ${template.id}), each drawn as the template takes it: inside its trim, the holds before and after the motion left out; click a curve to open that demo.</p>`;
    const draw = () => {
      const j = Number($(".joint", panel).value);
      const x = Array.from({ length: STEPS }, (_, i) => i / (STEPS - 1));
      const curve = (samples) => x.map((u) => {
        const at = u * (samples.length - 1);
        const i = Math.min(Math.floor(at), samples.length - 2);
        return samples[i][j] + (samples[i + 1][j] - samples[i][j]) * (at - i);
      });
      const mean = curve(template.samples);
      const spread = curve(template.spread);
      const plot = linePlot($(".grasp-plot", panel), { x, xLabel: "normalised time", yLabel: "rad", series: [
        ...full.map((d) => ({ label: `demo ${d.id}`, values: curve(d.samples) })),
        { label: "template ± spread", values: mean, lower: mean.map((v, i) => v - spread[i]), upper: mean.map((v, i) => v + spread[i]), colour: "#000" },
      ] });
      $$("polyline", plot.svg).slice(0, full.length).forEach((line, i) => {
        line.style.cursor = "pointer";
        line.onclick = () => (location.hash = `#/demos?demo=${full[i].id}`);
      });
    };
    $(".joint", panel).onchange = draw;
    $(".template3d", panel).onclick = () => showIn3d({ what: "template", id: template.id }).catch((error) => toast(error.message, "error"));
    draw();
  } catch (error) {
    panel.innerHTML = html`<p class="error">${error.message}</p>`;
  }
}
