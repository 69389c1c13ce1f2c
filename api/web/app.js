// evplan dispatch page: pick a stored network and vehicle, click origin, destination (and via
// stops when the service takes them), plan, and see the route, the charging stops and the
// battery along the way. The job lives in the URL, so a link reproduces the view.
// Everything comes from this service (/v1/...); nothing is fetched from elsewhere.

import { esc, lineChart } from "./charts.js";
import { MapView } from "./map.js";

const $ = (id) => document.getElementById(id);

const state = {
  viaSupported: false,
  network: null, // the stored NetworkSpec
  networkId: null,
  vehicle: null, // the stored Vehicle
  vehicleId: null,
  origin: null,
  destination: null,
  via: [],
  result: null, // last GeoJSON answer
  trace: null,
};

class ApiError extends Error {
  constructor(status, body) {
    super(messageOf(status, body));
    this.status = status;
  }
}

function messageOf(status, body) {
  if (body && Array.isArray(body.detail)) {
    return body.detail
      .map((d) => {
        const loc = (d.loc || []).filter((p) => p !== "body").join(".");
        return loc ? `${loc}: ${d.msg}` : d.msg;
      })
      .join("\n");
  }
  return `the service answered HTTP ${status}`;
}

async function call(url, options = {}) {
  const r = await fetch(url, options);
  let body = null;
  try {
    body = await r.json();
  } catch {
    body = null;
  }
  if (!r.ok) throw new ApiError(r.status, body);
  return body;
}

function status(text) {
  $("status").textContent = text;
}

function showError(err) {
  const box = $("error");
  if (!err) {
    box.hidden = true;
    box.textContent = "";
    return;
  }
  box.hidden = false;
  box.textContent = err instanceof Error ? err.message : String(err);
}

const kwh = (wh) => (wh / 1000).toFixed(wh < 10000 ? 2 : 1);
const pct = (soc) => `${(soc * 100).toFixed(1)} %`;
function minutes(s) {
  if (s < 60) return `${s.toFixed(0)} s`;
  const m = s / 60;
  return m < 90 ? `${m.toFixed(1)} min` : `${Math.floor(m / 60)} h ${Math.round(m % 60)} min`;
}

// ------------------------------------------------------------------------------------------
// the URL: the job, so that a link reproduces it
// ------------------------------------------------------------------------------------------
function readUrl() {
  const q = new URLSearchParams(location.search);
  const num = (k) => {
    const v = q.get(k);
    return v == null || v === "" ? null : Number(v);
  };
  return {
    network: q.get("network"),
    vehicle: q.get("vehicle"),
    origin: q.get("origin"),
    destination: q.get("destination"),
    via: (q.get("via") || "").split(",").filter(Boolean),
    soc: num("soc"),
    soc_min: num("soc_min"),
    capacity_wh: num("capacity_wh"),
    payload: num("payload"),
    objective: q.get("objective"),
  };
}

function writeUrl() {
  const q = new URLSearchParams();
  if (state.networkId) q.set("network", state.networkId);
  if (state.vehicleId) q.set("vehicle", state.vehicleId);
  if (state.origin) q.set("origin", state.origin);
  if (state.destination) q.set("destination", state.destination);
  if (state.viaSupported && state.via.length) q.set("via", state.via.join(","));
  const b = batteryFromForm(false);
  if (b.soc_initial != null) q.set("soc", String(round(b.soc_initial, 4)));
  const own = state.vehicle && state.vehicle.battery;
  if (b.soc_min != null && (!own || Math.abs(own.soc_min - b.soc_min) > 1e-9)) q.set("soc_min", String(round(b.soc_min, 4)));
  if (b.capacity_wh != null && (!own || Math.abs(own.capacity_wh - b.capacity_wh) > 1e-6)) q.set("capacity_wh", String(round(b.capacity_wh, 1)));
  const payload = Number($("payload").value || 0);
  q.set("payload", String(payload));
  const objective = document.querySelector("input[name=objective]:checked").value;
  if (objective !== "time") q.set("objective", objective);
  const url = `${location.pathname}?${q.toString().replaceAll("%2C", ",")}`;
  history.replaceState(null, "", url);
  $("share").value = location.href;
}

function round(v, digits) {
  const f = 10 ** digits;
  return Math.round(v * f) / f;
}

