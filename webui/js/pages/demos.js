// Demos: filter, sort, page; a detail pane with joint curves and speed; labels, segments; bulk
// actions; import by drag-and-drop; keyboard review (j/k next/previous, a accept, r reject).
import { $, $$, api, facts, html, raw, showError, showIn3d, toast } from "../api.js";
import { linePlot, segmentEditor } from "../plot.js";

const PLOT_POINTS = 2000; // enough for a plot; a 30-minute demo would be 90,000 samples

const PAGE = 25;
// selected: demo id → the page offset it was ticked on, so the selection can say where it is.
const state = { filters: {}, sort: "id", offset: 0, rows: [], count: 0, current: null, selected: new Map() };

const FILTERS = ["arm", "status", "source", "task", "tag", "recorded_by"];

let known = null; // the server's facts: joints, statuses, sources, export formats

const options = (values) => raw(values.map((v) => html`<option>${v}</option>`).join(""));

export async function render(root, _id, query = new URLSearchParams(), signal) {
  // This page's state and its `$` lookups are the document's, not the root's: a render whose page
  // was left (signal aborted) stops at its next await, and a pick still loading from it is dropped,
  // or it would draw its demo over the newer render's form (under the user's hand).
  state.selecting = null;
  known = await facts();
  if (signal?.aborted) return;
  // The address holds the filters, sort, page and open demo: back, reload and links keep them.
  state.filters = Object.fromEntries(FILTERS.map((k) => [k, query.get(k) ?? ""]));
  state.sort = query.get("sort") ?? "id";
  state.offset = Math.max(0, Number(query.get("offset")) || 0);
  state.current = null;
  state.dirty = false;
  const wanted = Number(query.get("demo")) || null;
  root.innerHTML = html`
    <section class="wide">
      <div class="toolbar">
        <select id="f-arm" aria-label="arm"><option value="">any arm</option>${options(known.arms)}</select>
        <select id="f-status" aria-label="status"><option value="">any status</option>${options(known.demo_statuses)}</select>
        <select id="f-source" aria-label="source"><option value="">any source</option>${options(known.demo_sources)}</select>
        <input id="f-task" placeholder="task contains" size="10" aria-label="task contains (any case)"><input id="f-tag" placeholder="tag" size="8" aria-label="tag"><input id="f-recorded_by" placeholder="recorded by" size="9" aria-label="recorded by (a teacher's name)">
        <select id="f-sort" aria-label="sort"><option value="id">oldest first</option><option value="-id">newest first</option><option value="arm">arm</option><option value="status">status</option><option value="task">task</option><option value="-suspicion">most suspicious first</option></select>
        <button id="suspicions" title="path (DTW to its grasp's other demos), duration, peak speed and start, against the arm's other demos">Find odd demos</button>
        <select id="export-format" aria-label="export format">${raw(known.export_formats.map((f) => html`<option value="${f.name}">${f.label}</option>`).join(""))}</select>
        <button id="export" title="the ticked demos, or every demo the filters show">Export</button>
        <button id="propose" title="an SVM over sliding windows learns from the demos you segmented (Lin et al.)">Propose segments</button>
        <span class="grow"></span>
        <span id="bulk" hidden><b id="bulk-count"></b>:
          <button id="bulk-accept">accept</button><button id="bulk-reject">reject</button>
          <input id="bulk-tag" placeholder="tag" size="8" aria-label="tag for the selected demos"><button id="bulk-tag-go">add tag</button><button id="bulk-untag-go">remove tag</button>
          <button id="bulk-delete" class="danger">delete</button><button id="bulk-clear">clear selection</button></span>
      </div>
      <div id="drop" class="drop">Drop demo files (CSV, JSON, NPZ, robomimic HDF5, MCAP, or a zip of them or of a LeRobot dataset) here to import them, or <button type="button" id="choose" class="link">choose files</button><input id="files" type="file" multiple hidden accept="${known.import_suffixes.join(",")}" aria-label="demo files">.</div>
      <div class="split">
        <div><table id="demos"><thead><tr><th><input type="checkbox" id="all" aria-label="select all"></th><th>#</th><th>arm</th><th>status</th><th>task</th><th>source</th><th>recorded by</th><th>samples</th><th>tags</th><th>odd?</th></tr></thead><tbody></tbody></table>
          <div class="pager"><button id="prev">‹ previous</button><span id="range"></span><button id="next">next ›</button></div>
          <p class="hint">Keys: <kbd>j</kbd>/<kbd>k</kbd> next/previous · <kbd>a</kbd> accept · <kbd>r</kbd> reject</p>
        </div>
        <div id="detail" class="detail"><p class="empty">Select a demo to see its joint curves and labels.</p></div>
      </div>
    </section>`;
  for (const k of FILTERS) $(`#f-${k}`).value = state.filters[k];
  $("#f-sort").value = state.sort;
  for (const id of [...FILTERS.map((k) => `f-${k}`), "f-sort"]) $(`#${id}`).addEventListener("change", () => {
    state.filters = Object.fromEntries(FILTERS.map((k) => [k, $(`#f-${k}`).value]));
    state.sort = $("#f-sort").value;
    state.offset = 0;
    load().then(followList);
  });
  $("#prev").onclick = () => { state.offset = Math.max(0, state.offset - PAGE); load().then(followList); };
  $("#next").onclick = () => { if (state.offset + PAGE < state.count) { state.offset += PAGE; load().then(followList); } };
  $("#all").onchange = (e) => { for (const d of state.rows) e.target.checked ? state.selected.set(d.id, state.offset) : state.selected.delete(d.id); drawTable(); };
  $("#bulk-accept").onclick = () => bulk({ status: "accepted" });
  $("#bulk-reject").onclick = () => bulk({ status: "rejected" });
  // "x, y" is two tags, as in the label editor's tags field.
  const typedTags = () => $("#bulk-tag").value.split(",").map((t) => t.trim()).filter(Boolean);
  $("#bulk-tag-go").onclick = () => typedTags().length && bulk({ addTags: typedTags() });
  $("#bulk-untag-go").onclick = () => typedTags().length && bulk({ removeTags: typedTags() });
  $("#bulk-clear").onclick = () => { state.selected.clear(); drawTable(); };
  $("#bulk-delete").onclick = () => bulkDelete();
  $("#propose").onclick = proposeSegments;
  $("#suspicions").onclick = findOddDemos;
  $("#export").onclick = exportDemos;
  setUpImport();
  document.addEventListener("keydown", keys, { signal });
  window.addEventListener("beforeunload", (e) => (state.dirty ? e.preventDefault() : undefined), { signal });
  await load();
  if (signal?.aborted) return;
  if (wanted) await select(wanted);
  else await followList();
}

