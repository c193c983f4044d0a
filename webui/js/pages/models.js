// Models: metrics table, the evaluation report's figures, side-by-side comparison, download, 3D.
import { $, $$, api, drawServing, html, raw, showIn3d, toast } from "../api.js";

const FIGURES = [
  ["error_histograms", "End-effector error on held-out grasps"],
  ["augmented_vs_original", "Augmented vs original data"],
  ["robustness", "Robustness to perturbed starts"],
  ["one_to_many_vs_many_to_many", "One-to-many vs many-to-many (per step)"],
  ["generated_trajectories", "Generated trajectories from perturbed starts"],
  ["svm_cv_grid", "SVM cross-validation grid"],
  ["svm_regions", "SVM decision regions: the thesis's [Cx, Hp] view, and on the bench plane"],
  ["closed_loop", "Closed loop in simulation"],
  ["bench_error_map", "Where on the bench the model is good (★ teach here next)"],
];

export async function render(root, modelId) {
  root.innerHTML = html`<section class="wide"><h2>Models</h2>
    <table id="models"><thead><tr><th>compare</th><th>#</th><th>kind</th><th>arm</th><th>inputs</th><th>rows</th><th>median mm</th><th>p90 mm</th><th>epochs</th><th>SVM CV</th><th>closed loop (grid / off)</th><th>decision</th><th></th></tr></thead><tbody></tbody></table>
    <div class="buttons"><button id="compare">Compare the ticked models</button></div>
    <div id="model-detail"></div></section>`;
  await loadList();
  $("#compare").onclick = compare;
  if (modelId) await showModel(Number(modelId), $("#model-detail"));
}

function verdict(m) {
  const label = { accepted: "✓ accepted", rejected: "✗ rejected" }[m.decision] ?? "";
  return [label, m.serving ? "serving" : ""].filter(Boolean).join(" · ");
}

// The closed loop as this model saw it: its own arm's trials (the selector: all of them).
function loop(m) {
  const rates = m.metrics.closed_loop;
  if (!rates) return "";
  const who = m.arm ?? "overall";
  const count = (r) => (r.trials ? `${r.successes}/${r.trials}` : "–");
  return `${count(rates.on_grid[who])} / ${count(rates.off_grid[who])}`;
}

const mm = (v) => (typeof v === "number" ? `${v.toFixed(1)} mm` : "–");

// What a researcher reads first, per model: what it learnt from and how well it does, with units.
function cards(m) {
  const e = m.evaluation ?? {};
  const p = m.params ?? {};
  const x = m.metrics ?? {};
  const card = (title, rows) => html`<div class="card"><h4>${title}</h4><table>${raw(rows.map(([k, v]) => html`<tr><th>${k}</th><td>${v ?? "–"}</td></tr>`).join(""))}</table></div>`;
  if (!m.arm) {
    return card("Hand selector (RBF SVM)", [["10-fold accuracy", x.cv_accuracy ? `${(100 * x.cv_accuracy).toFixed(1)}%` : null], ["C", x.best_c], ["γ", x.best_gamma], ["closed loop (grid / between)", loop(m)]]);
  }
  return [
    card("Trained on", [
      ["method", e.method ? `${e.method.summary} (${e.method.source})` : m.kind],
      ["inputs", p.input_mode], ["preset", p.preset], ["rows", x.training_rows?.toLocaleString()],
      ["grasps synthesised", p.synthesise ? `every ${p.synthesise} mm` : "none"], ["local templates", p.local_templates ? "yes" : "no"],
      ["template", p.template], ["epochs", x.epochs], ["training time", x.train_seconds ? `${Math.round(x.train_seconds)} s` : null],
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
      return html`<tr data-id="${m.id}"><td><input type="checkbox" class="pick" aria-label="compare model ${m.id}"></td><td>${m.id}</td><td>${m.kind}</td><td>${m.arm ?? "both"}</td><td>${m.params.input_mode ?? ""}</td><td>${m.metrics.training_rows?.toLocaleString() ?? ""}</td>
        <td>${e.median?.toFixed(1) ?? ""}</td><td>${e.p90?.toFixed(1) ?? ""}</td><td>${m.metrics.epochs ?? ""}</td>
        <td>${m.metrics.cv_accuracy ? `${(100 * m.metrics.cv_accuracy).toFixed(1)}%` : ""}</td><td>${loop(m)}</td>
        <td>${verdict(m)}</td><td><a href="#/models/${m.id}">report</a> · <a href="/api/models/${m.id}/download">download</a>${raw(m.arm ? html` · <a href="/api/models/${m.id}/trajectories.mcap" title="its trajectories for every target sighting, for Foxglove">MCAP</a>` : "")}</td></tr>`;
    }).join("") : `<tr><td colspan="13" class="empty">No models yet: launch the pipeline from the Pipeline page.</td></tr>`;
  } catch (error) {
    toast(error.message, "error");
  }
}

