// The Robot page: connect to a Pepper, watch it live, record demos and capture targets in one tap,
// and try the served model on it (the 3D view's twin plays a plan first; nothing moves unconfirmed).
import { $, api, every, html, toast } from "../api.js";
import { linePlot } from "../plot.js";

const STATE_MS = 100; // the page's view of the link; the 3D view's twin follows at the link's own 25 Hz
const SIGHT_MS = 400; // the mouth camera, a few pictures a second
const PLOT_S = 10; // the live joint plot's window
const COUNTDOWN_S = 3; // between "make compliant" and the arm going limp: time to take hold of it
const URL_KEY = "teachbench.robot-url";
const USER_KEY = "teachbench.robot-user"; // the password is never stored

let status = null; // the latest GET /api/link
let history = []; // [{t, joints}] for the live plot
let plan = null;

export async function render(root, id, query, signal) {
  root.innerHTML = html`<section class="wide"><h2>Robot</h2>
    <form id="connect-form" class="toolbar">
      <label>Address <input id="robot-url" size="28" required value="${localStorage.getItem(URL_KEY) ?? "tcp://127.0.0.1:9559"}" aria-label="the robot's NAOqi address" title="NAOqi 2.5: tcp://IP:9559; NAOqi 2.9: tcps://IP:9503"></label>
      <span id="login" hidden><label>User <input id="robot-user" size="8" autocomplete="username" value="${localStorage.getItem(USER_KEY) ?? "nao"}"></label>
        <label>Password <input id="robot-password" type="password" size="12" autocomplete="current-password"></label>
        <label title="NAOqi 2.9 robots ship a self-signed certificate: accept it only on a network you trust"><input id="robot-insecure" type="checkbox"> accept its self-signed certificate</label></span>
      <button id="connect" class="primary">Connect</button> <button id="disconnect" type="button">Disconnect</button>
      <span id="link-msg" class="msg" role="status"></span></form>
    <table class="metrics" id="robot-facts"></table></section>
    <section class="wide"><h3>Live</h3><div class="compare">
      <div><div id="joint-plot"></div><p class="hint" id="plot-caption"></p></div>
      <figure class="live-camera"><div class="live-frame"><img id="sight" alt="the mouth camera now" hidden><p id="sight-none" class="hint">The mouth camera's picture shows here once a robot is connected.</p><div id="sight-mark" class="mark" hidden></div></div><figcaption id="sight-text" class="mono"></figcaption></figure>
    </div></section>
    <section class="wide"><h3>Teach</h3>
      <form id="teaching-form" class="toolbar">
        <label>Arm <select id="teach-arm"><option>left</option><option>right</option></select></label>
        <label>Task <input id="teach-task" size="16" value="grasp-cube"></label>
        <label>Tags <input id="teach-tags" size="22" placeholder="e.g. session-3, ada"></label>
        <button id="set-teaching">Use for the next demos</button></form>
      <div class="buttons"><button id="compliant" type="button">Make compliant</button> <button id="stiff" type="button">Make stiff</button>
        <button id="record" type="button" class="primary big">Record</button>
        <label title="rehearse a demo: the arm is sampled as you guide it, and nothing is stored"><input id="practice" type="checkbox"> Practice</label>
        <span id="record-msg" class="msg" role="status"></span></div>
      <p id="practice-note" class="practice-note" hidden>Practice: what you record now is not stored. Untick Practice to teach for real.</p>
      <p id="operator" class="hint"></p>
      <p id="last-demo"></p>
      <div id="unfinished" hidden><h4>Unfinished recordings</h4>
        <p class="hint">Samples the server keeps from recordings not finished into a demo: a link or bridge that ended first (or a command-line bridge recording now). Finish one into a demo, or discard it.</p>
        <ul id="unfinished-list"></ul><span id="unfinished-msg" class="msg" role="status"></span></div></section>
    <section class="wide"><h3>Capture a target</h3>
      <p class="hint">Put the hand on the cube with the mark in the picture, then capture. Turn the head and add views of the same mark.</p>
      <div class="buttons"><button id="capture" type="button">Capture target</button> <button id="add-view" type="button" disabled>Add a view from this head angle</button>
        <span id="capture-msg" class="msg" role="status"></span></div></section>
    <section class="wide"><h3>Try the model</h3>
      <div class="buttons"><button id="predict" type="button">Predict from the live picture</button>
        <button id="run" type="button" disabled title="predict a plan first">Run on robot…</button> <button id="predict-again" type="button" hidden>Predict again</button> <button id="stop" type="button" class="stop">STOP</button>
        <button id="correct" type="button" hidden>Correct it by hand…</button></div>
      <p id="plan-msg" class="msg" role="status"></p></section>`;
  history = [];
  plan = null;
  shownDemo = shownRun = unfinishedFor = null; // drawn again on coming back to the page
  $("#connect-form").onsubmit = (e) => { e.preventDefault(); connect(); };
  $("#robot-url").oninput = showLogin;
  showLogin();
  $("#disconnect").onclick = () => act("#link-msg", () => api("/api/link", { method: "DELETE" }), "disconnected");
  $("#teaching-form").onsubmit = (e) => { e.preventDefault(); setTeaching(); };
  $("#compliant").onclick = () => makeCompliant();
  $("#stiff").onclick = () => act("#record-msg", () => api("/api/link/compliance", { method: "POST", body: { arm: arm(), compliant: false } }), "stiff");
  $("#record").onclick = () => toggleRecording();
  $("#practice").onchange = (e) => ($("#practice-note").hidden = !e.target.checked);
  $("#capture").onclick = () => capture(false);
  $("#add-view").onclick = () => addView();
  $("#predict").onclick = () => predict();
  $("#predict-again").onclick = () => predict();
  $("#run").onclick = () => run();
  $("#stop").onclick = () => stopMotion();
  await refresh();
  if (status?.teaching) {
    $("#teach-arm").value = status.teaching.arm;
    $("#teach-task").value = status.teaching.task;
    $("#teach-tags").value = status.teaching.tags.join(", ");
  }
  poll(refresh, STATE_MS, signal);
  poll(sight, SIGHT_MS, signal);
}