// The detail pane shows a demo of the list: the first one when the open one is not on this page.
async function followList() {
  if (state.rows.length && !state.rows.some((d) => d.id === state.current?.id)) await select(state.rows[0].id);
}

// Asked by the router before it leaves the page: unsaved label edits are not dropped silently.
export function leave() {
  if (!state.dirty) return true;
  if (!confirm(`Demo ${state.current?.id} has unsaved label edits. Leave without saving them?`)) return false;
  state.dirty = false;
  return true;
}

function remember() {
  if (!location.hash.startsWith("#/demos") && location.hash) return; // a slow load of a page already left
  const query = new URLSearchParams();
  for (const [k, v] of Object.entries(state.filters)) if (v) query.set(k, v);
  if (state.sort !== "id") query.set("sort", state.sort);
  if (state.offset) query.set("offset", state.offset);
  if (state.current) query.set("demo", state.current.id);
  history.replaceState(null, "", `#/demos${query.size ? `?${query}` : ""}`);
}

async function load() {
  const params = new URLSearchParams({ sort: state.sort, offset: state.offset, limit: PAGE });
  for (const [k, v] of Object.entries(state.filters)) if (v) params.set(k, v);
  const mine = (state.loads = (state.loads ?? 0) + 1);
  // Paging waits for the list: until this answer, whether there is a next page is not known (a
  // click on Next meanwhile would page the list as it was, or not at all).
  $("#prev").disabled = $("#next").disabled = true;
  try {
    const page = await api(`/api/demos?${params}`);
    if (mine !== state.loads) return; // a newer filter or page was asked for meanwhile: it wins
    state.rows = page.data;
    state.count = page.count;
    drawTable();
    remember();
  } catch (error) {
    toast(error.message, "error");
  } finally {
    if (mine === state.loads && $("#next")) {
      $("#prev").disabled = state.offset === 0;
      $("#next").disabled = !(state.offset + PAGE < (state.count ?? 0));
    }
  }
}

