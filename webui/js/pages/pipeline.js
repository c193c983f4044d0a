// Pipeline: build a template from chosen demos (curves with spread), launch jobs with the server's defaults and presets.
import { $, $$, api, facts, html, raw, showIn3d, toast } from "../api.js";
import { linePlot } from "../plot.js";

export async function render(root) {
  root.innerHTML = html`<section class="wide">
    <h2>Template</h2>
    <div class="toolbar"><label>Arm <select id="t-arm">${raw((await facts()).arms.map((a) => html`<option>${a}</option>`).join(""))}</select></label>
      <label>Demos <select id="t-which"><option value="all">all but rejected</option><option value="accepted">accepted only</option></select></label>
      <label>Method <select id="t-method"><option>mean</option><option>dtw</option></select></label>
      <button id="t-build" class="primary">Build template</button><span id="t-msg"></span></div>
    <div id="t-plot"></div>
    <h2>Jobs</h2><div class="forms"></div>
    </section>`;
  $("#t-build").onclick = buildTemplate;
  // The forms come from the server's job-kind registry (each kind's params model): fields, presets,
  // help, in the registry's order; kinds started from another page (evaluate, calibrate) are not here.
  const kinds = await api("/api/jobs/kinds");
  const forms = Object.keys(kinds).filter((kind) => kinds[kind].form === "pipeline");
  $(".forms").innerHTML = forms.map((kind) => jobForm(kind, kinds[kind])).join("");
  $$("form.job").forEach((form) => {
    const spec = kinds[form.dataset.kind];
    const defaults = Object.fromEntries(Object.entries(spec.fields).map(([name, f]) => [name, f.default]));
    form.onsubmit = (e) => submit(e, form);
    form.preset?.addEventListener("change", () => fill(form, { ...defaults, ...spec.presets[form.preset.value] }));
  });
}

const LONG_JOB_S = 180; // warn before starting a job the bench figures put above three minutes

function field(name, spec) {
  const { type, default: value, description: help, choices } = spec;
  const error = html`<span class="field-error" data-for="${name}"></span>`;
  if (type === "list") return html`<label title="${help} Comma-separated${choices ? `: ${choices.join(", ")}` : ""}.">${name} <input name="${name}" data-type="list" data-items="${spec.items ?? "string"}" value="${value.join(", ")}" required>${raw(error)}</label>`;
  if (type === "choice") return html`<label title="${help}">${name} <select name="${name}">${raw(choices.map((v) => html`<option ${v === value ? "selected" : ""}>${v}</option>`).join(""))}</select></label>`;
  if (type === "object") return html`<label class="wide-field" title="${help}">${name} <textarea name="${name}" data-type="json" rows="2">${JSON.stringify(value)}</textarea>${raw(error)}</label>`;
  if (type === "boolean") return html`<label title="${help}">${name} <select name="${name}" data-type="boolean"><option ${value ? "selected" : ""}>true</option><option ${value ? "" : "selected"}>false</option></select></label>`;
  const [lo, hi] = spec.bounds ?? ["", ""];
  return html`<label title="${help}">${name} <input name="${name}" type="number" step="${type === "integer" ? 1 : "any"}" min="${lo}" max="${hi}" value="${value}" required>${raw(error)}</label>`;
}

function jobForm(kind, spec) {
  const inputs = Object.entries(spec.fields).map(([name, f]) => field(name, f));
  return html`<form class="job" data-kind="${kind}"><h3 title="${spec.description}">${spec.title}</h3>${raw(inputs.join(""))}
    <div class="buttons"><button class="primary">Launch ${kind}</button><span class="msg"></span></div></form>`;
}

function fill(form, values) {
  for (const [name, value] of Object.entries(values)) if (form[name] && name !== "preset") form[name].value = String(value);
}

async function submit(e, form) {
  e.preventDefault();
  const params = {};
  for (const [name, value] of new FormData(form)) {
    const input = form[name];
    const type = input.type === "number" ? "number" : input.dataset.type;
    const list = () => value.split(",").map((v) => v.trim()).filter(Boolean).map((v) => (input.dataset.items === "integer" ? Number(v) : v));
    const json = () => { try { return JSON.parse(value); } catch { return value; } }; // the server names what is not JSON
    params[name] = type === "number" ? Number(value) : type === "boolean" ? value === "true" : type === "list" ? list() : type === "json" ? json() : value;
  }
  $$(".field-error", form).forEach((span) => (span.textContent = ""));
  try {
    const body = { kind: form.dataset.kind, params };
    const estimate = await api("/api/jobs/estimate", { method: "POST", body });
    if (estimate.total > LONG_JOB_S) {
      const stages = Object.entries(estimate).filter(([k]) => k !== "total").map(([k, v]) => `${k} ${Math.round(v)} s`).join(", ");
      if (!confirm(`This job should take about ${Math.round(estimate.total / 60)} min on this machine (${stages}). Start it?`)) return;
    }
    const job = await api("/api/jobs", { method: "POST", body });
    toast(`job ${job.id} queued`);
    location.hash = `#/jobs/${job.id}`;
  } catch (error) {
    // Every problem next to its field ("params.rows: …; params.epochs: …"); the form keeps its values.
    const rest = [];
    for (const part of error.message.split("; ")) {
      const match = part.match(/^params\.(\w+): (.*)$/);
      const span = match && $(`.field-error[data-for="${match[1]}"]`, form);
      if (span) span.textContent = match[2];
      else rest.push(part);
    }
    $(".msg", form).textContent = rest.join("; ") || "fix the fields marked in red";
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
    linePlot($("#t-plot"), { x: steps, xLabel: "step", yLabel: "rad", series: (await facts()).arm_joints.map((name, j) => ({
      label: name, values: t.samples.map((q) => q[j]), lower: t.samples.map((q, i) => q[j] - t.spread[i][j]), upper: t.samples.map((q, i) => q[j] + t.spread[i][j]) })) });
  } catch (error) {
    $("#t-msg").textContent = error.message;
    $("#t-msg").className = "error";
  }
}