// One request in flight at a time: a slow answer is not queued behind by the next tick.
function poll(fn, ms, signal) {
  let busy = false;
  every(ms, async () => {
    if (busy) return;
    busy = true;
    try { await fn(); } finally { busy = false; }
  }, signal);
}

const arm = () => $("#teach-arm").value;

function say(where, text, kind = "") {
  const box = $(where);
  box.textContent = text;
  box.className = `msg ${kind}`;
}

async function act(where, request, done) {
  try {
    const answer = await request();
    say(where, typeof done === "function" ? done(answer) : done, "ok");
    await refresh();
    return answer;
  } catch (error) {
    say(where, error.message, "error");
    return null;
  }
}

// NAOqi 2.9 (tcps://) asks for a login and has a certificate to accept; 2.5 (tcp://) has neither.
function showLogin() {
  $("#login").hidden = !$("#robot-url").value.trim().startsWith("tcps://");
}

async function connect() {
  const url = $("#robot-url").value.trim();
  localStorage.setItem(URL_KEY, url);
  const body = { url };
  if (url.startsWith("tcps://")) {
    body.user = $("#robot-user").value.trim();
    body.password = $("#robot-password").value;
    body.insecure = $("#robot-insecure").checked;
    localStorage.setItem(USER_KEY, body.user);
  }
  say("#link-msg", `connecting to ${url}…`);
  await act("#link-msg", () => api("/api/link", { method: "POST", body }), (s) => `connected to ${s.facts.name}, NAOqi ${s.facts.naoqi}`);
  $("#robot-password").value = "";
}

async function setTeaching() {
  const tags = $("#teach-tags").value.split(",").map((t) => t.trim()).filter(Boolean);
  const body = { arm: arm(), task: $("#teach-task").value.trim(), tags };
  await act("#record-msg", () => api("/api/link/teaching", { method: "PUT", body }), (t) => `next demos: ${t.arm} arm, task ${t.task}${t.tags.length ? `, tags ${t.tags.join(", ")}` : ""}`);
}