// ------------------------------------------------------------------------------------------
// the form
// ------------------------------------------------------------------------------------------
function batteryFromForm(strict = true) {
  const get = (id) => ($(id).value === "" ? null : Number($(id).value));
  const soc = get("soc");
  const socMin = get("soc-min");
  const cap = get("capacity");
  const own = (state.vehicle && state.vehicle.battery) || {};
  const b = {
    capacity_wh: cap == null ? null : cap * 1000,
    soc_initial: soc == null ? null : soc / 100,
    soc_min: socMin == null ? null : socMin / 100,
    soc_max: own.soc_max ?? 1.0,
  };
  if (strict) {
    if (b.capacity_wh == null) throw new Error("capacity: enter the battery capacity [kWh]");
    if (b.soc_initial == null) throw new Error("battery SoC: enter the state of charge at the start [%]");
    if (b.soc_min == null) throw new Error("reserve: enter the reserve SoC [%]");
  }
  return b;
}

function fillBattery(url) {
  const own = (state.vehicle && state.vehicle.battery) || null;
  const soc = url && url.soc != null ? url.soc : own ? own.soc_initial : null;
  const socMin = url && url.soc_min != null ? url.soc_min : own ? own.soc_min : null;
  const cap = url && url.capacity_wh != null ? url.capacity_wh : own ? own.capacity_wh : null;
  $("soc").value = soc == null ? "" : round(soc * 100, 2);
  $("soc-min").value = socMin == null ? "" : round(socMin * 100, 2);
  $("capacity").value = cap == null ? "" : round(cap / 1000, 3);
}

function setMarks() {
  $("origin").value = state.origin || "";
  $("destination").value = state.destination || "";
  $("via-list").innerHTML = state.via.map((v, i) => `<span class="chip">${i + 1}. ${esc(v)}</span>`).join("");
  map.setMarks({ origin: state.origin, destination: state.destination, via: state.via });
}

function pickMode() {
  return document.querySelector("input[name=pick]:checked").value;
}

function setPickMode(mode) {
  document.querySelector(`input[name=pick][value=${mode}]`).checked = true;
}

function onPick(id) {
  const mode = pickMode();
  if (mode === "origin") {
    state.origin = id;
    setPickMode("destination");
  } else if (mode === "destination") {
    state.destination = id;
  } else {
    const i = state.via.indexOf(id);
    if (i >= 0) state.via.splice(i, 1);
    else state.via.push(id);
  }
  setMarks();
  writeUrl();
}

// ------------------------------------------------------------------------------------------
// loading
// ------------------------------------------------------------------------------------------
async function loadLists() {
  const [nets, vehs] = await Promise.all([call("/v1/networks?limit=1000"), call("/v1/vehicles?limit=1000")]);
  $("network").innerHTML = nets.items.map((n) => `<option value="${esc(n.id)}">${esc(n.id)} (${n.nodes} nodes, ${n.chargers} chargers)</option>`).join("");
  $("vehicle").innerHTML = vehs.items.map((v) => `<option value="${esc(v.id)}">${esc(v.id)}</option>`).join("");
  return { nets: nets.items, vehs: vehs.items };
}

async function loadNetwork(id) {
  const doc = await call(`/v1/networks/${encodeURIComponent(id)}`);
  state.network = doc.network;
  state.networkId = id;
  $("network").value = id;
  $("node-ids").innerHTML = doc.network.nodes.map((n) => `<option value="${esc(n.id)}">`).join("");
  map.setNetwork(doc.network);
  clearResult();
}

async function loadVehicle(id) {
  const doc = await call(`/v1/vehicles/${encodeURIComponent(id)}`);
  state.vehicle = doc.vehicle;
  state.vehicleId = id;
  $("vehicle").value = id;
  const terrains = Object.keys(doc.vehicle.Kt || {});
  $("trace-terrain").innerHTML = terrains.map((t) => `<option value="${esc(t)}">${esc(t)}</option>`).join("");
}

async function detectVia() {
  try {
    const api = await call("/openapi.json");
    const req = api.components && api.components.schemas && api.components.schemas.RouteRequest;
    return Boolean(req && req.properties && req.properties.via);
  } catch {
    return false;
  }
}

// ------------------------------------------------------------------------------------------
// planning
// ------------------------------------------------------------------------------------------
function clearResult() {
  state.result = null;
  $("result").hidden = true;
  $("charts").hidden = true;
  map.setRoute(null);
}

