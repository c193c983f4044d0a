// Models: metrics table, the evaluation report's figures, side-by-side comparison, download, 3D.
import { $, $$, api, drawServing, facts, html, may, raw, showIn3d, toast } from "../api.js";


export async function render(root, modelId) {
  root.innerHTML = html`<section class="wide"><h2>Models</h2>
    <table id="models"><thead><tr><th>compare</th><th>#</th><th>kind</th><th>arm</th><th>inputs</th><th>robot model</th><th>rows</th><th>median mm</th><th>p90 mm</th><th>epochs</th><th>SVM CV</th><th>closed loop (grid / off)</th><th>decision</th><th></th></tr></thead><tbody></tbody></table>
    <div class="buttons"><button id="compare">Compare the ticked models</button></div>
    <div id="model-detail"></div></section>`;
  await loadList();
  $("#compare", root).onclick = compare;
  if (modelId) await showModel(Number(modelId), $("#model-detail", root));
}

function verdict(m) {
  const label = { accepted: "✓ accepted", rejected: "✗ rejected" }[m.decision] ?? "";
  return [label, m.serving ? "serving" : ""].filter(Boolean).join(" · ");
}

// The closed loop as this model saw it (``key``: as it acts, or the generator alone): its own
// arm's trials (the selector: all of them).
function loop(m, key = "closed_loop") {
  const rates = m.metrics[key];
  if (!rates) return "";
  const who = m.arm ?? "overall";
  const count = (r) => (r.trials ? `${r.successes}/${r.trials}` : "–");
  return `${count(rates.on_grid[who])} / ${count(rates.off_grid[who])}`;
}

// The robot model it plans with, short: "calibration 3", "URDF" (the whole sentence on its page).
function robotModel(m) {
  if (!m.planned_with) return "";
  const calibration = m.planned_with.match(/calibration \d+/);
  return calibration ? calibration[0] : "URDF";
}

const mm = (v) => (typeof v === "number" ? `${v.toFixed(1)} mm` : "–");

// What a researcher reads first, per model: what it learnt from and how well it does, with units.
function cards(m) {
  const e = m.evaluation ?? {};
  const p = m.params ?? {};
  const x = m.metrics ?? {};
  const card = (title, rows) => html`<div class="card"><h4>${title}</h4><table>${raw(rows.map(([k, v]) => html`<tr><th>${k}</th><td>${v ?? "–"}</td></tr>`).join(""))}</table></div>`;
  if (!m.arm) {
    const pct = (v) => (typeof v === "number" ? `${(100 * v).toFixed(1)}%` : null);
    return card("Hand selector (RBF SVM)", [
      ["learns on", x.inputs === "pixel" ? "the camera's pixel and head angles (the thesis's features)" : "the mark's bench point through the camera model"],
      ["planned with", m.planned_with], ["10-fold accuracy", pct(x.cv_accuracy)], ["on head angles not trained on", pct(x.new_views_accuracy)],
      ["at placements not trained on", pct(x.new_placements_accuracy)], ["C", x.best_c], ["γ", x.best_gamma], ["closed loop (grid / between)", loop(m)],
    ]);
  }
  return [
    card("Trained on", [
      ["method", e.method ? `${e.method.summary} (${e.method.source})` : m.kind],
      ["inputs", p.input_mode], ["preset", p.preset], ["robot model", m.planned_with], ["rows", x.training_rows?.toLocaleString()],
      ["grasps synthesised", p.synthesise ? `every ${p.synthesise} mm` : "none"], ["local templates", p.local_templates ? "yes" : "no"],
      ["template", p.template], ["epochs", x.one_pass ? "one pass (fitted at once)" : x.epochs], ["training time", x.train_seconds ? `${Math.round(x.train_seconds)} s` : null],
      ["job", m.job_id ? html`#${m.job_id}` : null],
    ]),
    card("Held-out grasps (generator alone)", [["median", mm(e.end_effector_mm?.median)], ["p90", mm(e.end_effector_mm?.p90)], ["refined median", mm(e.refined?.end_effector_mm?.median)]]),
    card("Over the bench", [
      ["between taught: median / p90", `${mm(e.bench?.between_mm?.median)} / ${mm(e.bench?.between_mm?.p90)}`],
      ["on the grid: median / p90", `${mm(e.bench?.grid_mm?.median)} / ${mm(e.bench?.grid_mm?.p90)}`],
      ["refined, between: median / p90", `${mm(e.refined?.bench?.between_mm?.median)} / ${mm(e.refined?.bench?.between_mm?.p90)}`],
    ]),
    card("Robustness and smoothness", [
      ["error growth, perturbed starts", mm(e.robustness?.median_growth_mm)], ["jerk vs the template", e.jerk_ratio ? `×${e.jerk_ratio.toFixed(2)}` : null],
      ["limit violations", e.limit_violations ? `${e.limit_violations.trajectories} of ${e.limit_violations.of}` : null],
    ]),
    card(`Closed loop, ${m.arm} arm`, [["grid / between placements", loop(m) || "not run"]]),
  ].join("");
}