// True once the arm is compliant: after the user confirms they hold it and a countdown.
async function makeCompliant(which = arm(), button = $("#compliant"), then = "guide it, then Record") {
  if (!confirm(`Hold the ${which} arm now: ${COUNTDOWN_S} s after OK it goes limp and only your hand holds it.`)) return false;
  button.disabled = true;
  for (let left = COUNTDOWN_S; left > 0; left--) {
    say("#record-msg", `the ${which} arm goes limp in ${left} s: hold it`);
    await new Promise((resolve) => setTimeout(resolve, 1000));
  }
  button.disabled = false;
  return Boolean(await act("#record-msg", () => api("/api/link/compliance", { method: "POST", body: { arm: which, compliant: true } }), `the ${which} arm is compliant: ${then}`));
}

// After a run: the teacher holds the arm where the run left it and moves the hand onto the mark;
// the motion is stored as a demo tagged correction, linked to the trial (its end a new target).
async function correctRun(run) {
  const button = $("#correct");
  if (!(await makeCompliant(run.arm, button, "move the hand onto the mark"))) return;
  const started = await act("#record-msg", () => api("/api/link/recording", { method: "POST", body: { arm: run.arm, correcting: run.id } }), `recording the correction of trial ${run.id}: move the hand onto the mark, then Stop`);
  if (started) button.hidden = true;
}

async function toggleRecording() {
  if (status?.recording) {
    const recorded = await act("#record-msg", () => api("/api/link/recording/stop", { method: "POST" }), (r) => (r.practice ? `practice: ${r.samples} samples over ${r.seconds.toFixed(2)} s, nothing stored` : `demo ${r.demo_id} stored`));
    if (recorded) drawLastDemo(recorded);
    // A poll that ran while the stop finished the recording may have listed it as unfinished.
    await drawUnfinished().catch((error) => say("#unfinished-msg", error.message, "error"));
    return;
  }
  const practice = $("#practice").checked;
  await act("#record-msg", () => api("/api/link/recording", { method: "POST", body: { arm: arm(), practice } }), practice ? "practising (nothing is stored): guide the arm, then Stop" : "recording: guide the arm, then Stop");
}

let shownDemo = null;

function drawLastDemo(demo) {
  shownDemo = demo;
  const box = $("#last-demo");
  if (demo?.practice) {
    box.textContent = `practice: ${demo.samples} samples, ${demo.seconds.toFixed(2)} s at ${demo.achieved_hz.toFixed(2)} Hz; nothing was stored`;
    return;
  }
  if (!demo?.demo_id) {
    box.textContent = demo?.error ?? "";
    return;
  }
  box.innerHTML = html`<a href="#/demos/${demo.demo_id}">demo ${demo.demo_id}</a>: ${demo.samples} samples, ${demo.seconds.toFixed(2)} s at ${demo.achieved_hz.toFixed(2)} Hz, ${demo.gaps} gaps${demo.interrupted ? ` · ${demo.interrupted}` : ""}${demo.truncated ? ` · ${demo.truncated}` : ""} <button id="discard" type="button" class="danger">Discard it</button>`;
  $("#discard").onclick = async () => {
    const done = await act("#record-msg", () => api("/api/link/last-demo", { method: "DELETE" }), (d) => `demo ${d.deleted} discarded`);
    if (done) box.textContent = "";
  };
}

let unfinishedFor = null; // the link state the unfinished list was drawn for

// The open recordings but the one the link is recording now: drawn when a recording or the link
// starts or ends, not every poll.
async function drawUnfinished() {
  const recording = status?.recording?.recording_id ?? null;
  const open = (await api("/api/recordings?status=open")).filter((r) => r.id !== recording);
  $("#unfinished").hidden = open.length === 0;
  $("#unfinished-list").innerHTML = open
    .map((r) => html`<li>recording ${r.id}: ${r.arm} arm, ${r.samples} samples (${(r.samples / r.rate_hz).toFixed(1)} s, ${r.source})
      <button type="button" data-finish="${r.id}">Finish into a demo</button> <button type="button" class="danger" data-discard="${r.id}">Discard</button></li>`)
    .join("");
  for (const button of document.querySelectorAll("#unfinished-list [data-finish]")) {
    const id = button.dataset.finish;
    button.onclick = () => {
      if (!confirm(`Finish recording ${id} into a demo? A bridge still recording it would have its later samples refused.`)) return;
      settleUnfinished(`/api/recordings/${id}/finish`, (demo) => html`recording ${id} is <a href="#/demos/${demo.id}">demo ${demo.id}</a>`);
    };
  }
  for (const button of document.querySelectorAll("#unfinished-list [data-discard]")) {
    const id = button.dataset.discard;
    button.onclick = () => {
      if (confirm(`Discard recording ${id} and its samples?`)) settleUnfinished(`/api/recordings/${id}/discard`, () => html`recording ${id} discarded`);
    };
  }
}