async function showModel(id, pane) {
  try {
    const m = await api(`/api/models/${id}`);
    const figures = FIGURES.filter(([name]) => m.figures.includes(`${name}.png`));
    pane.innerHTML = html`<article class="report"><h2>Model ${m.id} <small>${m.kind} · ${m.arm ?? "hand selector"}</small>
      ${raw(m.arm ? `<button class="show3d" data-id="${m.id}">Show test set in 3D</button>` : "")}</h2>
      <div class="decide"><p>Decision: <strong class="verdict">${verdict(m) || "none yet"}</strong>${m.decision_note ? ` — ${m.decision_note}` : ""}</p>
        <input class="note" placeholder="note (why)" aria-label="decision note" value="${m.decision_note}">
        <button class="accept">Accept (predict uses it)</button> <button class="reject">Reject</button> <button class="withdraw">Withdraw verdict</button></div>
      <div class="teach-next"></div>
      <div class="cards">${raw(cards(m))}</div>
      <details><summary>every stored metric</summary><table class="metrics">${raw(flatten(m.metrics).map(([k, v]) => html`<tr><th>${k}</th><td>${v}</td></tr>`).join(""))}</table></details>
      ${raw(figures.length ? figures.map(([name, title]) => html`<figure><figcaption>${title}</figcaption><img class="figure" src="/api/models/${m.id}/report/${name}.png" alt="${title}"></figure>`).join("") : `<p class="empty">No report yet: run an evaluate job (or the pipeline) for this model.</p>`)}</article>`;
    $$(".show3d", pane).forEach((b) => (b.onclick = () => showIn3d({ what: "model", id: Number(b.dataset.id), count: 20 }).catch((error) => toast(error.message, "error"))));
    const decide = (decision) => api(`/api/models/${m.id}`, { method: "PATCH", body: { decision, decision_note: $(".note", pane).value } })
      .then(() => Promise.all([loadList(), showModel(id, pane), drawServing()])).catch((error) => toast(error.message, "error"));
    $(".accept", pane).onclick = () => decide("accepted");
    $(".reject", pane).onclick = () => decide("rejected");
    $(".withdraw", pane).onclick = () => decide(null);
    if (m.arm && m.report) await showTeachNext(m, $(".teach-next", pane));
  } catch (error) {
    pane.innerHTML = html`<p class="error">${error.message}</p>`;
  }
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
    <p class="hint">The placements where this generator misses most (before the final-posture refinement), each 3 cm from taught ones: a grasp taught there should help most.</p>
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

// What the report measured, one row per measure, for models compared side by side.
const MEASURES = [
  ["held-out median mm", (e) => e?.end_effector_mm?.median],
  ["held-out p90 mm", (e) => e?.end_effector_mm?.p90],
  ["between taught, median mm", (e) => e?.bench?.between_mm?.median],
  ["between taught, p90 mm", (e) => e?.bench?.between_mm?.p90],
  ["refined, between median mm", (e) => e?.refined?.bench?.between_mm?.median],
  ["robustness growth mm", (e) => e?.robustness?.median_growth_mm],
  ["jerk ratio", (e) => e?.jerk_ratio],
  ["limit violations", (e) => e?.limit_violations?.trajectories],
];

async function compare() {
  const ids = $$("#models .pick").filter((c) => c.checked).map((c) => Number(c.closest("tr").dataset.id));
  if (ids.length < 2) return toast("tick two or more models to compare", "error");
  const pane = $("#model-detail");
  try {
    const models = await Promise.all(ids.map((id) => api(`/api/models/${id}`)));
    const cell = (v) => (typeof v === "number" ? +v.toFixed(2) : v ?? "–");
    const rows = [
      ["arm", ...models.map((m) => m.arm ?? "hand selector")],
      ["method", ...models.map((m) => m.evaluation?.method ? `${m.evaluation.method.summary} (${m.evaluation.method.source})` : m.kind)],
      ["final posture from", ...models.map((m) => m.evaluation?.method?.goal_from ?? "the model itself")],
      ...MEASURES.map(([name, pick]) => [name, ...models.map((m) => cell(pick(m.evaluation)))]),
      ["closed loop (grid / off)", ...models.map((m) => loop(m) || "–")],
      ["training s", ...models.map((m) => cell(m.metrics.train_seconds))],
      ["decision", ...models.map((m) => verdict(m) || "–")],
    ];
    pane.innerHTML = html`<article class="report"><h2>Comparison</h2>
      <table class="metrics compare-table"><thead><tr><th></th>${raw(models.map((m) => html`<th>#${m.id} ${m.kind}</th>`).join(""))}</tr></thead>
      <tbody>${raw(rows.map(([name, ...values]) => {
        // The best of a measure (lowest: errors, growth, jerk, violations) in bold; a difference is what a comparison is for.
        const numbers = values.filter((v) => typeof v === "number");
        const lowerIsBetter = name.includes("mm") || name === "limit violations";
        const best = lowerIsBetter && numbers.length > 1 ? Math.min(...numbers) : null;
        return html`<tr><th>${name}</th>${raw(values.map((v) => (v === best ? html`<td><strong>${v}</strong></td>` : html`<td>${v}</td>`)).join(""))}</tr>`;
      }).join(""))}</tbody></table>
      <div class="compare">${raw(models.filter((m) => m.figures.includes("bench_error_map.png")).map((m) => html`<figure><figcaption>#${m.id} ${m.kind}: bench map</figcaption><img class="figure" src="/api/models/${m.id}/report/bench_error_map.png" alt="bench map of model ${m.id}"></figure>`).join(""))}</div></article>`;
  } catch (error) {
    pane.innerHTML = html`<p class="error">${error.message}</p>`;
  }
}