async function loadList() {
  try {
    const models = (await api("/api/models")).data;
    $("#models tbody").innerHTML = models.length ? models.map((m) => {
      const e = m.metrics.end_effector_mm ?? {};
      return html`<tr data-id="${m.id}"><td><input type="checkbox" class="pick" aria-label="compare model ${m.id}"></td><td>${m.id}</td><td>${m.kind}</td><td>${m.arm ?? "both"}</td><td>${m.params.input_mode ?? ""}</td><td>${robotModel(m)}</td><td>${m.metrics.training_rows?.toLocaleString() ?? ""}</td>
        <td>${e.median?.toFixed(1) ?? ""}</td><td>${e.p90?.toFixed(1) ?? ""}</td><td>${m.metrics.one_pass ? "one pass" : m.metrics.epochs ?? ""}</td>
        <td>${m.metrics.cv_accuracy ? `${(100 * m.metrics.cv_accuracy).toFixed(1)}%` : ""}</td><td>${loop(m)}</td>
        <td>${verdict(m)}</td><td><a href="#/models/${m.id}">report</a> · <a href="/api/models/${m.id}/download">download</a>${raw(m.arm ? html` · <a href="/api/models/${m.id}/trajectories.mcap" title="its trajectories for every target sighting, for Foxglove">MCAP</a>` : "")}</td></tr>`;
    }).join("") : `<tr><td colspan="14" class="empty">No models yet: launch the pipeline from the Pipeline page.</td></tr>`;
  } catch (error) {
    toast(error.message, "error");
  }
}

async function showModel(id, pane) {
  try {
    const m = await api(`/api/models/${id}`);
    const figures = (await facts()).figures.filter(({ name }) => m.figures.includes(`${name}.png`)).map(({ name, title }) => [name, title]);
    pane.innerHTML = html`<article class="report"><h2>Model ${m.id} <small>${m.kind} · ${m.arm ?? "hand selector"}</small>
      ${raw(m.arm ? `<button class="show3d" data-id="${m.id}">Show test set in 3D</button>` : "")}</h2>
      <div class="decide"><p>Decision: <strong class="verdict">${verdict(m) || "none yet"}</strong>${m.decision_note ? ` — ${m.decision_note}` : ""}</p>
        ${raw(m.metrics.held_back && !m.serving ? html`<p class="warning held-back">Not serving: ${m.metrics.held_back}.</p>` : "")}
        <input class="note" placeholder="note (why)" aria-label="decision note" value="${m.decision_note}">
        <button class="accept">Accept (predict uses it)</button> <button class="reject">Reject</button> <button class="withdraw">Withdraw verdict</button></div>
      <div class="learned"></div>
      <div class="teach-next"></div>
      <div class="cards">${raw(cards(m))}</div>
      ${raw(m.arm ? robotTrials(await trialsOf(m.id)) : "")}
      <details><summary>every stored metric</summary><table class="metrics">${raw(flatten(m.metrics).map(([k, v]) => html`<tr><th>${k}</th><td>${v}</td></tr>`).join(""))}</table></details>
      ${raw(figures.length ? figures.map(([name, title]) => html`<figure><figcaption>${title}</figcaption><img class="figure" src="/api/models/${m.id}/report/${name}.png" alt="${title}"></figure>`).join("") : `<p class="empty">No report yet: run an evaluate job (or the pipeline) for this model.</p>`)}</article>`;
    $$(".show3d", pane).forEach((b) => (b.onclick = () => showIn3d({ what: "model", id: Number(b.dataset.id), count: 20 }).catch((error) => toast(error.message, "error"))));
    const decide = (decision) => api(`/api/models/${m.id}`, { method: "PATCH", body: { decision, decision_note: $(".note", pane).value } })
      .then(() => Promise.all([loadList(), showModel(id, pane), drawServing()])).catch((error) => toast(error.message, "error"));
    $(".accept", pane).onclick = () => decide("accepted");
    $(".reject", pane).onclick = () => decide("rejected");
    $(".withdraw", pane).onclick = () => decide(null);
    const reviewer = await may("reviewer");
    for (const button of $$(".decide button", pane)) {
      button.disabled = !reviewer;
      if (!reviewer) button.title = "deciding on a model needs the reviewer role";
    }
    await showLearned(m, $(".learned", pane), reviewer);
    if (m.arm && m.report) await showTeachNext(m, $(".teach-next", pane));
  } catch (error) {
    pane.innerHTML = html`<p class="error">${error.message}</p>`;
  }
}