async function settleUnfinished(path, done) {
  try {
    const answer = await api(path, { method: "POST" });
    $("#unfinished-msg").innerHTML = done(answer);
    $("#unfinished-msg").className = "msg ok";
  } catch (error) {
    say("#unfinished-msg", error.message, "error");
  }
  await drawUnfinished();
}

let lastTarget = null;

async function capture(allowDuplicate) {
  try {
    const made = await api("/api/link/targets", { method: "POST", body: { arm: arm(), allow_duplicate: allowDuplicate } });
    lastTarget = made.target;
    $("#add-view").disabled = false;
    say("#capture-msg", `target ${made.target} captured (mark at ${made.observation.cx.toFixed(3)}, ${made.observation.cy.toFixed(3)})`, "ok");
  } catch (error) {
    if (error.code === "duplicate_target" && confirm(`${error.message}\n\nMake a second target here anyway?`)) return capture(true);
    say("#capture-msg", error.message, "error");
  }
}

async function addView() {
  await act("#capture-msg", () => api(`/api/link/targets/${lastTarget}/views`, { method: "POST" }), (o) => `view ${o.id} added to target ${lastTarget}${o.warning ? ` · ${o.warning}` : ""}`);
}

async function predict() {
  $("#predict-again").hidden = true;
  plan = await act("#plan-msg", () => api("/api/link/predict", { method: "POST" }), (p) => {
    const verdict = p.safety.accepted ? "the safety filter accepts it" : `the safety filter refuses it: ${p.safety.reasons.join("; ")}`;
    const covered = p.coverage_note ? ` Note: ${p.coverage_note}.` : "";
    const fed = p.execution_correction;
    const corrected = fed ? ` Corrected for how this arm settles, from ${fed.runs} runs: ${fed.joints.map((j, i) => `${j} ${fed.correction_mrad[i] > 0 ? "+" : ""}${fed.correction_mrad[i].toFixed(1)} ± ${fed.std_mrad[i].toFixed(1)}`).join(", ")} mrad.` : "";
    return `plan ${p.id} by ${p.generator_name} (planned with ${p.planned_with}), the arm chosen by ${p.selector_name}: ${p.arm} arm, ${p.duration_s.toFixed(1)} s; ${verdict}.${covered}${corrected} The 3D view's twin is playing it.`;
  });
  showRunnable();
}

function showRunnable() {
  const button = $("#run");
  button.disabled = !plan?.safety.accepted || !status?.connected;
  button.title = !status?.connected ? "connect to a robot first" : !plan ? "predict a plan first" : plan.safety.accepted ? "" : "the safety filter refused this plan";
}

async function run() {
  if (!plan) return;
  if (!confirm(`Run plan ${plan.id} (${plan.generator_name}) on the robot? Its ${plan.arm} arm moves for ${plan.duration_s.toFixed(1)} s. Keep clear; STOP is on every page.`)) return;
  try {
    await api("/api/link/run", { method: "POST", body: { plan_id: plan.id, confirm: true } });
    say("#plan-msg", `plan ${plan.id} running on the robot`, "ok");
    plan = null;
    $("#robot-stop").hidden = false;
  } catch (error) {
    say("#plan-msg", error.message, "error");
    if (error.code === "stale_plan") {
      plan = null;
      $("#predict-again").hidden = false;
    }
  }
  showRunnable();
  await refresh();
}