async function plan() {
  showError(null);
  state.origin = $("origin").value.trim() || null;
  state.destination = $("destination").value.trim() || null;
  setMarks();
  writeUrl();
  let body;
  try {
    if (!state.networkId) throw new Error("network: no stored network to plan on");
    if (!state.vehicleId) throw new Error("vehicle: no stored vehicle to plan for");
    if (!state.origin) throw new Error("origin: click a node on the map or type its id");
    if (!state.destination) throw new Error("destination: click a node on the map or type its id");
    const known = new Set(state.network.nodes.map((n) => n.id));
    for (const [field, id] of [["origin", state.origin], ["destination", state.destination], ...state.via.map((v, i) => [`via[${i}]`, v])]) {
      if (!known.has(id)) throw new Error(`${field}: no node ${JSON.stringify(id)} in network ${state.networkId}`);
    }
    body = {
      network_id: state.networkId,
      vehicle_id: state.vehicleId,
      battery: batteryFromForm(true),
      origin: state.origin,
      destination: state.destination,
      objective: document.querySelector("input[name=objective]:checked").value,
      payload_kg: Number($("payload").value || 0),
    };
    if (state.viaSupported && state.via.length) body.via = [...state.via];
  } catch (err) {
    showError(err);
    return;
  }
  status("planning…");
  $("plan").disabled = true;
  try {
    const answer = await call("/v1/routes?format=geojson", {
      method: "POST",
      headers: { "Content-Type": "application/json", Accept: "application/geo+json" },
      body: JSON.stringify(body),
    });
    state.result = answer;
    showAnswer(answer);
    status(answer.properties.answer.feasible ? "route planned" : "no feasible route");
  } catch (err) {
    clearResult();
    showError(err);
    status("the request was refused");
  } finally {
    $("plan").disabled = false;
  }
}

function showAnswer(fc) {
  const a = fc.properties.answer;
  const feats = fc.features;
  const route = feats.find((f) => f.properties.kind === "route");
  const edges = feats.filter((f) => f.properties.kind === "edge").map((f) => f.properties);
  const stops = feats.filter((f) => f.properties.kind === "charging_stop").map((f) => f.properties);
  $("result").hidden = false;
  const bad = $("infeasible");
  const dl = $("summary");
  const tbody = document.querySelector("#stops tbody");
  if (!a.feasible) {
    bad.hidden = false;
    let text = `<strong>No feasible route.</strong>\n${esc(a.reason || "")}`;
    if (a.extra_start_energy_wh != null) {
      const cap = fc.properties.capacity_wh;
      const start = fc.properties.soc_initial + a.extra_start_energy_wh / cap;
      text += `\nNeeds ${kwh(a.extra_start_energy_wh)} kWh more at the start (${((a.extra_start_energy_wh / cap) * 100).toFixed(1)} % of the battery)`;
      text += start <= fc.properties.soc_max + 1e-9 ? `: start at ${pct(start)} or more.` : `: more than the battery holds (charge limit ${pct(fc.properties.soc_max)}).`;
    } else if (a.unreachable) {
      text += "\nNo path joins origin and destination: charging cannot help.";
    }
    bad.innerHTML = text;
    dl.innerHTML = "";
    $("stops").hidden = true;
    $("reason").textContent = "";
    $("charts").hidden = true;
    map.setRoute(null);
    return;
  }
  bad.hidden = true;
  const reserve = fc.properties.soc_min;
  const lowest = route ? route.properties.soc_lowest : a.soc_final;
  const margin = lowest - reserve;
  const cls = margin < 0.05 ? "margin-low" : "margin-ok";
  dl.innerHTML = [
    ["Total time", `<span class="big">${minutes(a.total_time_s)}</span>`],
    ["Driving", minutes(a.drive_time_s)],
    ["Charging", `${minutes(a.charge_time_s)} at ${stops.length} stop${stops.length === 1 ? "" : "s"}`],
    ...(a.dwell_time_s ? [["Standing", `${minutes(a.dwell_time_s)} at ${a.legs.length - 1} via stop${a.legs.length === 2 ? "" : "s"}`]] : []),
    ["Energy", `${kwh(a.energy_wh)} kWh`],
    ["Distance", route ? `${(route.properties.length_m / 1000).toFixed(2)} km` : "0 km"],
    ["SoC at arrival", pct(a.soc_final)],
    ["Lowest SoC", `<span class="${cls}">${pct(lowest)} (reserve ${pct(reserve)}, margin ${(margin * 100).toFixed(1)} points)</span>`],
  ]
    .map(([k, v]) => `<dt>${k}</dt><dd>${v}</dd>`)
    .join("");
  $("stops").hidden = stops.length === 0;
  tbody.innerHTML = stops
    .map((s) => `<tr class="stop-row"><td>${esc(s.node)}</td><td>${kwh(s.energy_wh)}</td><td>${s.duration_min.toFixed(1)}</td><td>${(s.soc_arrival * 100).toFixed(0)}→${(s.soc_departure * 100).toFixed(0)} %</td><td>${(s.power_w / 1000).toFixed(0)}</td></tr>`)
    .join("");
  $("reason").textContent = a.reason || "";
  map.setRoute({
    path: a.path,
    stops: stops.map((s) => ({ node: s.node, label: `⚡ +${kwh(s.energy_wh)} kWh · ${s.duration_min.toFixed(0)} min` })),
  });
  drawRouteCharts(fc, route, edges, stops);
}

