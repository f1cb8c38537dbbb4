"use strict";
// amod-dashboard front end: one fetch of /api/city, then live state from the
// server-sent event stream /events. Messages are coalesced: the newest state
// wins and the page is redrawn at most once per animation frame.

// ---------------------------------------------------------------- constants

const STATE_COLORS = { idle: "#2e9e44", relocating: "#2b6fd6", to_pickup: "#e68a00", occupied: "#8e44ad" };
const UNKNOWN_STATE_COLOR = "#777777";
// Draw order on the map: the common "occupied" first, the rare states on top.
const DRAW_ORDER = ["occupied", "to_pickup", "relocating", "idle"];

// Region colours (cycled past 12 regions). Medium tones, so roads read as a
// background and the saturated vehicle dots stay in front.
const REGION_PALETTE = [
  "#6c9bd2", "#f0a04b", "#6dbb6a", "#e07070", "#a88bd4", "#c29a6b",
  "#ee8fc0", "#b9b84a", "#52c0cc", "#8aa0b8", "#d4b13a", "#7d8fdc",
];
const CROSS_EDGE_COLOR = "#c3c7cc"; // an edge between two regions
const PLAN_COLOR = "rgba(33, 45, 60, 0.72)";
const MAP_MARGIN_PX = 28;
const CITY_RETRY_MAX_MS = 30000;
const SSE_RETRY_MAX_MS = 30000;

// ---------------------------------------------------------------- state

const els = {};            // DOM elements by id, filled in init()
let city = null;           // the parsed /api/city plus derived indices
let view = null;           // projection + cached road layer for the current canvas size
let latestState = null;    // newest state received
let receivedCount = 0;     // state messages parsed so far (body[data-updates] once drawn)
let renderQueued = false;

// ---------------------------------------------------------------- helpers

const regionColor = (r) => REGION_PALETTE[((r % REGION_PALETTE.length) + REGION_PALETTE.length) % REGION_PALETTE.length];
const isNum = (v) => typeof v === "number" && Number.isFinite(v);
const arr = (v) => (Array.isArray(v) ? v : []);
const obj = (v) => (v && typeof v === "object" && !Array.isArray(v) ? v : {});

// Setting textContent only on change keeps style/layout work off the hot path.
function setText(el, text) {
  const t = String(text);
  if (el && el.textContent !== t) el.textContent = t;
}
const fmtOr = (v, fmt, dash = "—") => (isNum(v) ? fmt(v) : dash);

function makeEl(tag, className, text) {
  const el = document.createElement(tag);
  if (className) el.className = className;
  if (text !== undefined) el.textContent = text;
  return el;
}

// Lists are rebuilt only when their content changed since the last call.
const signatures = new WeakMap();
function changed(el, content) {
  const sig = JSON.stringify(content);
  if (signatures.get(el) === sig) return false;
  signatures.set(el, sig);
  el.textContent = "";
  return true;
}

function fmtClock(seconds) {
  const s = Math.max(0, Math.floor(seconds));
  const pad = (n) => String(n).padStart(2, "0");
  return `${pad(Math.floor(s / 3600))}:${pad(Math.floor(s / 60) % 60)}:${pad(s % 60)}`;
}

const fmtBytes = (b) => fmtOr(b, (v) => (v >= 2 ** 30 ? (v / 2 ** 30).toFixed(2) + " GiB" : (v / 2 ** 20).toFixed(1) + " MiB"));

// Rounds an axis maximum up to a round number (1, 1.5, 2, 2.5, 3, 4, 5, 6, 8 times a power of ten).
function niceCeil(v) {
  if (!(v > 0)) return 1;
  const p = Math.pow(10, Math.floor(Math.log10(v)));
  for (const m of [1, 1.5, 2, 2.5, 3, 4, 5, 6, 8, 10]) if (v <= m * p + 1e-9) return m * p;
  return 10 * p;
}

function fmtAxis(v) {
  if (Math.abs(v) >= 1000) return (v / 1000).toFixed(v % 1000 === 0 ? 0 : 1) + "k";
  return Number.isInteger(v) ? String(v) : v.toFixed(1);
}

