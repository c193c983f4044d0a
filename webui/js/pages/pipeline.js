// Pipeline: build a template from chosen demos (curves with spread), launch jobs with the thesis's defaults.
import { $, $$, api, html, raw, showIn3d, toast } from "../api.js";
import { linePlot } from "../plot.js";

const JOINTS = ["ShoulderPitch", "ShoulderRoll", "ElbowYaw", "ElbowRoll", "WristYaw"];
const FORMS = {
  pipeline: { label: "Whole pipeline (template → augment → GRU per arm + SVM → evaluate)", fields: { input_mode: ["pixel", "bench"], template: ["mean", "dtw"], rows: 150528, interpolate: 0, epochs: 60, batch_size: 512, max_minutes: 5, off_grid: 24, seed: 0 } },
  train: { label: "Train", fields: { model: ["gru", "gru-m2m", "lstm", "svm"], arm: ["both", "left", "right"], source: ["augmented", "original"], input_mode: ["pixel", "bench"], template: ["mean", "dtw"], rows: 150528, fold: 0, interpolate: 0, epochs: 60, batch_size: 512, learning_rate: 0.001, patience: 8, max_minutes: 10, seed: 0 } },
  augment: { label: "Augment", fields: { arm: ["both", "left", "right"], rows: 150528, template: ["mean", "dtw"], input_mode: ["pixel", "bench"], seed: 0 } },
};

export async function render(root) {
  root.innerHTML = html`<section class="wide">
    <h2>Template</h2>
    <div class="toolbar"><label>Arm <select id="t-arm"><option>left</option><option>right</option></select></label>
      <label>Demos <select id="t-which"><option value="all">all but rejected</option><option value="accepted">accepted only</option></select></label>
      <label>Method <select id="t-method"><option>mean</option><option>dtw</option></select></label>
      <button id="t-build" class="primary">Build template</button><span id="t-msg"></span></div>
    <div id="t-plot"></div>
    <h2>Jobs</h2><div class="forms">${raw(Object.entries(FORMS).map(([kind, spec]) => jobForm(kind, spec)).join(""))}</div>
    </section>`;
  $("#t-build").onclick = buildTemplate;
  $$("form.job").forEach((form) => (form.onsubmit = (e) => submit(e, form)));
}

function jobForm(kind, spec) {
  const inputs = Object.entries(spec.fields).map(([name, value]) => Array.isArray(value)
    ? html`<label>${name} <select name="${name}">${raw(value.map((v) => html`<option>${v}</option>`).join(""))}</select></label>`
    : html`<label>${name} <input name="${name}" type="number" step="any" min="0" value="${value}" required></label>`);
  return html`<form class="job" data-kind="${kind}"><h3>${spec.label}</h3>${raw(inputs.join(""))}
    <div class="buttons"><button class="primary">Launch ${kind}</button><span class="msg"></span></div></form>`;
}

async function submit(e, form) {
  e.preventDefault();
  const params = {};
  for (const [name, value] of new FormData(form)) params[name] = form[name].type === "number" ? Number(value) : value;
  try {
    const job = await api("/api/jobs", { method: "POST", body: { kind: form.dataset.kind, params } });
    toast(`job ${job.id} queued`);
    location.hash = `#/jobs/${job.id}`;
  } catch (error) {
    $(".msg", form).textContent = error.message; // the form keeps its values
    $(".msg", form).className = "msg error";
  }
}

async function buildTemplate() {
  const arm = $("#t-arm").value;
  const status = $("#t-which").value === "accepted" ? "&status=accepted" : "";
  try {
    let demos = (await api(`/api/demos?arm=${arm}${status}&limit=500`)).data;
    if (!status) demos = demos.filter((d) => d.status !== "rejected");
    if (!demos.length) throw new Error(`no ${status ? "accepted " : ""}${arm}-arm demos: accept some on the Demos page first`);
    const t = await api("/api/templates", { method: "POST", body: { demo_ids: demos.map((d) => d.id), method: $("#t-method").value } });
    $("#t-msg").innerHTML = html`template ${t.id} from ${t.demo_ids.length} demos, ${t.duration_s.toFixed(2)} s <button id="t-3d">show in 3D</button>`;
    $("#t-msg").className = "";
    $("#t-3d").onclick = () => showIn3d({ what: "template", id: t.id }).catch((error) => toast(error.message, "error"));
    const steps = t.samples.map((_, i) => i + 1);
    linePlot($("#t-plot"), { x: steps, xLabel: "step", yLabel: "rad", series: JOINTS.map((name, j) => ({
      label: name, values: t.samples.map((q) => q[j]), lower: t.samples.map((q, i) => q[j] - t.spread[i][j]), upper: t.samples.map((q, i) => q[j] + t.spread[i][j]) })) });
  } catch (error) {
    $("#t-msg").textContent = error.message;
    $("#t-msg").className = "error";
  }
}