function drawTable() {
  const body = $("#demos tbody");
  if (!state.rows.length) {
    const filtered = Object.values(state.filters).some(Boolean);
    body.innerHTML = filtered
      ? `<tr><td colspan="10" class="empty">No demos match these filters.</td></tr>`
      : `<tr><td colspan="10" class="empty">No demos yet: import files, record in 3D, or start the server with the example data (make run).</td></tr>`;
  } else {
    body.innerHTML = state.rows.map((d) => html`<tr data-id="${d.id}" tabindex="0" class="${d.id === state.current?.id ? "current" : ""}">
      <td><input type="checkbox" class="pick" ${raw(state.selected.has(d.id) ? "checked" : "")} aria-label="select demo ${d.id}"></td>
      <td>${d.id}</td><td>${d.arm}</td><td><span class="status ${d.status}">${d.status}</span></td><td>${d.task}</td><td>${d.source}</td><td>${d.created_by || "–"}</td>
      <td>${d.sample_count}</td><td>${d.tags.join(", ")}</td>
      <td>${raw(d.suspicion_reasons.length ? html`<span class="badge warn" title="${d.suspicion_reasons.join("; ")}">⚠ ${d.suspicion.toFixed(1)}</span>` : "")}</td></tr>`).join("");
  }
  $$("#demos tbody tr[data-id]").forEach((tr) => {
    tr.onclick = (e) => { if (!e.target.classList.contains("pick")) select(Number(tr.dataset.id)); };
    tr.onkeydown = (e) => { if (e.key === "Enter") select(Number(tr.dataset.id)); };
    $(".pick", tr).onchange = (e) => { const id = Number(tr.dataset.id); e.target.checked ? state.selected.set(id, state.offset) : state.selected.delete(id); drawBulk(); };
  });
  $("#range").textContent = state.count ? `${state.offset + 1}–${Math.min(state.count, state.offset + PAGE)} of ${state.count}` : "";
  drawBulk();
}

function selectionText() {
  const pages = new Set(state.selected.values()).size;
  return `${state.selected.size} selected on ${pages} page${pages === 1 ? "" : "s"}`;
}

function drawBulk() {
  $("#all").checked = state.rows.length > 0 && state.rows.every((d) => state.selected.has(d.id)); // this page's rows
  $("#bulk").hidden = state.selected.size === 0;
  $("#bulk-count").textContent = selectionText();
}

function select(id) {
  // The same demo asked for again while it loads (the page's own first pick and a click on it) is one
  // load and one drawing: a second drawing would replace the pane under the user's hand.
  if (state.selecting?.id === id) return state.selecting.done;
  if (state.current?.id !== id && !leave()) return Promise.resolve();
  const selecting = { id };
  state.selecting = selecting;
  selecting.done = (async () => {
    try {
      const demo = await api(`/api/demos/${id}?max_points=${PLOT_POINTS}`);
      if (state.selecting !== selecting) return; // a later click won: an answer that comes late must not undo it
      state.current = demo;
      state.dirty = false;
      remember();
      drawTable();
      drawDetail(demo);
    } catch (error) {
      toast(error.message, "error");
    } finally {
      if (state.selecting === selecting) state.selecting = null;
    }
  })();
  return selecting.done;
}