// Sizes a canvas's backing store to its CSS box times devicePixelRatio and
// returns a context scaled to CSS pixels.
function prepareCanvas(canvas) {
  const rect = canvas.getBoundingClientRect();
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(rect.width));
  const h = Math.max(1, Math.round(rect.height));
  const pw = Math.round(w * dpr), ph = Math.round(h * dpr);
  if (canvas.width !== pw) canvas.width = pw;   // assigning clears, so only on change
  if (canvas.height !== ph) canvas.height = ph;
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.clearRect(0, 0, w, h);
  return { ctx, w, h, dpr };
}

// ---------------------------------------------------------------- city

function setCity(raw) {
  const nodes = arr(raw.nodes).map(arr);
  const ids = arr(raw.ids);
  const indexById = new Map();
  for (let k = 0; k < nodes.length; k++) {
    // Ids are integers below 2^53, so Number keys are exact; the vehicles'
    // ids go through Number() too, whether they arrive as numbers or strings.
    indexById.set(Number(k < ids.length ? ids[k] : k), k);
  }
  let minX = Infinity, maxX = -Infinity, minY = Infinity, maxY = -Infinity;
  const extend = (x, y) => {
    if (!isNum(x) || !isNum(y)) return;
    minX = Math.min(minX, x); maxX = Math.max(maxX, x);
    minY = Math.min(minY, y); maxY = Math.max(maxY, y);
  };
  for (const n of nodes) extend(n[0], n[1]);
  const centroids = arr(raw.centroids).map(arr);
  for (const c of centroids) extend(c[0], c[1]);
  if (!Number.isFinite(minX)) { minX = 0; maxX = 1; minY = 0; maxY = 1; }
  const regions = isNum(raw.regions) ? raw.regions : centroids.length;
  city = { raw, nodes, edges: arr(raw.edges), centroids, regions, indexById, bbox: { minX, maxX, minY, maxY } };
  view = null; // forces the projection and road layer to be rebuilt
  buildRegionLegend();
  setText(els["region-count"], regions);
  setText(els.scenario, raw.scenario ? `scenario ${raw.scenario}` : "");
  if (els["fleet-name"].textContent === "—" && raw.fleet) setText(els["fleet-name"], raw.fleet);
  els["map-note"].hidden = true;
  scheduleRender();
}

function buildRegionLegend() {
  const ul = els["legend-regions"];
  ul.textContent = "";
  const item = (color, text) => {
    const li = makeEl("li"), sw = makeEl("span", "swatch");
    sw.style.background = color;
    li.append(sw, text);
    ul.append(li);
  };
  for (let r = 0; r < city.regions; r++) item(regionColor(r), `region ${r}`);
  item(CROSS_EDGE_COLOR, "between regions");
}

// Loads the city once, retrying with exponential backoff if the server is not up yet.
function loadCity(delayMs = 1000) {
  fetch("/api/city", { cache: "no-store" })
    .then((resp) => {
      if (!resp.ok) throw new Error(`HTTP ${resp.status}`);
      return resp.json();
    })
    .then(setCity)
    .catch((err) => {
      setText(els["map-note"], `city not available (${err.message}); retrying in ${Math.round(delayMs / 1000)} s`);
      console.warn("dashboard: /api/city failed, retrying:", err.message);
      setTimeout(() => loadCity(Math.min(delayMs * 2, CITY_RETRY_MAX_MS)), delayMs);
    });
}

// ---------------------------------------------------------------- map

