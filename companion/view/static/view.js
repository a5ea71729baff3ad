// companion view: the field log's records, followed over Server-Sent Events, drawn in the
// mission's local ENU metres (east right, north up). docs/view.md says what each part shows.
"use strict";

const SVG = "http://www.w3.org/2000/svg";
const $ = (id) => document.getElementById(id);

// Everything the page knows, rebuilt from the stream (a reconnect replays the whole log).
let S;
function reset() {
  S = {header: null, plan: null, measurements: [], readings: [], samples: [], rlo: Infinity,
       rhi: -Infinity, vehicle: null, track: [],
       primary: null, others: new Map(),
       series: [], threshold: null, pattern: null, phase: "survey", link: "-", battery: null, batteryPct: null,
       result: null, status: null, extent: null, dirty: true, finished: null, lastLineMs: Date.now()};
  window.viewStats = {applied: [], messages: 0};
}
reset();

function apply(m) {
  window.viewStats.messages += 1;
  if (m.kind !== "status") S.lastLineMs = Date.now();
  switch (m.kind) {
    case "header": S.header = m; break;
    case "plan": S.plan = m; S.extent = null; break;
    case "measurement":
      S.measurements.push(m);
      S.pendingApplied = S.pendingApplied || [];
      S.pendingApplied.push(m);
      break;
    case "reading":
      S.readings.push(m);
      if (m.kept && m.rssi_dbm !== null) {
        S.samples.push(m);
        S.rlo = Math.min(S.rlo, m.rssi_dbm); S.rhi = Math.max(S.rhi, m.rssi_dbm);
      }
      break;
    case "vehicle": vehicle(m); break;
    case "estimate": {
      const key = m.strategy + "/" + m.reference;
      if (m.primary) {
        S.primary = m;
        const at = S.measurements[m.measurement_index];
        S.series.push({d: at ? at.flight_distance_m : NaN, r95: m.radius95_m,
                       err: m.true_error_m, pred: m.predicted_error_m});
      } else {
        S.others.set(key, m);
      }
      break;
    }
    case "event": event(m); break;
    case "status": S.status = m; break;
  }
  S.dirty = true;
}

// The vehicle's status records: the newest is the marker; the track keeps a point a metre or
// more from the one before (a hovering vehicle adds nothing).
function vehicle(m) {
  S.vehicle = m;
  const last = S.track[S.track.length - 1];
  if (!last || Math.hypot(m.east_m - last[0], m.north_m - last[1]) >= 1) S.track.push([m.east_m, m.north_m]);
  S.link = m.link;
  if (m.battery_pct !== null && m.battery_pct !== undefined) S.batteryPct = m.battery_pct;
}

function event(m) {
  const d = m.detail || {};
  switch (m.name) {
    case "threshold_reached": S.threshold = d; break;
    case "search_replanned": S.pattern = d.waypoints_enu_m || null; S.phase = "pattern"; break;
    case "search_fallback": S.phase = "fallback"; break;
    case "link_lost": S.link = "lost"; break;
    case "link_regained": case "connected": S.link = "ok"; break;
    case "battery_low": S.battery = d.remaining_pct; break;
    case "survey_complete": S.phase = "complete (" + (d.search || "survey") + ")"; S.finished = "finished"; break;
    case "result": S.result = d; break;
    case "stopped": S.finished = "stopped"; break;
    case "error": S.finished = "ended with an error"; break;
  }
}

// ---- drawing helpers (metres: x = east, y = -north) ----
function el(name, attrs, parent) {
  const e = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  if (parent) parent.appendChild(e);
  return e;
}
function clear(id) { const g = $(id); while (g.firstChild) g.removeChild(g.firstChild); return g; }
function pts(list) { return list.map((p) => p[0].toFixed(2) + "," + (-p[1]).toFixed(2)).join(" "); }

function extent() {
  if (S.extent) return S.extent;
  const xy = [];
  if (S.plan) { xy.push(...S.plan.survey_enu_m, ...S.plan.waypoints_enu_m); }
  for (const m of S.measurements) xy.push([m.east_m, m.north_m]);
  if (!xy.length) return null;
  let [x0, x1, y0, y1] = [Infinity, -Infinity, Infinity, -Infinity];
  for (const [x, y] of xy) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
  const pad = 0.12 * Math.max(x1 - x0, y1 - y0, 50);
  S.extent = {x0: x0 - pad, x1: x1 + pad, y0: y0 - pad, y1: y1 + pad};
  S.extent.size = Math.max(S.extent.x1 - S.extent.x0, S.extent.y1 - S.extent.y0);
  return S.extent;
}