// How the samples arrived, for a demo recorded with its samples' times (robot, bridge, scripts).
function timingLine(timing) {
  if (!timing) return "";
  const arrived = `${timing.arrived} samples arrived at ${timing.measured_hz.toFixed(2)} Hz over ${timing.duration_s.toFixed(2)} s`;
  const gaps = timing.gaps ? `, ${timing.missing} missed in ${timing.gaps} gaps` : ", no gaps";
  const clock = timing.clock === "resampled" ? "; resampled onto the nominal rate over that real duration" : "; on the nominal clock, kept as they came";
  return html`<p class="hint" id="demo-timing">${arrived}${gaps}${clock}</p>`;
}

function drawDetail(demo) {
  const pane = $("#detail");
  // A long demo comes evenly downsampled (first and last sample kept): time from the real duration.
  const step = demo.duration_s / Math.max(1, demo.samples.length - 1);
  const t = demo.samples.map((_, i) => i * step);
  const speed = demo.samples.map((q, i) => (i === 0 ? 0 : Math.hypot(...q.map((v, j) => v - demo.samples[i - 1][j])) / step));
  pane.innerHTML = html`
    <h2>Demo ${demo.id} <small>${demo.arm} arm · ${demo.sample_count} samples at ${demo.rate_hz} Hz · ${demo.duration_s.toFixed(2)} s${demo.created_by ? ` · recorded by ${demo.created_by}` : ""}</small></h2>
    ${raw(timingLine(demo.timing))}
    <div id="joints-plot"></div><div id="speed-plot"></div>
    <form id="labels" class="labels">
      <label>Status <select name="status">${options(known.demo_statuses)}</select></label>
      <label>Arm <select name="arm"><option>left</option><option>right</option></select></label>
      <label>Task <input name="task" required></label>
      <label>Tags <input name="tags" placeholder="comma separated"></label>
      <label class="full">Notes <textarea name="notes" rows="2"></textarea></label>
      ${raw(demo.proposed_segments.length ? html`<div class="full proposal">Proposed segments: <span id="proposal-list">${describe(demo.proposed_segments)}</span>
        <button type="button" id="proposal-accept">Accept</button><button type="button" id="proposal-edit">Edit</button><button type="button" id="proposal-reject">Reject</button></div>` : "")}
      <div class="full">Trim (the samples are kept; templates and training use the span): keep from <input name="trim_start" type="number" step="0.01" min="0" size="6" aria-label="trim start (s)"> to <input name="trim_end" type="number" step="0.01" min="0" size="6" aria-label="trim end (s)"> s
        <button type="button" id="trim-reset">Remove the trim</button></div>
      <div class="full">Segments: drag on the joint plot to add a span named <select id="seg-name"><option>approach</option><option>grasp</option><option>retract</option><option value="">custom…</option></select>; click a span to remove it. <span id="seg-list"></span></div>
      <div class="full buttons"><button type="submit" class="primary">Save labels</button><button type="button" id="show3d">Show in 3D</button><span id="save-msg"></span></div>
    </form>
    <details class="history"><summary>History of these labels</summary><ol id="history"></ol></details>`;
  drawHistory(demo.id);
  const form = $("#labels");
  form.status.value = demo.status;
  form.arm.value = demo.arm;
  form.task.value = demo.task;
  form.tags.value = demo.tags.join(", ");
  form.notes.value = demo.notes;
  form.trim_start.value = demo.trim_start_s ?? "";
  form.trim_end.value = demo.trim_end_s ?? "";
  $("#trim-reset").onclick = () => { form.trim_start.value = ""; form.trim_end.value = ""; state.dirty = true; };
  const segments = structuredClone(demo.segments);
  const bands = demo.trim_start_s === null ? [] : [
    { from: 0, to: demo.trim_start_s, label: "trimmed off" }, { from: demo.trim_end_s, to: demo.duration_s, label: "trimmed off" }];
  const plot = linePlot($("#joints-plot"), { bands, x: t, series: known.arm_joints.map((name, j) => ({ label: name, values: demo.samples.map((q) => q[j]) })), xLabel: "time (s)", yLabel: "rad" });
  const listSegments = (changed) => { // the editor passes the segments when the user changed them
    $("#seg-list").textContent = describe(segments);
    if (changed) state.dirty = true;
  };
  const undoRemoval = (segment, index) => toast(`removed ${segment.name} (not saved yet)`, "ok", { label: "Undo", run: () => {
    segments.splice(index, 0, segment);
    redraw();
    listSegments(segments);
  } });
  const redraw = segmentEditor(plot, segments, () => $("#seg-name").value || prompt("Segment name:") || "segment", listSegments, undoRemoval);
  listSegments();
  linePlot($("#speed-plot"), { x: t, series: [{ label: "joint speed (rad/s)", values: speed, colour: "#555" }], height: 110, xLabel: "time (s)" });
  form.addEventListener("input", () => (state.dirty = true));
  let proposalTaken = false; // "Edit" took the proposal into the editor: saving settles it
  form.onsubmit = async (e) => {
    e.preventDefault();
    if ((form.trim_start.value === "") !== (form.trim_end.value === "")) {
      // One bound alone is neither a trim nor "no trim": saving must not quietly remove the one there is.
      showError($("#save-msg"), new Error("trim: give both the start and the end, or press “Remove the trim”"));
      return;
    }
    const body = { status: form.status.value, arm: form.arm.value, task: form.task.value, notes: form.notes.value,
      tags: form.tags.value.split(",").map((s) => s.trim()).filter(Boolean), segments,
      ...(proposalTaken ? { proposed_segments: [] } : {}),
      trim: form.trim_start.value !== "" && form.trim_end.value !== "" ? [Number(form.trim_start.value), Number(form.trim_end.value)] : [] };
    try {
      await api(`/api/demos/${demo.id}`, { method: "PATCH", body, ifMatch: demo.etag });
      state.dirty = false;
      await load();
      await select(demo.id); // redrawn from what was stored (the trim shaded)
      $("#save-msg").textContent = "saved";
      $("#save-msg").className = "ok";
    } catch (error) {
      showError($("#save-msg"), error); // the form keeps what was typed
    }
  };
  if (demo.proposed_segments.length) {
    const settle = (body, message) => api(`/api/demos/${demo.id}`, { method: "PATCH", body, ifMatch: demo.etag })
      .then(() => { toast(message); return load(); }).then(() => select(demo.id)).catch((error) => toast(error.message, "error"));
    $("#proposal-accept").onclick = () => settle({ segments: demo.proposed_segments, proposed_segments: [] }, `demo ${demo.id}: proposal accepted`);
    $("#proposal-reject").onclick = () => settle({ proposed_segments: [] }, `demo ${demo.id}: proposal rejected`);
    $("#proposal-edit").onclick = () => {
      // Into the editor: drag to add, click to remove, then "Save labels" keeps the result.
      segments.splice(0, segments.length, ...structuredClone(demo.proposed_segments));
      redraw();
      listSegments(segments);
      $(".proposal").hidden = true;
      demo.proposed_segments = [];
      proposalTaken = true;
    };
  }
  $("#show3d").onclick = () => showIn3d({ what: "demo", id: demo.id }).catch((error) => toast(error.message, "error"));
}

