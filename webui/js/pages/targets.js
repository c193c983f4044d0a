// Targets: J_T with its observations (camera thumbnails with the detected mark drawn on them).
import { $, $$, api, every, html, raw, showIn3d, toast } from "../api.js";
import { linePlot } from "../plot.js";

const STEPS = 50; // every demo of a grasp drawn on one normalised time axis

export async function render(root, id, query, signal) {
  root.innerHTML = html`<section class="wide" id="calibration"><h2>Robot calibration</h2>
    <p class="hint">A real Pepper is not its URDF: encoder offsets, link lengths and the camera's mount differ by a little, and a planner that trusts the URDF misses by that. Calibration fits them from these targets (the hand on the mark, and the mark seen from several head angles); training then plans with the newest calibration unless its <code>robot_model</code> says <code>urdf</code>.</p>
    <button id="calibrate">Calibrate from these targets</button> <span id="calibrate-status" class="msg"></span>
    <div id="calibration-result"></div></section>
    <section class="wide"><h2>Target records</h2>
    <p class="hint">Each target is a taught grasp posture J<sub>T</sub> with observations of the red mark (Cx, Cy in 0..1 of the image; head pitch and yaw in rad).</p>
    <div id="targets-list"></div></section>`;
  $("#calibrate").onclick = () => startCalibration(signal);
  await Promise.all([load(), loadCalibration()]);
}

async function startCalibration(signal) {
  const status = $("#calibrate-status");
  try {
    const job = await api("/api/jobs", { method: "POST", body: { kind: "calibrate", params: {} } });
    status.textContent = `job ${job.id} queued`;
    status.className = "msg";
    const watch = new AbortController();
    signal.addEventListener("abort", () => watch.abort(), { once: true });
    every(1000, async () => {
      const now = await api(`/api/jobs/${job.id}`);
      status.textContent = `job ${job.id}: ${now.status} · ${now.message}`;
      if (["succeeded", "failed", "cancelled", "interrupted"].includes(now.status)) {
        watch.abort();
        status.className = now.status === "succeeded" ? "msg ok" : "msg error";
        await loadCalibration();
      }
    }, watch.signal);
  } catch (error) {
    status.textContent = error.message;
    status.className = "msg error";
  }
}

const UNITS = { rad: ["mrad", 1000], m: ["mm", 1000], scale: ["%", 100] };

async function loadCalibration() {
  const box = $("#calibration-result");
  try {
    const page = await api("/api/calibrations?limit=1");
    if (!page.count) {
      box.innerHTML = `<p class="empty">Not calibrated yet: training plans with the URDF.</p>`;
      return;
    }
    const c = page.data[0];
    const shown = (p, value) => (value == null ? "" : (value * UNITS[p.unit][1]).toFixed(2));
    const rows = c.summary.parameters.map((p) => html`<tr class="${p.fitted ? "" : "held"}"><td>${p.name}</td><td class="mono">${p.fitted ? shown(p, p.estimate) : "held at 0"}</td>
      <td class="mono">${p.fitted ? "± " + shown(p, p.std) : ""}</td><td class="mono">${p.fitted && p.held_bias ? "± " + shown(p, p.held_bias) : ""}</td><td class="mono">${p.interval95 != null ? "± " + shown(p, p.interval95) : ""}</td><td>${UNITS[p.unit][0]}</td><td>${p.description}</td></tr>`);
    const arms = Object.entries(c.summary.arms).map(([arm, a]) => html`<tr><td>${arm}</td><td class="mono">${a.before.median_mm.toFixed(2)} / ${a.before.p90_mm.toFixed(2)}</td>
      <td class="mono">${a.after.median_mm.toFixed(2)} / ${a.after.p90_mm.toFixed(2)}</td><td class="mono">${a.leave_one_out ? `${a.leave_one_out.median_mm.toFixed(2)} / ${a.leave_one_out.p90_mm.toFixed(2)}` : "not run"}</td><td>${a.targets.length}</td></tr>`);
    // Runs on the robot join the fit for the camera only (their hand need not be on the mark): their
    // hand-to-mark on the fit is how far those runs ended from the mark.
    const runs = Object.entries(c.summary.runs ?? {}).map(([arm, r]) => html`<tr class="runs"><td>${arm}, robot runs</td><td>–</td>
      <td class="mono">${r.after.median_mm.toFixed(2)} / ${r.after.p90_mm.toFixed(2)}</td><td>camera only</td><td>${r.ids.length} runs</td></tr>`);
    box.innerHTML = html`<p>Calibration ${c.id} (${new Date(c.created_at).toLocaleString()}, job ${c.job_id ?? "–"}, ${c.target_ids.length} targets)${c.in_use ? " · in use" : ""}. Image residual ${c.summary.pixel_rms.toFixed(2)} px.</p>
      <table class="calibration-residuals"><tr><th>arm</th><th>hand ↔ mark on the URDF (median / p90 mm)</th><th>calibrated</th><th>leave one target out</th><th>targets</th></tr>${raw(arms.join(""))}${raw(runs.join(""))}</table>
      ${raw(residualMap(c.summary.arms))}
      ${raw(observabilityReport(c.summary.observability))}
      <details><summary>Parameters (${c.summary.parameters.length - c.summary.held.length} fitted, ${c.summary.held.length} held: the targets cannot tell them apart)</summary>
      <table class="calibration-parameters"><tr><th>parameter</th><th>estimate</th><th>± std</th><th>± from held ones</th><th>95 % interval</th><th>unit</th><th></th></tr>${raw(rows.join(""))}</table></details>`;
    $$(".cube-here", box).forEach((b) => (b.onclick = () => api("/api/view/cube", { method: "POST", body: { x: Number(b.dataset.x), y: Number(b.dataset.y) } })
      .then(() => toast("the cube is there in the 3D view")).catch((error) => toast(error.message, "error"))));
  } catch (error) {
    box.innerHTML = html`<p class="error">${error.message}</p>`;
  }
}