// Builds the projection for the current canvas size and paints the road
// network into an offscreen canvas, reused by every frame until a resize.
function buildView(w, h, dpr) {
  const { minX, maxX, minY, maxY } = city.bbox;
  const spanX = Math.max(maxX - minX, 1e-9), spanY = Math.max(maxY - minY, 1e-9);
  const scale = Math.max(1e-12, Math.min((w - 2 * MAP_MARGIN_PX) / spanX, (h - 2 * MAP_MARGIN_PX) / spanY));
  const ox = (w - spanX * scale) / 2, oy = (h - spanY * scale) / 2;
  // y grows north in the data and down on the canvas, hence maxY - y.
  const project = (x, y) => [ox + (x - minX) * scale, oy + (maxY - y) * scale];

  const n = city.nodes.length;
  const sx = new Float32Array(n), sy = new Float32Array(n), region = new Int32Array(n);
  for (let k = 0; k < n; k++) {
    const node = city.nodes[k];
    const [px, py] = project(Number(node[0]) || 0, Number(node[1]) || 0);
    sx[k] = px; sy[k] = py;
    region[k] = isNum(node[2]) ? node[2] : -1;
  }
  const centroids = city.centroids.map((c) => (isNum(c[0]) && isNum(c[1]) ? project(c[0], c[1]) : null));

  const layer = Object.assign(makeEl("canvas"), { width: Math.round(w * dpr), height: Math.round(h * dpr) });
  const ctx = layer.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  // One path per colour: a few strokes for thousands of edges.
  const paths = new Map();
  for (const e of city.edges) {
    const i = e[0], j = e[1];
    if (!(i >= 0 && i < n && j >= 0 && j < n)) continue;
    const color = region[i] === region[j] && region[i] >= 0 ? regionColor(region[i]) : CROSS_EDGE_COLOR;
    if (!paths.has(color)) paths.set(color, new Path2D());
    const p = paths.get(color);
    p.moveTo(sx[i], sy[i]); p.lineTo(sx[j], sy[j]);
  }
  Object.assign(ctx, { lineWidth: 1.1, lineCap: "round" });
  // Cross-region edges first so the region colours sit on top at shared nodes.
  const colors = [...paths.keys()].sort((a, b) => (b === CROSS_EDGE_COLOR) - (a === CROSS_EDGE_COLOR));
  for (const color of colors) {
    ctx.strokeStyle = color;
    ctx.stroke(paths.get(color));
  }
  view = { w, h, dpr, sx, sy, centroids, layer };
}

function drawMap(state) {
  const { ctx, w, h, dpr } = prepareCanvas(els.map);
  if (!city) return 0;
  if (!view || view.w !== w || view.h !== h || view.dpr !== dpr) buildView(w, h, dpr);
  ctx.drawImage(view.layer, 0, 0, w, h);
  drawCentroids(ctx);
  if (!state) return 0;
  const vehicles = arr(state.vehicles);
  drawTargets(ctx, vehicles);
  const drawn = drawVehicles(ctx, vehicles);
  drawPlan(ctx, state.last_plan);
  return drawn;
}

// Index of a wire node id, or undefined when absent from the city (never drawn).
const nodeIndex = (id) => (id === null || id === undefined ? undefined : city.indexById.get(Number(id)));

function drawCentroids(ctx) {
  Object.assign(ctx, { font: "600 10px system-ui, sans-serif", textAlign: "center", textBaseline: "middle" });
  view.centroids.forEach((c, r) => {
    if (!c) return;
    ctx.beginPath();
    ctx.arc(c[0], c[1], 9, 0, 2 * Math.PI);
    ctx.fillStyle = "rgba(255,255,255,0.9)"; ctx.fill();
    Object.assign(ctx, { lineWidth: 2, strokeStyle: regionColor(r) });
    ctx.stroke();
    ctx.fillStyle = "#1f2933";
    ctx.fillText(String(r), c[0], c[1] + 0.5);
  });
}

// A thin line from each idle or relocating vehicle to its target node.
function drawTargets(ctx, vehicles) {
  const paths = { idle: new Path2D(), relocating: new Path2D() };
  for (const v of vehicles) {
    const p = paths[v && v.state];
    if (!p || v.target === null || v.target === undefined) continue;
    const a = nodeIndex(v.node), b = nodeIndex(v.target);
    if (a === undefined || b === undefined || a === b) continue;
    p.moveTo(view.sx[a], view.sy[a]); p.lineTo(view.sx[b], view.sy[b]);
  }
  Object.assign(ctx, { lineWidth: 1, globalAlpha: 0.6 });
  for (const s of ["idle", "relocating"]) {
    ctx.strokeStyle = STATE_COLORS[s];
    ctx.stroke(paths[s]);
  }
  ctx.globalAlpha = 1;
}

// Returns the number of dots drawn (vehicles at unknown nodes are skipped).
function drawVehicles(ctx, vehicles) {
  const byState = new Map();
  let drawn = 0;
  for (const v of vehicles) {
    if (!v) continue;
    const k = nodeIndex(v.node);
    if (k === undefined) continue;
    const s = STATE_COLORS[v.state] ? v.state : "unknown";
    if (!byState.has(s)) byState.set(s, new Path2D());
    const p = byState.get(s), x = view.sx[k], y = view.sy[k];
    p.moveTo(x + 3.2, y); p.arc(x, y, 3.2, 0, 2 * Math.PI);
    drawn++;
  }
  Object.assign(ctx, { lineWidth: 1, strokeStyle: "rgba(255,255,255,0.95)" });
  for (const s of ["unknown", ...DRAW_ORDER]) {
    const p = byState.get(s);
    if (!p) continue;
    ctx.fillStyle = STATE_COLORS[s] || UNKNOWN_STATE_COLOR;
    ctx.stroke(p); // white ring first so neighbouring dots stay distinct
    ctx.fill(p);
  }
  return drawn;
}