// What the model learned from, in a sentence, with what changed since one click away, and a
// retrain on exactly that data (same seed: the same model, to the bit).
async function showLearned(m, box, reviewer) {
  const data = await api(`/api/models/${m.id}/data`);
  const by = m.created_by ? ` · trained for ${m.created_by}` : "";
  const decided = m.decided_by ? ` · decided by ${m.decided_by}` : "";
  box.innerHTML = html`<p class="snapshot-sentence">${data.sentence}${by}${decided}</p>
    ${raw(data.diff && data.changed_since + data.diff.targets.added.length + data.diff.targets.removed.length + data.diff.targets.changed.length ? html`<details class="snapshot-diff"><summary>what changed since</summary>${raw(diffList(data.diff))}</details>` : "")}
    ${raw(data.snapshot_id && reviewer ? `<button class="retrain" title="a train job on snapshot ${data.snapshot_id}, with this model's settings and seed">Train again on this data</button>` : "")}`;
  $(".retrain", box)?.addEventListener("click", async () => {
    try {
      const job = await api("/api/jobs", { method: "POST", body: { kind: "train", params: { ...trainParams(m), snapshot: data.snapshot_id } } });
      toast(`job ${job.id} queued on snapshot ${data.snapshot_id}`);
      location.hash = `#/jobs/${job.id}`;
    } catch (error) {
      toast(error.message, "error");
    }
  });
}

// A model's stored params (its train job's, or its pipeline's train step's), for its arm alone.
const trainParams = (m) => ({ ...m.params, ...(m.arm ? { arm: m.arm } : {}) });

function diffList(diff) {
  const fields = (f) => Object.entries(f).map(([name, [then, now]]) => `${name}: ${JSON.stringify(then)} → ${JSON.stringify(now)}`).join("; ");
  const items = [
    ...diff.demos.added.map((id) => html`<li>demo <a href="#/demos/${id}">${id}</a> added</li>`),
    ...diff.demos.removed.map((id) => html`<li>demo ${id} deleted</li>`),
    ...diff.demos.changed.map((c) => html`<li>demo <a href="#/demos/${c.id}">${c.id}</a>: ${fields(c.fields)}</li>`),
    ...diff.targets.added.map((id) => html`<li>target ${id} added</li>`),
    ...diff.targets.removed.map((id) => html`<li>target ${id} deleted</li>`),
    ...diff.targets.changed.map((c) => html`<li>target ${c.id}: ${Object.keys(c.fields).join(", ")} changed</li>`),
    ...(diff.calibration.changed ? [html`<li>calibration ${diff.calibration.then ?? "none"} → ${diff.calibration.now ?? "none"}</li>`] : []),
  ];
  return `<ul class="history">${items.join("")}</ul>`;
}