// RSSI colour: blue (weak) to yellow (strong) over the readings seen so far.
function rssiColour(v, lo, hi) {
  const t = hi > lo ? Math.min(1, Math.max(0, (v - lo) / (hi - lo))) : 0.5;
  const stops = [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]];
  const f = t * (stops.length - 1), i = Math.min(stops.length - 2, Math.floor(f)), u = f - i;
  const c = stops[i].map((a, k) => Math.round(a + u * (stops[i + 1][k] - a)));
  return "rgb(" + c.join(",") + ")";
}

function niceLength(target) {
  const p = Math.pow(10, Math.floor(Math.log10(target)));
  for (const k of [5, 2, 1]) if (k * p <= target) return k * p;
  return p;
}

// ---- map tiles (--tiles): Web Mercator XYZ tiles placed in the ENU frame by the plan's
// linear map at the origin (metres per degree of longitude and latitude) ----
let TILES = null;  // the tile URL template, or null: no tiles (the default)
let tileKey = null, tileErrors = 0;
const WORLD_M = 40075016.686;  // the equator, metres: a zoom-0 tile's width
const MAX_TILES = 64;
const tileX = (lon, z) => (lon + 180) / 360 * 2 ** z;
const tileY = (lat, z) => { const r = lat * Math.PI / 180; return (1 - Math.log(Math.tan(r) + 1 / Math.cos(r)) / Math.PI) / 2 * 2 ** z; };
const tileLon = (x, z) => x / 2 ** z * 360 - 180;
const tileLat = (y, z) => Math.atan(Math.sinh(Math.PI * (1 - 2 * y / 2 ** z))) * 180 / Math.PI;

function drawTiles(ex) {
  const plan = S.plan;
  if (!TILES || !plan || !plan.metres_per_deg) return;
  const [lat0, lon0] = plan.origin_deg, [ke, kn] = plan.metres_per_deg;
  const east = (lon) => (lon - lon0) * ke, north = (lat) => (lat - lat0) * kn;
  const map = $("map");
  const mPerPx = Math.max((ex.x1 - ex.x0) / (map.clientWidth || 800), (ex.y1 - ex.y0) / (map.clientHeight || 600));
  const z = Math.max(0, Math.min(19, Math.round(Math.log2(WORLD_M * Math.cos(lat0 * Math.PI / 180) / (256 * mPerPx)))));
  const xa = Math.floor(tileX(lon0 + ex.x0 / ke, z)), xb = Math.floor(tileX(lon0 + ex.x1 / ke, z));
  const ya = Math.floor(tileY(lat0 + ex.y1 / kn, z)), yb = Math.floor(tileY(lat0 + ex.y0 / kn, z));
  const key = [z, xa, xb, ya, yb].join("/");
  if (key === tileKey) return;  // the same tiles: not fetched again
  tileKey = key;
  const g = clear("layer-tiles");
  if ((xb - xa + 1) * (yb - ya + 1) > MAX_TILES) return;
  for (let x = xa; x <= xb; x++) {
    for (let y = ya; y <= yb; y++) {
      const left = east(tileLon(x, z)), top = north(tileLat(y, z));
      const url = TILES.replace("{z}", z).replace("{x}", x).replace("{y}", y);
      const img = el("image", {class: "tile", "data-tile": `${z}/${x}/${y}`, href: url, x: left, y: -top,
                               width: east(tileLon(x + 1, z)) - left, height: top - north(tileLat(y + 1, z)), preserveAspectRatio: "none"}, g);
      img.addEventListener("error", () => { img.remove(); tileErrors += 1; drawCredit(); });
    }
  }
  drawCredit();
}

function drawCredit() {
  let host = TILES;
  try { host = new URL(TILES.replace(/[{}]/g, "")).host; } catch (e) { /* shown whole */ }
  $("tile-credit").textContent = "map tiles: " + host + (tileErrors ? ` (${tileErrors} failed to load)` : "");
}

fetch("/config.json").then((r) => r.json()).then((c) => { TILES = c.tiles || null; S.dirty = true; schedule(); }).catch(() => {});

