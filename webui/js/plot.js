// Small SVG line plots: several series over a shared x, optional labelled spans (draggable).
const COLOURS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2"];
const NS = "http://www.w3.org/2000/svg";

function el(name, attrs, parent) {
  const node = document.createElementNS(NS, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (parent) parent.appendChild(node);
  return node;
}

// `wholeX`: x counts things (epochs), so its ticks are whole numbers. The plot is named for a
// screen reader by `title`, else by what it draws.
export function linePlot(container, { x, series, xLabel = "", yLabel = "", width = 640, height = 220, bands = [], wholeX = false, title = "" }) {
  container.innerHTML = "";
  const pad = { l: 48, r: 10, t: 16, b: 30 };
  const name = title || `${series.map((s) => s.label).slice(0, 3).join(", ")}${series.length > 3 ? "…" : ""}${yLabel ? ` (${yLabel})` : ""} against ${xLabel || "x"}`;
  const svg = el("svg", { viewBox: `0 0 ${width} ${height}`, class: "plot", role: "img", "aria-label": name }, container);
  const all = series.flatMap((s) => [...s.values, ...(s.lower ?? []), ...(s.upper ?? [])]).filter(Number.isFinite);
  const [yMin, yMax] = all.length ? [Math.min(...all), Math.max(...all)] : [0, 1];
  const span = yMax - yMin || 1;
  const [x0, x1] = [x[0], x[x.length - 1] || 1];
  const px = (v) => pad.l + ((v - x0) / (x1 - x0 || 1)) * (width - pad.l - pad.r);
  const py = (v) => height - pad.b - ((v - yMin) / span) * (height - pad.t - pad.b);
  const number = (v) => (Math.abs(v) < 5e-3 ? "0" : v.toFixed(2)); // never "-0.00"
  for (const t of [0, 0.5, 1]) {
    const v = yMin + t * span;
    el("line", { x1: pad.l, x2: width - pad.r, y1: py(v), y2: py(v), class: "grid" }, svg);
    el("text", { x: pad.l - 4, y: py(v) + 4, "text-anchor": "end", class: "tick" }, svg).textContent = number(v);
  }
  const xTicks = [0, 0.25, 0.5, 0.75, 1].map((t) => x0 + t * (x1 - x0));
  for (const v of wholeX ? [...new Set(xTicks.map(Math.round))] : xTicks) {
    el("text", { x: px(v), y: height - pad.b + 12, "text-anchor": "middle", class: "tick" }, svg).textContent = wholeX ? String(v) : number(v);
  }
  el("text", { x: width / 2, y: height - 4, "text-anchor": "middle", class: "tick" }, svg).textContent = xLabel;
  // The unit sits above the axis, clear of the top tick's label.
  el("text", { x: 4, y: pad.t - 2, class: "tick" }, svg).textContent = yLabel;
  // Shaded x spans ({from, to, label}), e.g. the parts of a demo its trim leaves out.
  for (const band of bands) {
    const rect = el("rect", { x: px(band.from), y: pad.t, width: Math.max(0, px(band.to) - px(band.from)), height: height - pad.t - pad.b, class: "band" }, svg);
    rect.appendChild(Object.assign(document.createElementNS(NS, "title"), { textContent: band.label ?? "" }));
  }
  series.forEach((s, i) => {
    const colour = s.colour ?? COLOURS[i % COLOURS.length];
    if (s.lower && s.upper) {
      const upper = x.map((v, j) => `${px(v)},${py(s.upper[j])}`);
      const lower = x.map((v, j) => `${px(v)},${py(s.lower[j])}`).reverse();
      el("polygon", { points: [...upper, ...lower].join(" "), fill: colour, opacity: 0.15 }, svg);
    }
    // Missing values (NaN) are left out: series of different lengths share one x axis.
    const shown = x.map((v, j) => [v, s.values[j]]).filter(([, value]) => Number.isFinite(value));
    const points = shown.map(([v, value]) => `${px(v)},${py(value)}`).join(" ");
    el("polyline", { points, fill: "none", stroke: colour, "stroke-width": 1.5 }, svg).appendChild(
      Object.assign(document.createElementNS(NS, "title"), { textContent: s.label }),
    );
    if (shown.length < 3) for (const [v, value] of shown) el("circle", { cx: px(v), cy: py(value), r: 3, fill: colour }, svg);
  });
  const legend = document.createElement("div");
  legend.className = "legend";
  legend.innerHTML = series
    .map((s, i) => `<span><i style="background:${s.colour ?? COLOURS[i % COLOURS.length]}"></i>${s.label}</span>`)
    .join("");
  container.appendChild(legend);
  return { svg, px, py, x0, x1, pad, width, height, toX: (clientX) => toDataX(svg, clientX, pad, width, x0, x1) };
}

function toDataX(svg, clientX, pad, width, x0, x1) {
  const box = svg.getBoundingClientRect();
  const local = ((clientX - box.left) / box.width) * width;
  return Math.min(x1, Math.max(x0, x0 + ((local - pad.l) / (width - pad.l - pad.r)) * (x1 - x0)));
}

// Segments as shaded spans; drag on the plot to add one with the chosen name.
// Spans on a plot: drag on the plot to add one (named by `nameOf`), drag a span's edge to move that
// boundary, click a span to remove it (`onRemove(segment, index)` may offer to undo). `onChange`
// hears every change the user made.
export function segmentEditor(plot, segments, nameOf, onChange, onRemove = () => {}) {
  const group = el("g", {}, plot.svg);
  const EDGE_PX = 6; // a boundary's grip, in the plot's own units
  const MIN_S = 0.05; // the shortest span a drag makes or leaves
  const draw = () => {
    group.innerHTML = "";
    segments.forEach((s, i) => {
      const x = plot.px(s.start_s);
      const w = Math.max(1, plot.px(s.end_s) - x);
      const height = plot.height - plot.pad.t - plot.pad.b;
      const rect = el("rect", { x, y: plot.pad.t, width: w, height, class: `span span-${i % 4}` }, group);
      rect.appendChild(Object.assign(document.createElementNS(NS, "title"), { textContent: `${s.name} (click to remove, drag an edge to move it)` }));
      rect.addEventListener("click", () => {
        const [removed] = segments.splice(i, 1);
        draw();
        onChange(segments);
        onRemove(removed, i);
      });
      for (const side of ["start_s", "end_s"]) {
        const at = plot.px(s[side]);
        const edge = el("rect", { x: at - EDGE_PX / 2, y: plot.pad.t, width: EDGE_PX, height, class: "edge", "data-segment": i, "data-side": side }, group);
        edge.appendChild(Object.assign(document.createElementNS(NS, "title"), { textContent: `drag to move where ${s.name} ${side === "start_s" ? "starts" : "ends"}` }));
      }
      el("text", { x: x + 3, y: plot.pad.t + 12, class: "span-label" }, group).textContent = s.name;
    });
  };
  let start = null; // where a new span's drag began (s)
  let moving = null; // {segment, side} while a boundary is dragged
  plot.svg.addEventListener("pointerdown", (e) => {
    if (e.target.classList.contains("span")) return; // a span's own click removes it; a shaded band is plot
    // No text selection or native drag may start: either would cancel the pointer events.
    e.preventDefault();
    plot.svg.setPointerCapture(e.pointerId);
    if (e.target.classList.contains("edge")) moving = { segment: segments[Number(e.target.dataset.segment)], side: e.target.dataset.side };
    else start = plot.toX(e.clientX);
  });
  plot.svg.addEventListener("pointermove", (e) => {
    if (!moving) return;
    const t = Number(plot.toX(e.clientX).toFixed(3));
    const { segment, side } = moving;
    segment[side] = side === "start_s" ? Math.max(plot.x0, Math.min(t, segment.end_s - MIN_S)) : Math.min(plot.x1, Math.max(t, segment.start_s + MIN_S));
    draw();
  });
  plot.svg.addEventListener("pointerup", (e) => {
    if (moving) {
      moving = null;
      onChange(segments);
      return;
    }
    if (start === null) return;
    const end = plot.toX(e.clientX);
    const [a, b] = [Math.min(start, end), Math.max(start, end)];
    start = null;
    if (b - a < MIN_S) return;
    segments.push({ name: nameOf(), start_s: Number(a.toFixed(3)), end_s: Number(b.toFixed(3)) });
    draw();
    onChange(segments);
  });
  draw();
  return draw; // to redraw after the caller changed ``segments``
}
