// Jobs: a live list (SSE per running job) with progress bars; detail with log and loss curves.
import { $, $$, api, every, facts, html, raw, toast } from "../api.js";
import { linePlot } from "../plot.js";

const streams = new Map(); // job id → its event stream, while this page is shown
let active = []; // statuses in which a job may still change (the server's facts)

export async function render(root, jobId, _query, signal) {
  active = (await facts()).active_job_statuses;
  // Leaving the page ends its streams and its clock.
  signal.addEventListener("abort", () => {
    for (const source of streams.values()) source.close();
    streams.clear();
  }, { once: true });
  // Running jobs' durations count up every second, between the stream's events.
  every(1000, () => {
    for (const cell of $$("#jobs td.duration[data-started]")) cell.textContent = duration({ started_at: cell.dataset.started });
  }, signal);
  root.innerHTML = html`<section class="wide"><div class="split"><div><h2>Jobs</h2><table id="jobs"><thead><tr><th>#</th><th>kind</th><th>status</th><th>progress</th><th>duration</th></tr></thead><tbody></tbody></table></div>
    <div id="job-detail" class="detail"><p class="empty">Select a job to see its log and loss curves.</p></div></div></section>`;
  await loadList();
  if (jobId) await showJob(Number(jobId));
}

function duration(job) {
  if (!job.started_at) return "";
  const end = job.finished_at ? new Date(job.finished_at) : new Date();
  return `${Math.max(0, (end - new Date(job.started_at)) / 1000).toFixed(0)} s`;
}

function row(job) {
  const live = job.started_at && !job.finished_at ? html` data-started="${job.started_at}"` : "";
  return html`<tr data-id="${job.id}"><td>${job.id}</td><td>${job.kind}</td><td><span class="status ${job.status}">${job.status}</span></td>
    <td><progress max="1" value="${job.progress}"></progress> ${(job.progress * 100).toFixed(0)}%${left(job)}</td><td class="duration"${raw(live)}>${duration(job)}</td></tr>`;
}

// Time left at the speed the job has shown so far, not the guess made before it started (a busy
// machine's job says so as it goes); none before 2 %, when there is no speed to go by.
function left(job) {
  if (job.status !== "running" || !job.started_at || job.progress < 0.02) return "";
  const s = Math.max(0, (Date.now() - new Date(job.started_at)) / 1000) * (1 - job.progress) / job.progress;
  return ` · about ${s < 90 ? `${Math.round(s)} s` : `${Math.round(s / 60)} min`} left at the speed so far`;
}

async function loadList() {
  const body = $("#jobs tbody");
  if (!body) return;
  try {
    const jobs = (await api("/api/jobs?limit=100")).data;
    body.innerHTML = jobs.length ? jobs.map(row).join("") : `<tr><td colspan="5" class="empty">No jobs yet: launch one from the Pipeline page.</td></tr>`;
    $$("#jobs tbody tr[data-id]").forEach((tr) => (tr.onclick = () => (location.hash = `#/jobs/${tr.dataset.id}`)));
    for (const job of jobs) if (active.includes(job.status)) follow(job.id);
  } catch (error) {
    toast(error.message, "error");
  }
}

function follow(id) {
  if (streams.has(id)) return;
  const source = new EventSource(`/api/jobs/${id}/events`);
  streams.set(id, source);
  source.addEventListener("job", (e) => {
    const job = JSON.parse(e.data);
    const tr = $(`#jobs tr[data-id="${id}"]`);
    if (tr) tr.outerHTML = row(job);
    $$("#jobs tbody tr[data-id]").forEach((r) => (r.onclick = () => (location.hash = `#/jobs/${r.dataset.id}`)));
    if ($("#job-detail")?.dataset.id === String(id)) drawJob(job);
    if (!active.includes(job.status)) {
      source.close();
      streams.delete(id);
    }
  });
  source.onerror = () => { source.close(); streams.delete(id); };
}

async function showJob(id) {
  try {
    const job = await api(`/api/jobs/${id}`);
    $("#job-detail").dataset.id = String(id);
    drawJob(job);
    if (active.includes(job.status)) follow(id);
  } catch (error) {
    toast(error.message, "error");
  }
}