// The plan as curved arrows between region centroids: each arrow bends to its
// own right, so i→j and j→i lie on opposite sides of the straight line.
function drawPlan(ctx, plan) {
  const transfers = plan && Array.isArray(plan.transfers) ? plan.transfers : [];
  const arrows = [];
  transfers.forEach((row, i) => arr(row).forEach((count, j) => {
    if (i !== j && isNum(count) && count >= 0.5 && view.centroids[i] && view.centroids[j]) arrows.push({ i, j, count });
  }));
  const labels = [];
  Object.assign(ctx, { fillStyle: PLAN_COLOR, strokeStyle: PLAN_COLOR, lineCap: "butt" });
  for (const a of arrows) {
    const [x0, y0] = view.centroids[a.i], [x1, y1] = view.centroids[a.j];
    const dx = x1 - x0, dy = y1 - y0, len = Math.hypot(dx, dy);
    if (len < 30) continue;
    const ux = dx / len, uy = dy / len, nx = -uy, ny = ux; // the normal flips with the direction
    const width = Math.min(1.5 + 1.3 * Math.sqrt(a.count), 12), head = 7 + width * 1.4;
    const bend = Math.min(0.18 * len, 70), gap = 14; // gap keeps clear of the centroid marker
    const sX = x0 + ux * gap + nx * gap * 0.6, sY = y0 + uy * gap + ny * gap * 0.6;
    const tX = x1 - ux * gap + nx * gap * 0.6, tY = y1 - uy * gap + ny * gap * 0.6;
    const cX = (sX + tX) / 2 + nx * bend, cY = (sY + tY) / 2 + ny * bend;
    // Tangent at the tip, to orient the head and end the shaft at its base.
    const tl = Math.hypot(tX - cX, tY - cY) || 1, tx = (tX - cX) / tl, ty = (tY - cY) / tl;
    const bX = tX - tx * head, bY = tY - ty * head;
    ctx.lineWidth = width;
    ctx.beginPath();
    ctx.moveTo(sX, sY); ctx.quadraticCurveTo(cX, cY, bX, bY);
    ctx.stroke();
    const hw = width / 2 + 4;
    ctx.beginPath();
    ctx.moveTo(tX, tY); ctx.lineTo(bX - ty * hw, bY + tx * hw); ctx.lineTo(bX + ty * hw, bY - tx * hw);
    ctx.fill();
    // Label at the curve's midpoint B(0.5).
    labels.push({ x: 0.25 * sX + 0.5 * cX + 0.25 * bX, y: 0.25 * sY + 0.5 * cY + 0.25 * bY, text: a.count.toFixed(1) });
  }
  // Labels after all shafts, so no arrow crosses a number.
  Object.assign(ctx, { font: "600 11px system-ui, sans-serif", textAlign: "center", textBaseline: "middle" });
  for (const l of labels) {
    const tw = ctx.measureText(l.text).width + 8;
    Object.assign(ctx, { fillStyle: "rgba(255,255,255,0.92)", strokeStyle: "rgba(33,45,60,0.5)", lineWidth: 1 });
    ctx.fillRect(l.x - tw / 2, l.y - 8, tw, 16);
    ctx.strokeRect(l.x - tw / 2, l.y - 8, tw, 16);
    ctx.fillStyle = "#1f2933";
    ctx.fillText(l.text, l.x, l.y + 0.5);
  }
}

// ---------------------------------------------------------------- charts

const CHART_PAD = { l: 34, r: 6, t: 6, b: 14 };