function drawRouteCharts(fc, route, edges, stops) {
  if (!route || edges.length === 0) {
    $("charts").hidden = true;
    return;
  }
  $("charts").hidden = false;
  const xs = [0];
  const ys = [route.properties.soc_initial * 100];
  for (const e of edges) {
    if (Math.abs(e.soc_start * 100 - ys[ys.length - 1]) > 1e-9) {
      xs.push(e.distance_start_m / 1000);
      ys.push(e.soc_start * 100);
    }
    xs.push(e.distance_end_m / 1000);
    ys.push(e.soc_end * 100);
  }
  lineChart($("soc-chart"), {
    series: [{ x: xs, y: ys, color: "#4fc3f7", label: "SoC", width: 2.5 }],
    xLabel: "distance along the route [km]",
    yLabel: "SoC [%]",
    yMin: 0,
    yMax: 100,
    hlines: [
      { y: fc.properties.soc_min * 100, label: `reserve ${(fc.properties.soc_min * 100).toFixed(0)} %`, color: "#ef5350" },
      { y: fc.properties.soc_max * 100, label: "charge limit", color: "#66bb6a", dash: "2 4" },
    ],
    markers: stops.map((s) => ({ x: s.distance_m / 1000, label: `⚡ ${s.node} +${kwh(s.energy_wh)} kWh`, color: "#ffd54f" })),
  });
  const coords = route.geometry.coordinates;
  lineChart($("elev-chart"), {
    series: [{ x: [0, ...edges.map((e) => e.distance_end_m / 1000)], y: coords.map((c) => c[2]), color: "#a1887f", label: "elevation" }],
    xLabel: "distance along the route [km]",
    yLabel: "elevation [m]",
    markers: stops.map((s) => ({ x: s.distance_m / 1000, label: "⚡", color: "#ffd54f" })),
  });
}

// ------------------------------------------------------------------------------------------
// GNSS trace upload
// ------------------------------------------------------------------------------------------
async function estimateTrace(ev) {
  ev.preventDefault();
  showError(null);
  const file = $("trace-file").files[0];
  if (!file) {
    showError("file: choose a GNSS trace (CSV, GPX or NMEA)");
    return;
  }
  if (!state.vehicleId) {
    showError("vehicle: no stored vehicle to estimate with");
    return;
  }
  const form = new FormData();
  form.append("file", file, file.name);
  form.append("vehicle_id", state.vehicleId);
  const terrain = $("trace-terrain").value;
  if (terrain) form.append("terrain", terrain);
  form.append("include_series", "true");
  status("estimating…");
  try {
    const r = await call("/v1/estimates", { method: "POST", body: form });
    state.trace = r;
    showTrace(r, file.name);
    status("trace estimated");
  } catch (err) {
    showError(err);
    status("the trace was refused");
  }
}