export async function stopMotion() {
  try {
    await api("/api/link/stop", { method: "POST" });
    toast("robot stopped");
  } catch (error) {
    toast(`stop: ${error.message}`, "error");
  }
}

async function refresh() {
  try {
    status = await api("/api/link");
  } catch (error) {
    say("#link-msg", error.message, "error");
    return;
  }
  if (!$("#record")) return; // the page was left while the answer came
  drawFacts();
  const on = status.connected;
  for (const idSelector of ["#disconnect", "#compliant", "#stiff", "#record", "#capture", "#predict", "#stop"]) {
    $(idSelector).disabled = !on;
    $(idSelector).title = on ? "" : "connect to a robot first";
  }
  $("#connect").disabled = on;
  showRunnable();
  if (!on) {
    history = [];
    $("#sight").hidden = true;
    $("#sight-none").hidden = false;
    $("#sight-mark").hidden = true;
    $("#sight-text").textContent = "";
  }
  // A recording the link ended (a disconnect, a lost robot) is no longer "recording".
  if (!status.recording && $("#record-msg").textContent.startsWith("recording")) {
    say("#record-msg", on ? "the recording ended" : "the link closed: the recording ended (see Unfinished recordings or the last demo)");
  }
  if (on && document.activeElement !== $("#robot-url")) $("#robot-url").value = status.url; // what it is connected to
  $("#record").textContent = status.recording ? `Stop (${status.recording.samples} samples${status.recording.practice ? ", practice" : ""})` : "Record";
  $("#operator").textContent = status.operator ? `connected by ${status.operator}: what the link records is kept as theirs` : "";
  $("#record").classList.toggle("recording", Boolean(status.recording));
  if (status.died) {
    // The link died: say why, what became of the recording, and what the teacher must do for the arm.
    const { why, demo, safety } = status.died;
    say("#link-msg", [why, demo, safety].filter(Boolean).join(" · "), safety?.startsWith("hold") ? "error" : "");
  } else if (!on && status.error) say("#link-msg", status.error, "error");
  if (status.last_run && !status.motion) drawRun(status.last_run);
  // Each poll's answer is a new object: a demo or trial is drawn once, when it is a new one.
  // A demo the link ended is drawn too, and so is a recording it could not finish (no demo_id).
  if (status.last_demo && JSON.stringify(status.last_demo) !== JSON.stringify(shownDemo)) drawLastDemo(status.last_demo);
  const linkState = JSON.stringify([on, status.recording?.recording_id ?? null, status.last_demo?.recording_id ?? null]);
  if (linkState !== unfinishedFor) {
    unfinishedFor = linkState;
    await drawUnfinished().catch((error) => say("#unfinished-msg", error.message, "error"));
  }
  // Only states with joints: the link's first answer after connecting has none yet.
  if (on && status.joints && Object.keys(status.joints).length) {
    history.push({ t: Date.now() / 1000, joints: status.joints });
    const cut = Date.now() / 1000 - PLOT_S;
    while (history.length && history[0].t < cut) history.shift();
    drawPlot();
  }
}

let shownRun = null;

function drawRun(ran) {
  if (shownRun && JSON.stringify(shownRun) === JSON.stringify(ran)) return;
  shownRun = ran;
  const run = ran.run;
  const where = run?.error_mm != null ? `the hand ended ${run.error_mm.toFixed(1)} mm from the mark the camera sees` : run?.detail ?? ran.error ?? "";
  say("#plan-msg", `trial ${run?.id ?? "not stored"} ${ran.outcome}: ${where}`, ran.outcome === "completed" ? "ok" : "");
  const button = $("#correct");
  button.hidden = !run?.id || run.correction_demo_id != null;
  if (run?.id) button.onclick = () => correctRun(run);
}

// NAOqi's safety reflexes as the robot reports them (a setting its NAOqi lacks: "n/a").
function reflexes(r) {
  if (!r) return "–";
  const names = { collision_protection_left_arm: "collision protection L", collision_protection_right_arm: "collision protection R", smart_stiffness: "smart stiffness", fall_manager: "fall manager" };
  return Object.entries(names).map(([k, label]) => `${label} ${r[k] == null ? "n/a" : r[k] ? "on" : "off"}`).join(" · ");
}