// Who changed what and when, newest first (who: the signed-in account that made the change).
async function drawHistory(id) {
  try {
    const history = await api(`/api/demos/${id}/history?limit=50`);
    if (state.current?.id !== id) return;
    const list = $("#history");
    list.innerHTML = history.data.length ? "" : "<li>No changes since it was stored.</li>";
    for (const change of history.data) {
      const what = Object.entries(change.changes).map(([field, [before, after]]) => `${field}: ${shown(field, before)} → ${shown(field, after)}`);
      list.append(Object.assign(document.createElement("li"), { textContent: `${new Date(change.at).toLocaleString()} · ${change.by} · ${what.join("; ")}` }));
    }
    if (history.count > history.data.length) list.append(Object.assign(document.createElement("li"), { textContent: `… and ${history.count - history.data.length} older changes` }));
  } catch (error) {
    toast(error.message, "error");
  }
}

function shown(field, value) {
  if (value === null || value === "" || (Array.isArray(value) && !value.length)) return "none";
  if (field.endsWith("segments")) return describe(value);
  const text = Array.isArray(value) ? value.join(", ") : String(value);
  return text.length > 60 ? `${text.slice(0, 57)}…` : text;
}

function describe(segments) {
  return segments.map((s) => `${s.name} ${s.start_s}–${s.end_s} s`).join(", ");
}