function showTrace(r, name) {
  const fmt = (v, f) => (v == null ? "–" : f(v));
  $("trace-summary").innerHTML = [
    ["Trace", esc(name)],
    ["Energy", fmt(r.energy_wh, (v) => `${kwh(v)} kWh`)],
    ["Average power", fmt(r.average_power_w, (v) => `${(v / 1000).toFixed(2)} kW`)],
    ["Distance", fmt(r.distance_m, (v) => `${(v / 1000).toFixed(2)} km`)],
    ["Duration", fmt(r.duration_s, minutes)],
    ["Queue Q", `${r.Q} (${esc(r.q_rule)})`],
    ["GNSS noise", fmt(r.noise_sigma_m, (v) => `${v.toFixed(2)} m`)],
  ]
    .map(([k, v]) => `<dt>${k}</dt><dd>${v}</dd>`)
    .join("");
  const s = r.series;
  if (!s || !s.time_s.length) {
    $("trace-charts").hidden = true;
    return;
  }
  $("trace-charts").hidden = false;
  const t0 = s.time_s.find((t) => t != null) ?? 0;
  const t = s.time_s.map((v) => (v == null ? null : v - t0));
  lineChart($("speed-chart"), {
    series: [{ x: t, y: s.speed_mps, color: "#4fc3f7", label: "speed" }],
    xLabel: "time [s]",
    yLabel: "speed [m/s]",
  });
  lineChart($("power-chart"), {
    series: [{ x: t, y: s.power_w.map((p) => (p == null ? null : p / 1000)), color: "#ffb300", label: "power" }],
    xLabel: "time [s]",
    yLabel: "power [kW]",
    hlines: [{ y: (r.average_power_w ?? 0) / 1000, label: "average", color: "#9aa4b2", dash: "4 4" }],
  });
}

// ------------------------------------------------------------------------------------------
// start
// ------------------------------------------------------------------------------------------
const map = new MapView($("map"), $("legend"), onPick);

async function start() {
  const url = readUrl();
  state.viaSupported = await detectVia();
  $("pick-via-label").hidden = !state.viaSupported;
  $("via-row").hidden = !state.viaSupported;
  const { nets, vehs } = await loadLists();
  if (!nets.length || !vehs.length) {
    status("");
    showError("Store a network (PUT /v1/networks/{id}) and a vehicle (PUT /v1/vehicles/{id}) first.");
    return;
  }
  const netId = url.network && nets.some((n) => n.id === url.network) ? url.network : nets[0].id;
  const vehId = url.vehicle && vehs.some((v) => v.id === url.vehicle) ? url.vehicle : vehs[0].id;
  await Promise.all([loadNetwork(netId), loadVehicle(vehId)]);
  const missing = [];
  if (url.network && url.network !== netId) missing.push(`network ${url.network}`);
  if (url.vehicle && url.vehicle !== vehId) missing.push(`vehicle ${url.vehicle}`);
  fillBattery(url);
  if (url.payload != null) $("payload").value = url.payload;
  if (url.objective === "energy" || url.objective === "time") setPickObjective(url.objective);
  state.origin = url.origin;
  state.destination = url.destination;
  state.via = state.viaSupported ? url.via : [];
  setMarks();
  writeUrl();
  status("ready: click the origin, then the destination");
  if (missing.length) {
    showError(`The link names an unknown ${missing.join(" and ")}.`);
    return;
  }
  if (state.origin && state.destination) await plan();
}

function setPickObjective(value) {
  document.querySelector(`input[name=objective][value=${value}]`).checked = true;
}

$("network").addEventListener("change", async (ev) => {
  showError(null);
  try {
    await loadNetwork(ev.target.value);
    state.origin = state.destination = null;
    state.via = [];
    setPickMode("origin");
    setMarks();
    writeUrl();
  } catch (err) {
    showError(err);
  }
});
$("vehicle").addEventListener("change", async (ev) => {
  showError(null);
  try {
    await loadVehicle(ev.target.value);
    fillBattery(null);
    clearResult();
    writeUrl();
  } catch (err) {
    showError(err);
  }
});
$("plan").addEventListener("click", plan);
$("swap").addEventListener("click", () => {
  [state.origin, state.destination] = [state.destination, state.origin];
  state.via.reverse();
  setMarks();
  writeUrl();
});
$("via-clear").addEventListener("click", () => {
  state.via = [];
  setMarks();
  writeUrl();
});
$("fit").addEventListener("click", () => map.fit());
for (const id of ["payload", "soc", "soc-min", "capacity"]) $(id).addEventListener("change", writeUrl);
for (const el of document.querySelectorAll("input[name=objective]")) el.addEventListener("change", writeUrl);
for (const id of ["origin", "destination"]) {
  $(id).addEventListener("change", () => {
    state[id] = $(id).value.trim() || null;
    setMarks();
    writeUrl();
  });
}
$("copy").addEventListener("click", async () => {
  $("share").select();
  try {
    await navigator.clipboard.writeText($("share").value);
    status("link copied");
  } catch {
    status("select the link and copy it");
  }
});
$("trace-form").addEventListener("submit", estimateTrace);

// for tests and for the curious: the page's state and map
window.evplan = { state, map };

start().catch((err) => {
  showError(err);
  status("");
});