// Sizes and clears a chart canvas, records how many x points it draws, and
// draws the frame: y labels at min (0) and max, x labels at the first/last x.
function beginChart(canvas, xs, yMax, yFmt, xLabel) {
  const { ctx, w, h } = prepareCanvas(canvas);
  const n = xs.length, { l, r, t, b } = CHART_PAD;
  canvas.dataset.points = String(n);
  Object.assign(ctx, { strokeStyle: "#e3e6ea", lineWidth: 1 });
  ctx.beginPath();
  for (const f of [0, 0.5, 1]) {
    const y = Math.round(t + (h - t - b) * f) + 0.5;
    ctx.moveTo(l, y); ctx.lineTo(w - r, y);
  }
  ctx.stroke();
  Object.assign(ctx, { fillStyle: "#6b7785", font: "10px system-ui, sans-serif", textAlign: "right", textBaseline: "top" });
  ctx.fillText(yFmt(yMax), l - 4, t - 1);
  ctx.textBaseline = "bottom";
  ctx.fillText(yFmt(0), l - 4, h - b + 1);
  if (n) { ctx.textAlign = "left"; ctx.fillText(`${xLabel} ${xs[0]}`, l, h); }
  if (n > 1) { ctx.textAlign = "right"; ctx.fillText(String(xs[n - 1]), w - r, h); }
  return { ctx, n, pw: w - l - r, ph: h - t - b };
}

const maxOf = (lists) => lists.reduce((m, vals) => vals.reduce((mm, v) => (isNum(v) && v > mm ? v : mm), m), 0);

// Line chart of one or more series over shared xs; nulls leave gaps.
function drawLineChart(canvas, xs, lines, opt) {
  const yMax = opt.yMax ?? niceCeil(Math.max(maxOf(lines.map((l) => l.values)), opt.minTop || 1));
  const { ctx, n, pw, ph } = beginChart(canvas, xs, yMax, opt.yFmt || fmtAxis, "tick");
  // x by tick value (so uneven ticks stay honest), by index as a fallback.
  const numericX = n > 1 && xs.every(isNum) && xs[n - 1] > xs[0];
  const X = (i) => CHART_PAD.l + (numericX ? (xs[i] - xs[0]) / (xs[n - 1] - xs[0]) : n > 1 ? i / (n - 1) : 0.5) * pw;
  const Y = (v) => CHART_PAD.t + (1 - Math.min(Math.max(v, 0), yMax) / yMax) * ph;
  Object.assign(ctx, { lineWidth: 1.6, lineJoin: "round" });
  for (const { values: vals, color } of lines) {
    Object.assign(ctx, { strokeStyle: color, fillStyle: color });
    ctx.beginPath();
    let penDown = false;
    for (let i = 0; i < Math.min(n, vals.length); i++) {
      if (!isNum(vals[i])) { penDown = false; continue; }
      const x = X(i), y = Y(vals[i]);
      if (penDown) ctx.lineTo(x, y);
      else ctx.moveTo(x, y);
      // A lone point between gaps would be invisible as a line: mark it.
      if (!penDown && !isNum(vals[i + 1])) ctx.fillRect(x - 1.5, y - 1.5, 3, 3);
      penDown = true;
    }
    ctx.stroke();
  }
}

function drawBarChart(canvas, xs, values, color) {
  const yMax = niceCeil(Math.max(maxOf([values]), 1));
  const { ctx, n, pw, ph } = beginChart(canvas, xs, yMax, fmtAxis, "step");
  const slot = n ? pw / n : pw, bw = Math.max(1, slot * 0.72);
  ctx.fillStyle = color;
  for (let i = 0; i < n; i++) {
    const v = values[i];
    if (!isNum(v) || v <= 0) continue;
    const bh = (Math.min(v, yMax) / yMax) * ph;
    ctx.fillRect(CHART_PAD.l + i * slot + (slot - bw) / 2, CHART_PAD.t + ph - bh, bw, bh);
  }
}

function lastNumber(values) {
  for (let i = values.length - 1; i >= 0; i--) if (isNum(values[i])) return values[i];
  return null;
}

function setChartLegend(el, entries) {
  if (!changed(el, entries)) return;
  for (const e of entries) {
    const span = makeEl("span"), i = makeEl("i");
    i.style.background = e.color;
    span.append(i, e.label);
    el.append(span);
  }
  el.title = entries.map((e) => e.label).join(", "); // full list when it is cut off
}

const sumLatest = (lines) => lines.reduce((acc, l) => {
  const v = lastNumber(l.values);
  return v === null ? acc : (acc || 0) + v;
}, null);