// A sequential A/B (the "sequential" job kind): paired closed-loop trials in batches until an exact
// McNemar test separates the two models or the budget is spent; each look tests at α / looks.
function sequentialForm([a, b]) {
  return html`<form id="sequential" class="job"><h3>Run trials until separated</h3>
    <p class="hint">#${a.id} and #${b.id} meet the same simulated trials on the ${a.arm} side of the bench (the serving hand selector picks the arm), a batch at a time. After each batch an exact McNemar test looks at the trials only one of them grasped; it stops once p ≤ α / looks (α = 0.05, Bonferroni over the planned looks, so stopping early keeps the false-separation chance at α) or when the budget is spent.</p>
    <label>batch <input name="batch" type="number" min="1" max="1000" step="1" value="12" required></label>
    <label>budget <input name="budget" type="number" min="1" max="10000" step="1" value="120" required></label>
    <div class="buttons"><button class="primary">Start the A/B</button><span class="msg"></span></div></form>`;
}

async function startSequential(e, [a, b]) {
  e.preventDefault();
  const form = e.target;
  const params = { first: [a.id], second: [b.id], batch: Number(form.batch.value), budget: Number(form.budget.value) };
  try {
    const job = await api("/api/jobs", { method: "POST", body: { kind: "sequential", params } });
    toast(`job ${job.id} queued`);
    location.hash = `#/jobs/${job.id}`;
  } catch (error) {
    $(".msg", form).textContent = error.message;
  }
}

const trialsOf = async (id) => (await api(`/api/robot-runs?generator_id=${id}`)).data;

const median = (values) => {
  const sorted = [...values].sort((a, b) => a - b);
  const mid = Math.floor(sorted.length / 2);
  return sorted.length % 2 ? sorted[mid] : (sorted[mid - 1] + sorted[mid]) / 2;
};

// Trials on a real robot (the Robot page's runs): beside the simulated figures, never mixed in.
function trialSummary(runs) {
  if (!runs.length) return "none yet";
  const errors = runs.filter((r) => r.outcome === "completed" && r.error_mm != null).map((r) => r.error_mm);
  const done = runs.filter((r) => r.outcome === "completed").length;
  return `${done} of ${runs.length} completed${errors.length ? ` · hand to mark median ${median(errors).toFixed(1)} mm (n ${errors.length})` : ""}`;
}

function robotTrials(runs) {
  const hottest = (c) => (c?.temperatures ? `${Math.max(...Object.values(c.temperatures)).toFixed(0)} °C hottest motor, battery ${c.battery} %` : "–");
  const events = (r) => (r.events?.length ? r.events.map((e) => `${e.at_s.toFixed(1)} s ${e.event.split("/").pop()}`).join("; ") : "none");
  const rows = runs.map((r) => html`<tr><td>${r.id}</td><td>${new Date(r.created_at).toLocaleString()}</td><td>${r.robot}</td><td>${r.outcome}</td>
    <td class="mono">${r.error_mm == null ? r.detail || "–" : `${r.error_mm.toFixed(1)} mm`}</td><td>${hottest(r.condition)}</td><td>${events(r)}</td>
    <td>${raw(r.correction_demo_id ? html`<a href="#/demos/${r.correction_demo_id}">demo ${r.correction_demo_id}</a>` : "–")}</td></tr>`);
  return html`<section class="robot-trials"><h3>On the real robot</h3><p>${trialSummary(runs)}</p>
    ${raw(runs.length ? html`<table class="metrics"><tr><th>trial</th><th>when</th><th>robot</th><th>outcome</th><th>hand end to the mark seen after</th><th>robot as it began</th><th>events during it</th><th>corrected by hand</th></tr>${raw(rows.join(""))}</table>` : `<p class="hint">Run this model from the Robot page: each run is kept here.</p>`)}</section>`;
}