function drawMap() {
  const ex = extent();
  const map = $("map");
  if (!ex) return;
  map.setAttribute("viewBox", [ex.x0, -ex.y1, ex.x1 - ex.x0, ex.y1 - ex.y0].join(" "));
  const u = ex.size / 200;  // one drawing unit: marker sizes scale with the view
  drawTiles(ex);
  if (S.plan) {
    const survey = clear("layer-survey");
    if (S.plan.survey_enu_m.length) el("polygon", {points: pts(S.plan.survey_enu_m), fill: "#f2f6ee", "fill-opacity": TILES ? 0.25 : 1, stroke: "#8a9a7b", "stroke-width": u * 0.4}, survey);
    const plan = clear("layer-plan");
    el("polyline", {points: pts(S.plan.waypoints_enu_m), fill: "none", stroke: "#c9c9c9", "stroke-width": u * 0.3, "stroke-dasharray": u + "," + u}, plan);
    for (const [x, y] of S.plan.waypoints_enu_m) el("circle", {cx: x, cy: -y, r: u * 0.5, fill: "#b5b5b5"}, plan);
    const truth = clear("layer-truth");
    if (S.plan.true_target_enu_m) {
      const [x, y] = S.plan.true_target_enu_m;
      el("path", {id: "true-target", d: `M${x - 2 * u},${-y - 2 * u}L${x + 2 * u},${-y + 2 * u}M${x - 2 * u},${-y + 2 * u}L${x + 2 * u},${-y - 2 * u}`, stroke: "#222", "stroke-width": u * 0.5}, truth);
    }
  }
  const pattern = clear("layer-pattern");
  if (S.pattern) {
    el("polyline", {id: "search-pattern", points: pts(S.pattern.map((p) => [p[0], p[1]])), fill: "none", stroke: "#d9822b", "stroke-width": u * 0.6}, pattern);
  }
  // the flown track: through the vehicle's status records, or in a log without them through
  // every logged position (measurements, and readings when sampling)
  const track = clear("layer-track");
  const path = S.track.length ? S.track : (S.readings.length ? S.readings : S.measurements).map((m) => [m.east_m, m.north_m]);
  if (path.length > 1) el("polyline", {id: "track", points: pts(path), fill: "none", stroke: "#2b6cb0", "stroke-width": u * 0.5}, track);
  // one colour scale: over the readings when sampling continuously, else the measurements
  const values = S.measurements.map((m) => m.rssi_dbm);
  const [lo, hi] = S.samples.length ? [S.rlo, S.rhi] : [Math.min(...values), Math.max(...values)];
  drawSamples(u, lo, hi);
  const readings = clear("layer-readings");
  for (const m of S.measurements) {
    el("circle", {class: "reading", cx: m.east_m, cy: -m.north_m, r: u * 1.3, fill: rssiColour(m.rssi_dbm, lo, hi), stroke: "#333", "stroke-width": u * 0.15}, readings);
  }
  $("legend-rssi").textContent = values.length || S.samples.length ? `RSSI ${lo.toFixed(1)} dBm (dark) to ${hi.toFixed(1)} dBm (yellow)` + (S.samples.length ? `: ${S.samples.length} readings (small), ${values.length} bins (large)` : "") : "no readings yet";
  drawLegend();
  // vehicle: its newest status, pointing along its heading; in a log without status records
  // the newest logged position, pointing along its course from the one before
  const vehicle = clear("layer-vehicle");
  if (path.length) {
    let [x, y] = path[path.length - 1];
    let heading = 0;
    const v = S.vehicle;
    if (v) { [x, y] = [v.east_m, v.north_m]; }
    if (v && v.heading_deg !== null) { heading = v.heading_deg; } else {
      for (let i = path.length - 2; i >= 0; i--) {
        const dx = x - path[i][0], dy = y - path[i][1];
        if (Math.hypot(dx, dy) > 0.5) { heading = Math.atan2(dx, dy) * 180 / Math.PI; break; }
      }
    }
    el("path", {id: "vehicle", d: `M0,${-3 * u}L${2 * u},${2 * u}L0,${u}L${-2 * u},${2 * u}Z`, transform: `translate(${x},${-y}) rotate(${heading})`, "data-heading": heading.toFixed(1), fill: "#1a365d"}, vehicle);
  }
  const others = clear("layer-others");
  if ($("toggle-others").checked) {
    for (const [key, m] of S.others) {
      if (m.east_m === null) continue;
      const c = el("circle", {class: "other-estimate", cx: m.east_m, cy: -m.north_m, r: u * 0.9, fill: "none", stroke: "#805ad5", "stroke-width": u * 0.3}, others);
      el("title", {}, c).textContent = key;
    }
  }
  const est = clear("layer-estimate");
  const p = S.primary;
  if (p && p.east_m !== null) {
    const e = p.ellipse_95;
    if (e) {
      el("ellipse", {id: "estimate-ellipse", cx: p.east_m, cy: -p.north_m, rx: Math.max(e.semi_minor_m, u * 0.2), ry: Math.max(e.semi_major_m, u * 0.2),
                     transform: `rotate(${e.major_bearing_deg} ${p.east_m} ${-p.north_m})`, fill: "rgba(229,62,62,.12)", stroke: "#e53e3e", "stroke-width": u * 0.4}, est);
    }
    el("circle", {id: "estimate-marker", cx: p.east_m, cy: -p.north_m, r: u * 1.6, fill: "#e53e3e", stroke: "#fff", "stroke-width": u * 0.4}, est);
  }
  drawFurniture(ex, u);
}