function drawCharts(state) {
  const series = obj(state && state.series);
  const ticks = arr(series.tick);

  const answer = arr(series.answer_rate).map((v) => (isNum(v) ? v * 100 : null));
  drawLineChart(els["chart-answer-rate"], ticks, [{ values: answer, color: "#2e9e44" }], { yMax: 100, yFmt: (v) => `${v}%` });
  setText(els["latest-answer-rate"], fmtOr(lastNumber(answer), (v) => `${v.toFixed(1)} %`));

  const wait = arr(series.mean_wait_s);
  drawLineChart(els["chart-mean-wait"], ticks, [{ values: wait, color: "#e68a00" }], { yFmt: (v) => `${fmtAxis(v)}s`, minTop: 10 });
  setText(els["latest-mean-wait"], fmtOr(lastNumber(wait), (v) => `${v.toFixed(1)} s`));

  const empty = arr(series.empty_per_region).map((vals, r) => ({ values: arr(vals), color: regionColor(r), r }));
  drawLineChart(els["chart-empty"], ticks, empty, { minTop: 5 });
  setText(els["latest-empty"], fmtOr(sumLatest(empty), (v) => `Σ ${Math.round(v)}`));
  setChartLegend(els["legend-empty"], empty.map((e) => ({ color: e.color, label: `R${e.r} ${fmtOr(lastNumber(e.values), (v) => Math.round(v))}` })));

  const tps = obj(state && state.transfers_per_step);
  const totals = arr(tps.total);
  drawBarChart(els["chart-transfers"], arr(tps.step), totals, "#5b7fa8");
  setText(els["latest-transfers"], fmtOr(lastNumber(totals), (v) => v.toFixed(1)));

  const rejected = obj(series.rejected);
  const names = Object.keys(rejected).sort();
  const lines = names.map((name, k) => ({ values: arr(rejected[name]), color: REGION_PALETTE[k % REGION_PALETTE.length], name }));
  drawLineChart(els["chart-rejected"], ticks, lines, { minTop: 1 });
  setText(els["latest-rejected"], fmtOr(sumLatest(lines), (v) => String(Math.round(v * 10) / 10)));
  setChartLegend(els["legend-rejected"], lines.map((l) => ({ color: l.color, label: l.name })));
}

// ---------------------------------------------------------------- status panel

const PHASES = { warmup: "warm-up", "warm-up": "warm-up", warm_up: "warm-up", window: "window", waiting: "waiting" };

function applyStatus(s) {
  if (s.fleet) setText(els["fleet-name"], s.fleet);
  setText(els.tick, fmtOr(s.tick, String));
  setText(els["upper-step"], fmtOr(s.upper_step, String));
  const phase = typeof s.phase === "string" ? PHASES[s.phase.toLowerCase()] || s.phase : "—";
  setText(els.phase, phase);
  els.phase.className = `phase phase-${phase.replace(/[^a-z0-9]+/gi, "-")}`; // "no clock" too
  setText(els["sim-time"], fmtOr(s.sim_time_s, fmtClock));
  setText(els.epoch, fmtOr(s.epoch, String));

  const plan = s.last_plan && typeof s.last_plan === "object" ? s.last_plan : null;
  const status = plan ? String(plan.status ?? "?") : "no plan yet";
  setText(els["plan-status"], status);
  // solved is good, almost_solved usable; infeasible, time_limit and failed need a look.
  els["plan-status"].className = `plan-status ${!plan ? "" : status === "solved" ? "ok" : status === "almost_solved" ? "warn" : "bad"}`;
  setText(els["plan-solve-time"], plan ? fmtOr(plan.solve_time_ms, (v) => `${v.toFixed(1)} ms`) : "—");
  setText(els["plan-step"], plan ? fmtOr(plan.step, String) : "—");
  setText(els["plan-total"], plan ? fmtOr(plan.total, (v) => v.toFixed(1)) : "—");

  const counts = obj(s.counts_by_state);
  for (const st of Object.keys(STATE_COLORS)) setText(els[`count-${st.replace("_", "-")}`], fmtOr(counts[st], String, "0"));

  applyNodes(arr(s.nodes_alive));
  applyRejections(obj(s.rejections));

  const dash = obj(s.dashboard);
  let dashRejected = 0;
  for (const v of Object.values(obj(dash.rejected))) if (isNum(v)) dashRejected += v;
  setText(els["dashboard-rejected"], dashRejected);
  setText(els["dashboard-rss"], fmtBytes(dash.rss_bytes));
  setText(els["dashboard-clients"], fmtOr(dash.clients, String));
}