// "Teach here next": where this generator's bench map is worst, with buttons for the 3D view.
async function showTeachNext(m, box) {
  let next;
  try {
    next = await api(`/api/models/${m.id}/teach-next?count=3`);
  } catch (error) {
    box.innerHTML = html`<p class="empty">${error.message}</p>`;
    return;
  }
  const toMm = (v) => (1000 * v).toFixed(0);
  box.innerHTML = html`<h3>Teach here next</h3>
    <p class="hint">The placements where this generator misses most (before the final-posture refinement), each 3 cm from every grasp taught for the arm: a grasp taught there should help most.
      ${next.trained_on_grasps < next.taught_grasps ? `It learnt from ${next.trained_on_grasps} of the arm's ${next.taught_grasps} grasps (the others held out to measure it, or taught since), so its map is weak near those by design; a model for use would learn from all of them.` : `It learnt from all ${next.taught_grasps} of the arm's grasps.`}</p>
    <ol>${raw(next.data.map((s, i) => html`<li>x ${toMm(s.x)} mm, y ${toMm(s.y)} mm: ${s.error_mm.toFixed(1)} mm error, ${s.spread_mm.toFixed(1)} mm spread
      <button class="cube-here" data-i="${i}">Put the cube here in 3D</button></li>`).join(""))}</ol>
    <button class="map3d">Show the bench map in 3D</button>`;
  $(".map3d", box).onclick = () => api("/api/view/bench-map", { method: "POST", body: { arm: m.arm } })
    .then(() => (location.hash = "#/3d")).catch((error) => toast(error.message, "error"));
  $$(".cube-here", box).forEach((b) => (b.onclick = () => {
    const s = next.data[Number(b.dataset.i)];
    api("/api/view/cube", { method: "POST", body: { x: s.x, y: s.y } })
      .then(() => api("/api/view/bench-map", { method: "POST", body: { arm: m.arm } }))
      .then(() => (location.hash = "#/3d")).catch((error) => toast(error.message, "error"));
  }));
}

// Nested metrics as "a / b / c" rows; rates as percentages.
function flatten(value, prefix = "") {
  if (value === null || typeof value !== "object") {
    const shown = typeof value === "number" ? (prefix.endsWith("rate") ? `${(100 * value).toFixed(0)}%` : +value.toFixed(4)) : value;
    return [[prefix, shown ?? "–"]];
  }
  return Object.entries(value).flatMap(([k, v]) => flatten(v, prefix ? `${prefix} / ${k}` : k));
}

// What the report measured, one row per measure, for models compared side by side: how to read
// it (on hover, with its n), and which value is best: "low" (errors, violations), "one" (a ratio
// to the demos', 1 = as they are), "zero" (a change, either sign as bad).
const count = (summary) => summary?.count ?? "?";
const heldOut = (e) => `${e?.held_out_targets?.length ?? "?"} held-out grasps (fold ${e?.job?.fold ?? "?"})`;
const MEASURES = [
  ["held-out median mm", (e) => e?.end_effector_mm?.median, "low",
    (e) => `grasp-point distance between the generator's last posture and the taught one: ${count(e?.end_effector_mm)} trajectories from ${heldOut(e)}, each sighting from 20 starts`],
  ["held-out p90 mm", (e) => e?.end_effector_mm?.p90, "low", (e) => `90th percentile of the same ${count(e?.end_effector_mm)} trajectories`],
  ["between taught, median mm", (e) => e?.bench?.between_mm?.median, "low",
    (e) => `the generator alone at ${count(e?.bench?.between_mm)} placements between the taught ones: distance of its grasp point to the mark`],
  ["between taught, p90 mm", (e) => e?.bench?.between_mm?.p90, "low", (e) => `90th percentile of the same ${count(e?.bench?.between_mm)} placements`],
  ["refined, between median mm", (e) => e?.refined?.bench?.between_mm?.median, "low",
    (e) => `as above with the final posture refined onto the seen mark (${count(e?.refined?.bench?.between_mm)} placements)`],
  ["robustness growth mm", (e) => e?.robustness?.median_growth_mm, "zero",
    (e) => `median error from starts perturbed ±0.15 rad (${count(e?.robustness?.perturbed_mm)} trajectories) minus from the template's own start (${count(e?.robustness?.unperturbed_mm)}); nearest 0 is best`],
  ["jerk ratio", (e) => e?.jerk_ratio, "one", () => "median mean squared jerk of the generated trajectories over the template's: 1 is as smooth as the demos"],
  ["limit violations", (e) => e?.limit_violations?.trajectories, "low",
    (e) => `trajectories that leave a joint limit anywhere, of ${e?.limit_violations?.of ?? "?"} generated (worst by ${e?.limit_violations?.max_rad?.toFixed?.(3) ?? "?"} rad)`],
];
const JERKY = 3; // a jerk ratio past this is flagged: visibly shakier than the demos

// How far a value is from the best possible, for a measure's kind of best.
const distance = { low: (v) => v, zero: (v) => Math.abs(v), one: (v) => Math.abs(Math.log(v)) };