function drawJob(job) {
  const pane = $("#job-detail");
  const models = job.result?.model_ids ?? [];
  pane.innerHTML = html`<h2>Job ${job.id} <small>${job.kind} · <span class="status ${job.status}">${job.status}</span></small></h2>
    <p><progress max="1" value="${job.progress}"></progress> ${(job.progress * 100).toFixed(0)}% ${job.message}${left(job)}</p>
    <div class="buttons">${raw(active.includes(job.status) ? `<button id="cancel" class="danger">Cancel</button>` : "")}
      ${raw(["failed", "cancelled", "interrupted"].includes(job.status) ? `<button id="retry">Retry</button>` : "")}
      ${raw(job.status !== "running" ? `<button id="delete-job" class="danger">Delete job</button>` : "")}
      ${raw(models.map((m) => `<a href="#/models/${m}">model ${m}</a>`).join(" "))}</div>
    ${raw(job.result?.table?.length ? html`<h3>${studyHeading(job.result)}</h3><pre class="mono study-table">${job.result.table.join("\n")}</pre>` : "")}
    ${raw(job.result?.looks ? sequentialResult(job.result) : "")}
    <div id="loss"></div><details open><summary>parameters</summary><pre class="mono">${JSON.stringify(job.params, null, 1)}</pre></details>
    <h3>Log</h3><pre class="log mono">${(job.log ?? []).join("\n")}</pre>`;
  const metrics = job.metrics ?? [];
  if (metrics.length) {
    // One curve per trained model (each arm's), on one epoch axis.
    const names = [...new Set(metrics.map((m) => m.series ?? "model"))];
    const epochs = Math.max(...metrics.map((m) => m.epoch));
    const x = Array.from({ length: epochs }, (_, i) => i + 1);
    const curve = (name, key) => x.map((e) => metrics.find((m) => (m.series ?? "model") === name && m.epoch === e)?.[key] ?? NaN);
    linePlot($("#loss"), { x, xLabel: "epoch", yLabel: "MSE", wholeX: true, title: "training and validation loss per epoch", series: names.flatMap((name) => [
      { label: `${name}: train`, values: curve(name, "train_loss") }, { label: `${name}: validation`, values: curve(name, "validation_loss") }]) });
  }
  $("#cancel")?.addEventListener("click", async () => { try { drawJob(await api(`/api/jobs/${job.id}/cancel`, { method: "POST" })); } catch (error) { toast(error.message, "error"); } });
  $("#delete-job")?.addEventListener("click", async () => {
    if (!confirm(`Delete job ${job.id}? What it made (models, datasets) is kept.`)) return;
    try { await api(`/api/jobs/${job.id}`, { method: "DELETE" }); location.hash = "#/jobs"; await loadList(); } catch (error) { toast(error.message, "error"); }
  });
  $("#retry")?.addEventListener("click", async () => { try { const j = await api(`/api/jobs/${job.id}/retry`, { method: "POST" }); location.hash = `#/jobs/${j.id}`; } catch (error) { toast(error.message, "error"); } });
}

// A sequential A/B's verdict and each look at the data (the stopping rule: p ≤ α / looks).
function sequentialResult(result) {
  const [a, b] = [result.first_ids.join(", "), result.second_ids.join(", ")];
  const winner = result.better === "first" ? `#${a}` : `#${b}`;
  const verdict = result.separated ? `${winner} is better after ${result.trials.length} trials` : `not separated within ${result.plan.budget} trials`;
  const rows = result.looks.map((l) => html`<tr><td>${l.trials}</td><td>${l.first_successes}</td><td>${l.second_successes}</td><td>${l.only_first} / ${l.only_second}</td><td>${l.p.toPrecision(3)}</td></tr>`);
  return html`<h3 class="verdict">${verdict}</h3>
    <p class="hint">Each look stops the trials when p ≤ ${result.plan.alpha_per_look.toPrecision(3)} (α ${result.plan.alpha} over ${Math.ceil(result.plan.budget / result.plan.batch)} planned looks). Success: #${a} ${result.first.successes}/${result.first.trials}, #${b} ${result.second.successes}/${result.second.trials}.</p>
    <table class="metrics"><thead><tr><th>trials</th><th>#${a} grasped</th><th>#${b} grasped</th><th>only one</th><th>p (exact McNemar)</th></tr></thead><tbody>${raw(rows.join(""))}</tbody></table>`;
}

// A study's results heading: a method study's configurations, or a data-efficiency curve's points.
function studyHeading(result) {
  const took = `${Math.round(result.wall_seconds)} s`;
  if (result.curve) return `Data-efficiency curve (${result.points.length} points, ${took})`;
  return `Results (${result.succeeded} of ${result.configurations} configurations${result.failed ? `, ${result.failed} failed` : ""}; ${result.executor}, ${took})`;
}