// One <li> per nodes_alive entry; an empty list shows a hint through CSS (:empty).
function applyNodes(list) {
  if (!changed(els.nodes, list)) return;
  for (const entry of list) {
    if (!entry) continue;
    const name = String(entry.node ?? `${entry.role}/${entry.id}`);
    const alive = entry.alive === true;
    const li = makeEl("li");
    li.dataset.node = name;
    li.dataset.alive = String(alive);
    if (!alive) li.classList.add("gone");
    const since = isNum(entry.changed_tick) ? ` since tick ${entry.changed_tick}` : "";
    li.textContent = `${name} — ${alive ? "alive" : "gone"}${since}`;
    els.nodes.append(li);
  }
}

// rejections: {node: {reason: count}}, flattened to one row per node and reason.
function applyRejections(rejections) {
  const rows = [];
  for (const node of Object.keys(rejections).sort()) {
    for (const [reason, count] of Object.entries(obj(rejections[node]))) rows.push([node, reason, count]);
  }
  if (!rows.length) rows.push(["", "none", ""]);
  if (!changed(els.rejections, rows)) return;
  for (const [node, reason, count] of rows) {
    const li = makeEl("li");
    li.append(makeEl("span", "", node ? `${node}: ${reason}` : reason), makeEl("span", "count", String(count)));
    els.rejections.append(li);
  }
}

// ---------------------------------------------------------------- render loop

// Coalesces redraws to one per animation frame. The timer is a fallback for
// when frames are not delivered (hidden tab, some headless setups); whichever
// fires first renders, the other finds nothing queued.
function scheduleRender() {
  if (renderQueued) return;
  renderQueued = true;
  requestAnimationFrame(renderOnce);
  setTimeout(renderOnce, 250);
}

function renderOnce() {
  if (!renderQueued) return;
  renderQueued = false;
  try { render(); } catch (err) {
    // A malformed message must not stop the dashboard; the next one redraws.
    console.warn("dashboard: render failed:", err);
  }
}

function render() {
  const s = latestState;
  if (s) applyStatus(s);
  const drawn = drawMap(s);
  if (city) setText(els["vehicle-count"], drawn);
  drawCharts(s);
  if (s) document.body.dataset.updates = String(receivedCount); // only once the DOM shows it
  if (city && s && document.body.dataset.ready !== "true") document.body.dataset.ready = "true";
}

// ---------------------------------------------------------------- event stream

let eventSource = null, sseRetryMs = 1000, everConnected = false;

function setConnection(kind) {
  const text = { live: "live", connecting: "connecting…", reconnecting: "reconnecting…" }[kind];
  setText(els.connection, text);
  els.connection.className = `conn conn-${kind}`;
}

function connectEvents() {
  setConnection(everConnected ? "reconnecting" : "connecting");
  const es = new EventSource("/events");
  eventSource = es;
  es.addEventListener("open", () => { everConnected = true; sseRetryMs = 1000; setConnection("live"); });
  es.addEventListener("state", (ev) => {
    let s;
    try { s = JSON.parse(ev.data); } catch (err) {
      console.warn("dashboard: unparsable state message:", err.message);
      return;
    }
    if (!s || typeof s !== "object") return;
    latestState = s;
    receivedCount++;
    // A message proves the stream is up even if "open" was missed.
    if (els.connection.textContent !== "live") setConnection("live");
    scheduleRender();
  });
  es.addEventListener("error", () => {
    if (es !== eventSource) return;
    if (es.readyState === EventSource.CLOSED) {
      // The browser gave up (e.g. an HTTP error status): reopen it ourselves, with backoff.
      es.close();
      setConnection("reconnecting");
      setTimeout(connectEvents, sseRetryMs);
      sseRetryMs = Math.min(sseRetryMs * 2, SSE_RETRY_MAX_MS);
    } else {
      // CONNECTING: the browser reconnects on its own.
      setConnection(everConnected ? "reconnecting" : "connecting");
    }
  });
}

// ---------------------------------------------------------------- start

function init() {
  document.querySelectorAll("[id]").forEach((el) => { els[el.id] = el; });
  window.addEventListener("resize", scheduleRender);
  loadCity();
  connectEvents();
  scheduleRender();
}

init();