// What each symbol on the map is: the ones drawn now (the true emitter only in a rehearsal, the
// search pattern once re-planned, the other strategies when shown).
const LEGEND = [
  ["survey", () => S.plan, '<rect x="1" y="1" width="16" height="10" fill="#f2f6ee" stroke="#8a9a7b"/>', "survey area"],
  ["plan", () => S.plan, '<line x1="1" y1="6" x2="17" y2="6" stroke="#b5b5b5" stroke-dasharray="3,2"/><circle cx="9" cy="6" r="2" fill="#b5b5b5"/>', "planned waypoints"],
  ["track", () => S.track.length || S.measurements.length, '<line x1="1" y1="6" x2="17" y2="6" stroke="#2b6cb0" stroke-width="2"/>', "flown track"],
  ["reading", () => S.measurements.length, '<circle cx="9" cy="6" r="4" fill="rgb(33,145,140)" stroke="#333"/>', "measurement, coloured by RSSI"],
  ["vehicle", () => S.track.length || S.measurements.length, '<path d="M9,1L13,11L9,9L5,11Z" fill="#1a365d"/>', "vehicle"],
  ["estimate", () => S.primary && S.primary.east_m !== null, '<ellipse cx="9" cy="6" rx="8" ry="5" fill="rgba(229,62,62,.12)" stroke="#e53e3e"/><circle cx="9" cy="6" r="2.5" fill="#e53e3e"/>', "estimate and its 95 % ellipse"],
  ["truth", () => S.plan && S.plan.true_target_enu_m, '<path d="M5,2L13,10M5,10L13,2" stroke="#222" stroke-width="1.5"/>', "true emitter (simulated radio)"],
  ["pattern", () => S.pattern, '<line x1="1" y1="6" x2="17" y2="6" stroke="#d9822b" stroke-width="2"/>', "active search pattern"],
  ["others", () => $("toggle-others").checked && S.others.size, '<circle cx="9" cy="6" r="3.5" fill="none" stroke="#805ad5" stroke-width="1.5"/>', "other strategies' estimates"],
];
function drawLegend() {
  const shown = LEGEND.filter(([, when]) => when());
  const key = shown.map(([name]) => name).join(",");
  const g = $("legend-symbols");
  if (g.dataset.key === key) return;
  g.dataset.key = key;
  g.innerHTML = shown.map(([name, , swatch, label]) =>
    `<div data-legend="${name}"><svg viewBox="0 0 18 12">${swatch}</svg>${label}</div>`).join("");
}

// Continuous sampling's readings, every kept one a small dot: drawn incrementally (a flight
// has ~18,000), recoloured only when the colour scale or the drawing unit changes.
let samplesDrawn = null;  // what the layer holds: {samples, n, lo, hi, u}
function drawSamples(u, lo, hi) {
  const g = $("layer-samples");
  if (!samplesDrawn || samplesDrawn.samples !== S.samples) {  // a new stream: start again
    clear("layer-samples");
    samplesDrawn = {samples: S.samples, n: 0, lo: lo, hi: hi, u: u};
  }
  const d = samplesDrawn;
  if (d.lo !== lo || d.hi !== hi || d.u !== u) {
    for (let i = 0; i < d.n; i++) {
      g.children[i].setAttribute("fill", rssiColour(S.samples[i].rssi_dbm, lo, hi));
      g.children[i].setAttribute("r", u * 0.45);
    }
    Object.assign(d, {lo: lo, hi: hi, u: u});
  }
  for (; d.n < S.samples.length; d.n++) {
    const m = S.samples[d.n];
    el("circle", {class: "sample", cx: m.east_m.toFixed(2), cy: (-m.north_m).toFixed(2), r: u * 0.45, fill: rssiColour(m.rssi_dbm, lo, hi)}, g);
  }
}