// What the targets cannot determine, why, and the one target (and head angles) that would pin
// each best: a button puts the cube there in the 3D view, to teach it.
function observabilityReport(groups) {
  if (!groups) return "";
  const open = Object.entries(groups).flatMap(([group, entries]) => entries.filter((e) => !e.determined).map((e) => ({ group, ...e })));
  if (!open.length) return `<p class="observability">The targets and views determine every parameter.</p>`;
  const items = open.map((e) => {
    const add = e.add
      ? html` <span class="teach-target">Teach a ${e.add.arm}-arm target at x ${e.add.x}, y ${e.add.y} m, seen with head yaw ${e.add.head_yaw[0]}…${e.add.head_yaw[1]} rad: it would then be ${e.add.determined_after ? "determined" : "pinned better"} (± ${e.add.std_after.toPrecision(2)}).</span> <button class="cube-here" data-x="${e.add.x}" data-y="${e.add.y}">Put the cube there in 3D</button>`
      : "";
    return html`<li><strong>${e.name}</strong> (${e.group}): ${e.why}.${raw(add)}</li>`;
  });
  return html`<div class="observability"><h3>What the targets cannot determine</h3><ul>${raw(items.join(""))}</ul></div>`;
}

// The taught marks on the bench seen from above (x forward up the page, y left to the left), each
// a circle whose radius is its hand-to-mark residual: grey on the URDF, green calibrated, leave one out as a ring.
function residualMap(arms) {
  const points = Object.values(arms).flatMap((a) => a.marks_xy.map((xy, i) => ({ xy, before: a.before_mm[i], after: a.after_mm[i], loo: a.leave_one_out_mm?.[i] })));
  if (!points.length) return "";
  const xs = points.map((p) => p.xy[0]), ys = points.map((p) => p.xy[1]);
  const [w, h, pad] = [640, 220, 30];
  const sx = (y) => pad + ((Math.max(...ys) - y) / (Math.max(...ys) - Math.min(...ys) || 1)) * (w - 2 * pad);
  const sy = (x) => h - pad - ((x - Math.min(...xs)) / (Math.max(...xs) - Math.min(...xs) || 1)) * (h - 2 * pad);
  const r = (mm) => Math.max(1.5, Math.min(25, 2 * (Number.isFinite(mm) ? mm : 0)));
  const marks = points.map((p) => `<g><title>x ${(1000 * p.xy[0]).toFixed(0)} mm, y ${(1000 * p.xy[1]).toFixed(0)} mm: URDF ${p.before.toFixed(2)} mm, calibrated ${p.after.toFixed(2)} mm, left out ${Number(p.loo).toFixed(2)} mm</title>
    <circle cx="${sx(p.xy[1]).toFixed(1)}" cy="${sy(p.xy[0]).toFixed(1)}" r="${r(p.before).toFixed(1)}" fill="#9994"/>
    <circle cx="${sx(p.xy[1]).toFixed(1)}" cy="${sy(p.xy[0]).toFixed(1)}" r="${r(p.loo).toFixed(1)}" fill="none" stroke="#2a7"/>
    <circle cx="${sx(p.xy[1]).toFixed(1)}" cy="${sy(p.xy[0]).toFixed(1)}" r="${r(p.after).toFixed(1)}" fill="#2a7"/></g>`);
  return `<svg class="residual-map" viewBox="0 0 ${w} ${h}" width="${w}" height="${h}" role="img" aria-label="hand-to-mark residual per taught placement">
    <text x="${pad}" y="14" font-size="11">Hand ↔ mark per placement, 2 px per mm: grey URDF, green calibrated, ring left out</text>${marks.join("")}</svg>`;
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