// The hottest arm motors: runs are refused above 60 °C (NAOqi cuts a hot motor's stiffness).
function hottest(t) {
  if (!t) return "–";
  const sorted = Object.entries(t).sort((a, b) => b[1] - a[1]);
  const [joint, top] = sorted[0];
  return `hottest ${joint} ${top.toFixed(0)} °C${top > 60 ? " — too hot to run: let it rest" : ""} · ${sorted.slice(1, 3).map(([j, v]) => `${j} ${v.toFixed(0)} °C`).join(" · ")}`;
}

function drawFacts() {
  const table = $("#robot-facts");
  if (!status.connected) {
    table.innerHTML = html`<tr><th>state</th><td>not connected</td></tr>`;
    return;
  }
  const c = status.condition ?? {};
  const stiffness = Object.entries(c.stiffness ?? {}).map(([chain, v]) => `${chain} ${v.toFixed(2)}`).join(" · ");
  const compliant = Object.entries(status.compliant).map(([a, v]) => `${a} ${v ? "compliant" : "stiff"}`).join(" · ");
  table.innerHTML = html`<tr><th>robot</th><td>${status.facts.name} at ${status.url}</td></tr>
    <tr><th>NAOqi</th><td>${status.facts.naoqi}</td></tr><tr><th>body</th><td>${status.facts.body_type}</td></tr>
    <tr><th>state</th><td>${c.awake ? "awake" : "resting"} · autonomous life ${c.autonomous_life} · battery ${c.battery} %</td></tr>
    <tr><th>stiffness</th><td>${stiffness}</td></tr><tr><th>arms</th><td>${compliant}${status.motion ? " · a motion is running" : ""}</td></tr>
    <tr><th>reflexes</th><td class="reflexes">${reflexes(c.reflexes)}</td></tr><tr><th>motors</th><td class="temperatures">${hottest(c.temperatures)}</td></tr>
    <tr><th>updates</th><td>${status.states} · last ${status.state_age_s == null ? "–" : `${(1000 * status.state_age_s).toFixed(0)} ms ago`}</td></tr>`;
}

function drawPlot() {
  const names = Object.keys(history[history.length - 1].joints).filter((n) => n.startsWith(arm() === "left" ? "L" : "R") && !n.endsWith("Hand"));
  const t0 = history[history.length - 1].t - PLOT_S;
  linePlot($("#joint-plot"), {
    x: history.map((h) => h.t - t0),
    series: names.map((n) => ({ label: n, values: history.map((h) => h.joints[n]) })),
    xLabel: "s",
    yLabel: "rad",
    height: 200,
    title: `the ${arm()} arm's joints, the last ${PLOT_S} s`,
  });
  $("#plot-caption").textContent = `${arm()} arm: ${names.join(", ")}`;
}

async function sight() {
  if (!status?.connected) return;
  let seen;
  try {
    seen = await api("/api/link/sight");
  } catch {
    return; // the next picture will say more; the connection line shows a lost robot
  }
  if (!$("#sight") || !status?.connected) return; // the page was left, or the link closed, meanwhile
  $("#sight").src = seen.image;
  $("#sight").hidden = false;
  $("#sight-none").hidden = true;
  const mark = $("#sight-mark");
  mark.hidden = !seen.mark.found;
  if (seen.mark.found) Object.assign(mark.style, { left: `${100 * seen.mark.cx}%`, top: `${100 * seen.mark.cy}%` });
  const parts = [seen.mark.found ? `mark at ${seen.mark.cx.toFixed(3)}, ${seen.mark.cy.toFixed(3)}` : `no mark: ${seen.mark.reason}`];
  if (seen.hand_to_mark_mm) parts.push(`${arm()} hand ${seen.hand_to_mark_mm[arm()].toFixed(0)} mm from it`);
  if (seen.nearest_target) parts.push(`nearest taught target ${seen.nearest_target.id} (${seen.nearest_target.arm}) ${seen.nearest_target.distance_mm.toFixed(0)} mm away`);
  $("#sight-text").textContent = parts.join(" · ");
}