async function exportDemos() {
  const format = $("#export-format").value;
  const body = state.selected.size ? { format, ids: [...state.selected.keys()] } : { format, ...Object.fromEntries(Object.entries(state.filters).filter(([, v]) => v)) };
  try {
    const file = await api("/api/exports", { method: "POST", body, blob: true });
    const link = Object.assign(document.createElement("a"), { href: URL.createObjectURL(file), download: `teachbench-${format}.${known.export_formats.find((f) => f.name === format).suffix}` });
    link.click();
    toast(`exported ${state.selected.size ? selectionText() : "the filtered demos"} as ${format}`);
  } catch (error) {
    toast(`export refused: ${error.message}`, "error");
  }
}

async function findOddDemos() {
  try {
    const found = await api("/api/demos/suspicions", { method: "POST", body: {} });
    toast(`${found.flagged} of ${found.scored} demos look odd (⚠, reasons on hover); sorted most suspicious first`);
    state.sort = "-suspicion";
    $("#f-sort").value = state.sort;
    state.offset = 0;
    await load();
    await followList();
  } catch (error) {
    toast(error.message, "error");
  }
}

async function proposeSegments() {
  try {
    const made = await api("/api/demos/segment-proposals", { method: "POST", body: {} });
    const scores = made.held_out.boundary_error_s === null ? "" : `; on the labelled ones, left out in turn: boundaries ±${made.held_out.boundary_error_s.toFixed(2)} s, ${(100 * made.held_out.window_accuracy).toFixed(0)}% of windows right`;
    toast(`proposed segments (${made.order.join(" → ")}) for ${made.proposed} demos, learnt from ${made.trained_on}${scores}`);
    await load();
  } catch (error) {
    toast(error.message, "error");
  }
}

async function label(status) {
  const demo = state.current;
  if (!demo) return;
  const was = demo.status;
  const before = state.rows.map((d) => d.id);
  try {
    const changed = await api(`/api/demos/${demo.id}`, { method: "PATCH", body: { status }, ifMatch: demo.etag });
    toast(`demo ${demo.id} ${status}`, "ok", { label: "Undo", run: () => undo(demo.id, was, changed.etag) });
    await load();
    // The next demo is the one after this in the list as it was: with a status filter, the demo
    // just labelled (and only it) has left, and the one that took its row is the next to review.
    const now = new Set(state.rows.map((d) => d.id));
    const next = before.slice(before.indexOf(demo.id) + 1).find((id) => now.has(id));
    if (next !== undefined) select(next);
    else if (!now.has(demo.id) && state.rows.length) select(state.rows[state.rows.length - 1].id);
  } catch (error) {
    toast(error.message, "error");
  }
}