function shownValue(name, value, e) {
  if (typeof value !== "number") return "–";
  if (name === "limit violations") return `${value} of ${e?.limit_violations?.of ?? "?"}`;
  if (name === "jerk ratio" && value > JERKY) return `⚠ ×${value.toFixed(2)}`;
  return String(+value.toFixed(2));
}

// Intervals and significance groups from GET /api/models/compare (scipy on the server).
const interval = (ci, scale = 1, unit = "") => (ci?.[0] == null ? "" : ` [${(scale * ci[0]).toFixed(scale === 1 ? 1 : 0)}–${(scale * ci[1]).toFixed(scale === 1 ? 1 : 0)}${unit}]`);
function statisticsRows(models, stats) {
  const of = (m) => stats.models.find((s) => s.id === m.id);
  const group = (block, m) => (block?.groups?.[String(m.id)] ? ` ${block.groups[String(m.id)]}` : "");
  const rate = (r) => (r?.trials ? `${r.successes}/${r.trials}${interval(r.ci, 100, "%")}` : "–");
  return [
    ["between taught, median [95 % CI] · group", models.map((m) => {
      const b = of(m)?.between_mm;
      return { v: b?.median == null ? "–" : `${b.median.toFixed(1)}${interval(b.ci)}${group(stats.between_mm, m)}`, title: `bootstrap interval over ${b?.cases ?? "?"} placements; groups by ${stats.between_mm.test}, Holm-adjusted` };
    })],
    ["closed loop grid · off [Wilson 95 %] · group", models.map((m) => {
      const loop = of(m)?.closed_loop;
      return { v: loop ? `${rate(loop.on_grid)} · ${rate(loop.off_grid)}${group(stats.closed_loop, m)}` : "–", title: stats.closed_loop ? `groups by ${stats.closed_loop.test}, Holm-adjusted` : "not run" };
    })],
  ];
}
function differences(stats) {
  const lines = [["between taught", stats.between_mm], ["closed loop", stats.closed_loop]].flatMap(([what, block]) =>
    (block?.pairs ?? []).map((p) => `${what}: #${p.a} vs #${p.b}: ${p.better ? `#${p.better} better` : "not separated"} (p = ${p.p_holm.toPrecision(2)} Holm-adjusted, ${p.pairs} ${block === stats.between_mm ? "placements" : "trials"})`));
  return html`<h3>Which differences are significant (α = 0.05)</h3><ul class="differences">${raw(lines.map((l) => html`<li>${l}</li>`).join(""))}</ul>`;
}

// Whether the compared models learned from the same data (their snapshots' fingerprints).
function sameData(data) {
  if (data.some((d) => !d.data_sha256)) return "Data: not known for every model (trained before snapshots were kept).";
  if (new Set(data.map((d) => d.data_sha256)).size === 1) return "Same data: every one learned from the same demos, labels, targets and calibration.";
  return "Different data: these models learned from different demos or labels (see each model's snapshot and what changed).";
}

async function compare() {
  const ids = $$("#models .pick").filter((c) => c.checked).map((c) => Number(c.closest("tr").dataset.id));
  if (ids.length < 2) return toast("tick two or more models to compare", "error");
  const pane = $("#model-detail");
  try {
    const models = await Promise.all(ids.map((id) => api(`/api/models/${id}`)));
    const trials = await Promise.all(models.map((m) => (m.arm ? trialsOf(m.id) : [])));
    const arms = [...new Set(models.map((m) => m.arm ?? "hand selector"))];
    if (arms.length > 1) {
      // A left-arm error and a right-arm error measure different grasps: never ranked together.
      const which = arms.map((a) => `${a}: ${models.filter((m) => (m.arm ?? "hand selector") === a).map((m) => `#${m.id}`).join(", ")}`);
      return toast(`compare models of one arm at a time (${which.join("; ")})`, "error");
    }
    const stats = models.every((m) => m.arm && m.evaluation) ? await api(`/api/models/compare?${ids.map((id) => `ids=${id}`).join("&")}`) : null;
    const data = await Promise.all(models.map((m) => api(`/api/models/${m.id}/data`)));
    const cell = (v) => (typeof v === "number" ? +v.toFixed(2) : v ?? "–");
    const plain = (values) => values.map((v) => ({ v }));
    const rows = [
      ["arm", plain(models.map((m) => m.arm ?? "hand selector"))],
      ["method", plain(models.map((m) => (m.evaluation?.method ? `${m.evaluation.method.summary} (${m.evaluation.method.source})` : m.kind)))],
      ["final posture from", plain(models.map((m) => m.evaluation?.method?.goal_from ?? "the model itself"))],
      ["held out", plain(models.map((m) => (m.evaluation ? heldOut(m.evaluation) : "–")))],
      ["preset · training rows", plain(models.map((m) => `${m.params?.preset ?? "–"} · ${cell(m.metrics.training_rows)}`))],
      ["robot model", models.map((m) => ({ v: robotModel(m) || "–", title: m.planned_with ?? "not recorded" }))],
      ["learned from", data.map((d) => ({ v: d.snapshot_id ? `snapshot ${d.snapshot_id}` : "not kept", title: d.sentence }))],
      ...MEASURES.map(([name, pick, best, define]) => {
        const values = models.map((m) => pick(m.evaluation));
        const scored = values.map((v) => (typeof v === "number" && (best !== "one" || v > 0) ? distance[best](v) : null));
        const known = scored.filter((d) => d !== null);
        const top = known.length > 1 && new Set(known).size > 1 ? Math.min(...known) : null; // a tie has no best
        return [name, models.map((m, i) => ({ v: shownValue(name, values[i], m.evaluation), best: top !== null && scored[i] === top, title: m.evaluation ? define(m.evaluation) : "not evaluated" }))];
      }),
      ...(stats ? statisticsRows(models, stats) : []),
      ["closed loop (grid / off)", models.map((m) => ({ v: loop(m, "closed_loop") || "–", title: "grasps in simulation as the model acts (the hand selector picks the arm): successes / trials on the taught grid and at random placements" }))],
      ["closed loop, generator alone", models.map((m) => ({ v: loop(m, "closed_loop_alone") || (m.arm && m.metrics.closed_loop ? "same (no refinement)" : "–"), title: "the same without refining the final posture onto the seen mark: what the generator itself achieves" }))],
      ["on the real robot", models.map((m, i) => ({ v: m.arm ? trialSummary(trials[i]) : "–", title: "runs from the Robot page: completed of all, and how far the hand ended from the mark the camera saw after" }))],
      ["training s", plain(models.map((m) => cell(m.metrics.train_seconds)))],
      ["decision", plain(models.map((m) => verdict(m) || "–"))],
    ];
    pane.innerHTML = html`<article class="report"><h2>Comparison (${arms[0]})</h2>
      <p class="hint">Hover a figure for what it measures and over how many cases; the best of a row is in bold. Brackets: 95 % intervals; letters: significance groups (models sharing a letter are not separated by the data).</p>
      <p class="same-data">${sameData(data)}</p>
      <table class="metrics compare-table"><thead><tr><th></th>${raw(models.map((m) => html`<th>#${m.id} ${m.kind}</th>`).join(""))}</tr></thead>
      <tbody>${raw(rows.map(([name, cells]) => html`<tr><th>${name}</th>${raw(cells.map((c) => {
        const inner = c.best ? html`<strong>${c.v}</strong>` : html`${c.v}`;
        return c.title ? html`<td title="${c.title}">${raw(inner)}</td>` : html`<td>${raw(inner)}</td>`;
      }).join(""))}</tr>`).join(""))}</tbody></table>
      ${raw(stats ? differences(stats) : "")}
      ${raw(models.length === 2 && models.every((m) => m.arm) ? sequentialForm(models) : "")}
      <div class="compare">${raw(models.filter((m) => m.figures.includes("bench_error_map.png")).map((m) => html`<figure><figcaption>#${m.id} ${m.kind}: bench map</figcaption><img class="figure" src="/api/models/${m.id}/report/bench_error_map.png" alt="bench map of model ${m.id}"></figure>`).join(""))}</div></article>`;
    $("#sequential")?.addEventListener("submit", (e) => startSequential(e, models));
  } catch (error) {
    pane.innerHTML = html`<p class="error">${error.message}</p>`;
  }
}