function drawFurniture(ex, u) {
  const g = clear("layer-furniture");
  const len = niceLength((ex.x1 - ex.x0) / 5);
  const x = ex.x0 + 4 * u, y = -ex.y0 - 5 * u;
  el("path", {id: "scale-bar", d: `M${x},${y - u}V${y}H${x + len}V${y - u}`, fill: "none", stroke: "#000", "stroke-width": u * 0.4}, g);
  el("text", {x: x, y: y - 1.6 * u, "font-size": 3.2 * u}, g).textContent = len + " m";
  const nx = ex.x1 - 6 * u, ny = -ex.y1 + 4 * u;
  el("path", {id: "north-arrow", d: `M${nx},${ny}L${nx + 2 * u},${ny + 6 * u}L${nx},${ny + 4.5 * u}L${nx - 2 * u},${ny + 6 * u}Z`, fill: "#000"}, g);
  el("text", {x: nx - 1.2 * u, y: ny + 10 * u, "font-size": 3.6 * u}, g).textContent = "N";
}

// A chart label in metres: two significant figures, never an exponent (120 m, not 1.2e+2 m).
function metres(v) { return (v >= 100 ? v.toFixed(0) : String(Number(v.toPrecision(2)))) + " m"; }

function drawChart() {
  const g = $("chart");
  while (g.firstChild) g.removeChild(g.firstChild);
  const L = 40, R = 390, T = 10, B = 190;
  const rows = S.series.filter((s) => isFinite(s.d));
  el("rect", {x: L, y: T, width: R - L, height: B - T, fill: "#fff", stroke: "#999"}, g);
  if (!rows.length) return;
  const dmax = Math.max(...rows.map((s) => s.d), 1);
  const ys = rows.flatMap((s) => [s.r95, s.err]).filter((v) => v !== null && v > 0);
  const theta = S.plan ? S.plan.threshold_m : null;
  if (theta) ys.push(theta);
  const lo = Math.max(0.1, Math.min(...ys)), hi = Math.max(...ys, lo * 10);
  const X = (d) => L + (R - L) * d / dmax;
  const Y = (v) => B - (B - T) * (Math.log10(Math.max(v, lo)) - Math.log10(lo)) / (Math.log10(hi) - Math.log10(lo));
  const line = (key, colour, id, dash) => {
    const p = rows.filter((s) => s[key] !== null && s[key] > 0).map((s) => X(s.d).toFixed(1) + "," + Y(s[key]).toFixed(1));
    if (p.length) el("polyline", {id: id, points: p.join(" "), fill: "none", stroke: colour, "stroke-width": 1.5, "stroke-dasharray": dash}, g);
  };
  if (theta) el("line", {x1: L, x2: R, y1: Y(theta), y2: Y(theta), stroke: "#999", "stroke-dasharray": "2,3"}, g);
  line("r95", "#e53e3e", "chart-r95", "");
  line("err", "#2b6cb0", "chart-error", "5,3");
  if (S.threshold) {
    const x = X(S.threshold.flight_distance_m);
    el("line", {id: "chart-threshold", x1: x, x2: x, y1: T, y2: B, stroke: "#38a169"}, g);
  }
  const text = (x, y, s, anchor) => { el("text", {x: x, y: y, "font-size": 10, "text-anchor": anchor || "start"}, g).textContent = s; };
  text(L - 3, B, metres(lo), "end");
  text(L - 3, T + 8, metres(hi), "end");
  text(R, B + 12, dmax.toFixed(0) + " m flown", "end");
  text(L, B + 26, "red: 95 % radius; blue dashed: true error (simulated)" + (theta ? "; grey: theta" : ""));
}