async function undo(id, status, etag) {
  try {
    await api(`/api/demos/${id}`, { method: "PATCH", body: { status }, ifMatch: etag });
    toast(`demo ${id} back to ${status}`);
    await load();
    await select(id);
  } catch (error) {
    toast(`not undone: ${error.message}`, "error");
  }
}

function keys(e) {
  // Plain keys only, and not while a control has the focus: Ctrl+A selects, Ctrl+R reloads, and a
  // key pressed on a button is meant for that button.
  if (e.ctrlKey || e.metaKey || e.altKey || e.repeat) return;
  if (["INPUT", "TEXTAREA", "SELECT", "BUTTON", "A"].includes(e.target.tagName) || e.target.isContentEditable) return;
  const index = state.rows.findIndex((d) => d.id === state.current?.id);
  if (e.key === "j" && index < state.rows.length - 1) select(state.rows[index + 1].id);
  else if (e.key === "j" && state.offset + PAGE < state.count) { // the last row: on to the next page
    state.offset += PAGE;
    load().then(() => state.rows.length && select(state.rows[0].id));
  } else if (e.key === "k" && index > 0) select(state.rows[index - 1].id);
  else if (e.key === "k" && state.offset > 0) {
    state.offset = Math.max(0, state.offset - PAGE);
    load().then(() => state.rows.length && select(state.rows[state.rows.length - 1].id));
  }
  else if (e.key === "a") label("accepted");
  else if (e.key === "r") label("rejected");
}

async function bulk({ status, addTags = [], removeTags = [] }) {
  const ids = [...state.selected.keys()];
  const quoted = (tags) => tags.map((t) => `'${t}'`).join(", ");
  const what = status ? `Mark ${ids.length} demos ${status}` : addTags.length ? `Add ${quoted(addTags)} to ${ids.length} demos` : `Remove ${quoted(removeTags)} from ${ids.length} demos`;
  if (!confirm(`${what} (${selectionText()})?`)) return;
  try {
    // One request, all or nothing; tags are added or removed on the server, never replaced.
    const body = { ids, ...(status ? { status } : {}), add_tags: addTags, remove_tags: removeTags };
    const done = await api("/api/demos/bulk", { method: "POST", body });
    toast(`${done.updated} demos updated`);
    state.selected.clear();
    await load();
  } catch (error) {
    toast(error.message, "error");
  }
}

async function bulkDelete() {
  const ids = [...state.selected.keys()];
  if (!confirm(`Delete ${ids.length} demos (${selectionText()})? This cannot be undone.`)) return;
  try {
    const done = await api("/api/demos/bulk-delete", { method: "POST", body: { ids } }); // all or none
    toast(`${done.deleted} demos deleted`);
    state.selected.clear();
    if (ids.includes(state.current?.id)) state.current = null;
    await load();
  } catch (error) {
    toast(error.message, "error");
  }
}

function setUpImport() {
  const drop = $("#drop");
  const send = async (files, allowDuplicates = false) => {
    const form = new FormData();
    for (const f of files) form.append("files", f);
    try {
      const result = await api(`/api/demos/import${allowDuplicates ? "?allow_duplicates=true" : ""}`, { method: "POST", form });
      toast(`imported ${result.count} demos`);
      await load();
    } catch (error) {
      if (!allowDuplicates && error.code === "duplicate_motion" && confirm(`${error.message.split(";")[0]}. Import it anyway, keeping both?`)) return send(files, true);
      toast(`import refused, nothing was added: ${error.message}`, "error");
    }
  };
  drop.ondragover = (e) => { e.preventDefault(); drop.classList.add("over"); };
  drop.ondragleave = () => drop.classList.remove("over");
  drop.ondrop = (e) => { e.preventDefault(); drop.classList.remove("over"); send(e.dataTransfer.files); };
  $("#choose").onclick = () => $("#files").click(); // a button: reachable by keyboard
  $("#files").onchange = async (e) => {
    await send([...e.target.files]);
    e.target.value = ""; // so that choosing the same file again (after a fix, or a refusal) sends it again
  };
}