function drawFacts() {
  const n = S.measurements.length;
  if (S.plan && S.plan.name) { $("title").textContent = "companion view: " + S.plan.name; }
  $("count-measurements").textContent = String(n);
  $("count-readings").textContent = String(S.readings.length);
  $("row-readings").hidden = S.readings.length === 0;  // waypoint readings only: no row
  $("flown").textContent = n ? S.measurements[n - 1].flight_distance_m.toFixed(0) + " m" : "-";
  const p = S.primary;
  $("primary").textContent = !p ? "no fix yet" : (p.strategy + "/" + p.reference + " " +
    (p.east_m === null ? "no fix yet" : `(${p.east_m.toFixed(1)}, ${p.north_m.toFixed(1)}) m, ${p.lat_deg.toFixed(5)}, ${p.lon_deg.toFixed(5)}`));
  $("mgrs").textContent = p && p.mgrs ? p.mgrs : "-";
  const bounded = p && p.radius95_m !== null && p.radius95_m !== undefined;
  const region = p && p.region && p.region !== "bounded" ? `${p.region}, towards ${p.towards}` : "";
  $("radius").textContent = bounded
    ? `${p.radius95_m.toFixed(1)} m (${p.predicted_by})` + (p.crlb_m ? `, CRLB floor ${p.crlb_m.toFixed(1)} m` : "") + (region ? `; ${region}` : "")
    : (region ? `not bounded: ${region}` : "-");
  $("threshold").textContent = S.threshold
    ? `reached at measurement ${S.threshold.measurement_index + 1} (${S.threshold.flight_distance_m.toFixed(0)} m flown, ${S.threshold.source})` : "not reached";
  $("phase").textContent = S.phase;
  $("link").textContent = S.link;
  $("link").className = S.link === "lost" ? "bad" : "";
  const pct = S.batteryPct !== null ? S.batteryPct : S.battery;
  $("battery").textContent = (pct === null ? "not reported" : `${Number(pct).toFixed(0)} %`) + (S.battery === null ? "" : " (low)");
  $("battery").className = S.battery === null ? "" : "bad";
  const v = S.vehicle;
  $("vehicle-state").textContent = !v ? "-" : `(${v.east_m.toFixed(0)}, ${v.north_m.toFixed(0)}) m, ${v.up_m.toFixed(0)} m up` +
    (v.heading_deg === null ? "" : `, heading ${v.heading_deg.toFixed(0).padStart(3, "0")}`) +
    (v.ground_speed_m_s === null ? "" : `, ${v.ground_speed_m_s.toFixed(1)} m/s`) + (v.flight_mode ? `, ${v.flight_mode}` : "");
  const st = S.status;
  if (st) {
    $("log-lines").textContent = `${st.lines} lines` + (st.exists ? "" : " (waiting for the log)") + (st.partial ? ", last line still being written" : "");
    $("damaged").textContent = String(st.damaged) + (st.damaged ? " (line " + st.damaged_lines.join(", ") + ")" : "");
    $("damaged").className = st.damaged ? "bad" : "";
  }
  $("result").textContent = S.result ? S.result.text : "";
}

function render() {
  scheduled = false;
  if (!S.dirty) return;
  S.dirty = false;
  drawMap();
  drawChart();
  drawFacts();
  showState();  // after the picture: "finished" is never shown over a picture not yet drawn
  // when each measurement reached the screen (epoch ms), for benchmarks/view_latency.py
  const now = Date.now();
  for (const m of S.pendingApplied || []) window.viewStats.applied.push({line: m.line, t_utc: m.t_utc, applied_ms: now});
  S.pendingApplied = [];
}

let scheduled = false;
function schedule() { if (!scheduled) { scheduled = true; setTimeout(render, 10); } }

// The log's state in the header: live (lines arriving), stalled (none for STALL_MS, the flight
// not finished), finished (its end event read); when the server goes away after the end (fly
// --serve exits with the flight) the final picture stays, and the page stops reconnecting.
const STALL_MS = 30000;
let connected = false;
function showState() {
  const c = $("connection");
  if (S.finished) {
    c.textContent = S.finished + (connected ? "" : "; the server has stopped (the picture is final)");
    c.className = "ok";
  } else if (!connected) {
    c.textContent = "reconnecting"; c.className = "bad";
  } else if (Date.now() - S.lastLineMs > STALL_MS) {
    c.textContent = `stalled: no new line for ${Math.round((Date.now() - S.lastLineMs) / 1000)} s`; c.className = "stalled";
  } else {
    c.textContent = "live"; c.className = "ok";
  }
}
setInterval(showState, 1000);

const source = new EventSource("/events");
source.onopen = () => { reset(); connected = true; showState(); };
source.onerror = () => {
  connected = false;
  if (S.finished) source.close();  // the flight is over: hold its final picture
  showState();
};
source.onmessage = (e) => { apply(JSON.parse(e.data)); schedule(); };
$("toggle-others").addEventListener("change", () => { S.dirty = true; schedule(); });
