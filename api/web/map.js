// The network drawn to scale as plain SVG: edges coloured by terrain, chargers with their
// power, the planned route, charging stops, origin, destination and via stops. Geodetic
// networks are projected to local metres (equirectangular about the mean position, ample for
// a site a few kilometres across); networks in local metres are drawn as they are.

import { esc } from "./charts.js";

const EARTH_RADIUS_M = 6371008.8;
const PALETTE = ["#8d6e63", "#43a047", "#1e88e5", "#fb8c00", "#8e24aa", "#00acc1", "#c0ca33", "#e53935", "#5e35b1", "#6d4c41"];

/** Node id -> {x, y, z} in metres (x east, y north). */
export function projectNodes(nodes) {
  const out = new Map();
  const geo = nodes.length > 0 && nodes[0].lat_deg != null;
  let lat0 = 0;
  let lon0 = 0;
  if (geo) {
    lat0 = nodes.reduce((a, n) => a + n.lat_deg, 0) / nodes.length;
    lon0 = nodes.reduce((a, n) => a + n.lon_deg, 0) / nodes.length;
  }
  const k = Math.PI / 180;
  for (const n of nodes) {
    const z = n.elevation_m ?? 0;
    if (geo) {
      let dlon = n.lon_deg - lon0;
      if (dlon > 180) dlon -= 360;
      if (dlon < -180) dlon += 360;
      out.set(n.id, { x: EARTH_RADIUS_M * Math.cos(lat0 * k) * dlon * k, y: EARTH_RADIUS_M * (n.lat_deg - lat0) * k, z });
    } else {
      out.set(n.id, { x: n.x_m, y: n.y_m, z });
    }
  }
  return out;
}

export function terrainColors(edges) {
  const names = [...new Set(edges.map((e) => e.terrain))].sort();
  return new Map(names.map((t, i) => [t, PALETTE[i % PALETTE.length]]));
}

function niceLength(m) {
  const mag = 10 ** Math.floor(Math.log10(m));
  return [1, 2, 5, 10].map((f) => f * mag).filter((v) => v <= m).pop() || mag;
}

export class MapView {
  constructor(svg, legend, onPick) {
    this.svg = svg;
    this.legend = legend;
    this.onPick = onPick;
    this.network = null;
    this.pos = new Map();
    this.route = null; // {path: [ids], stops: [{node, label}]}
    this.marks = { origin: null, destination: null, via: [] };
    this.view = null; // {cx, cy, scale}: metres at the centre, pixels per metre
    this.drag = null;
    svg.addEventListener("wheel", (ev) => this.wheel(ev), { passive: false });
    svg.addEventListener("pointerdown", (ev) => this.down(ev));
    svg.addEventListener("pointermove", (ev) => this.move(ev));
    svg.addEventListener("pointerup", (ev) => this.up(ev));
    this.autoFit = true; // refit on resize until the user zooms or pans
    new ResizeObserver(() => (this.autoFit ? this.fit() : this.render())).observe(svg);
  }

  setNetwork(spec) {
    this.network = spec;
    this.pos = projectNodes(spec.nodes);
    this.colors = terrainColors(spec.edges);
    this.chargers = new Map((spec.chargers || []).map((c) => [c.node, c]));
    this.route = null;
    this.fit();
    this.renderLegend();
  }

  size() {
    const r = this.svg.getBoundingClientRect();
    return { w: Math.max(r.width, 100), h: Math.max(r.height, 100) };
  }

  fit() {
    if (!this.network) return;
    const p = [...this.pos.values()];
    const minX = Math.min(...p.map((q) => q.x));
    const maxX = Math.max(...p.map((q) => q.x));
    const minY = Math.min(...p.map((q) => q.y));
    const maxY = Math.max(...p.map((q) => q.y));
    const { w, h } = this.size();
    if (!this.network.nodes.length) return;
    const span = Math.max(maxX - minX, maxY - minY, 1);
    const scale = Math.min(Math.max(w - 120, w / 2) / Math.max(maxX - minX, span * 0.05), Math.max(h - 110, h / 2) / Math.max(maxY - minY, span * 0.05));
    this.autoFit = true;
    this.view = { cx: (minX + maxX) / 2, cy: (minY + maxY) / 2, scale };
    this.render();
  }

  toScreen(q) {
    const { w, h } = this.size();
    return [w / 2 + (q.x - this.view.cx) * this.view.scale, h / 2 - (q.y - this.view.cy) * this.view.scale];
  }

  fromScreen(sx, sy) {
    const { w, h } = this.size();
    return { x: this.view.cx + (sx - w / 2) / this.view.scale, y: this.view.cy - (sy - h / 2) / this.view.scale };
  }

  local(ev) {
    const r = this.svg.getBoundingClientRect();
    return [ev.clientX - r.left, ev.clientY - r.top];
  }

  wheel(ev) {
    if (!this.view) return;
    ev.preventDefault();
    this.autoFit = false;
    const [sx, sy] = this.local(ev);
    const before = this.fromScreen(sx, sy);
    this.view.scale *= Math.exp(-ev.deltaY * 0.0015);
    const after = this.fromScreen(sx, sy);
    this.view.cx += before.x - after.x;
    this.view.cy += before.y - after.y;
    this.render();
  }

  down(ev) {
    if (!this.view) return;
    const [sx, sy] = this.local(ev);
    this.drag = { sx, sy, cx: this.view.cx, cy: this.view.cy, moved: false };
    this.svg.setPointerCapture(ev.pointerId);
  }

  move(ev) {
    if (!this.drag) return;
    const [sx, sy] = this.local(ev);
    const dx = sx - this.drag.sx;
    const dy = sy - this.drag.sy;
    if (Math.hypot(dx, dy) > 4) this.drag.moved = true;
    if (this.drag.moved) {
      this.autoFit = false;
      this.view.cx = this.drag.cx - dx / this.view.scale;
      this.view.cy = this.drag.cy + dy / this.view.scale;
      this.render();
    }
  }

  up(ev) {
    const drag = this.drag;
    this.drag = null;
    if (!drag || drag.moved) return;
    const [sx, sy] = this.local(ev);
    const id = this.nearest(sx, sy, 24);
    if (id != null) this.onPick(id);
  }

  /** The node nearest to a screen point within `radius` pixels, or null. */
  nearest(sx, sy, radius) {
    let best = null;
    let bestD = radius;
    for (const [id, q] of this.pos) {
      const [x, y] = this.toScreen(q);
      const d = Math.hypot(x - sx, y - sy);
      if (d <= bestD) {
        best = id;
        bestD = d;
      }
    }
    return best;
  }

  /** Screen position of a node (for tests and tooltips). */
  screenOf(id) {
    const q = this.pos.get(id);
    return q ? this.toScreen(q) : null;
  }

  setMarks(marks) {
    this.marks = marks;
    this.render();
  }

  setRoute(route) {
    this.route = route;
    this.render();
  }

  renderLegend() {
    const items = [...this.colors].map(([t, c]) => `<div class="item"><span class="swatch" style="background:${c}"></span>${esc(t)}</div>`);
    items.push(`<div class="item"><span class="swatch" style="background:#ffd54f;height:10px;width:10px;border-radius:2px"></span>charger [kW]</div>`);
    items.push(`<div class="item"><span class="swatch" style="background:#ffffff;height:5px"></span>planned route</div>`);
    this.legend.innerHTML = items.join("");
  }

  render() {
    if (!this.network || !this.view) return;
    if (!(Number.isFinite(this.view.scale) && this.view.scale > 0)) return;
    const { w, h } = this.size();
    const P = (id) => this.toScreen(this.pos.get(id));
    const parts = [];
    const seen = new Set();
    for (const e of this.network.edges) {
      const key = e.source < e.target ? `${e.source}\u0000${e.target}` : `${e.target}\u0000${e.source}`;
      if (seen.has(key)) continue;
      seen.add(key);
      const [x1, y1] = P(e.source);
      const [x2, y2] = P(e.target);
      parts.push(`<line class="edge" x1="${x1.toFixed(1)}" y1="${y1.toFixed(1)}" x2="${x2.toFixed(1)}" y2="${y2.toFixed(1)}" stroke="${this.colors.get(e.terrain)}" stroke-width="3" stroke-linecap="round"><title>${esc(e.source)} – ${esc(e.target)}: ${esc(e.terrain)}</title></line>`);
    }
    if (this.route && this.route.path.length > 1) {
      const pts = this.route.path.map((id) => P(id).map((v) => v.toFixed(1)).join(",")).join(" ");
      parts.push(`<polyline points="${pts}" fill="none" stroke="#000" stroke-opacity="0.6" stroke-width="9" stroke-linejoin="round"/>`);
      parts.push(`<polyline id="route-line" points="${pts}" fill="none" stroke="#ffffff" stroke-width="4.5" stroke-linejoin="round" stroke-linecap="round"/>`);
      // direction ticks
      for (let i = 0; i + 1 < this.route.path.length; i++) {
        const [x1, y1] = P(this.route.path[i]);
        const [x2, y2] = P(this.route.path[i + 1]);
        if (Math.hypot(x2 - x1, y2 - y1) < 40) continue;
        const a = (Math.atan2(y2 - y1, x2 - x1) * 180) / Math.PI;
        parts.push(`<path d="M-5,-4 L3,0 L-5,4" transform="translate(${((x1 + x2) / 2).toFixed(1)} ${((y1 + y2) / 2).toFixed(1)}) rotate(${a.toFixed(1)})" fill="none" stroke="#0b0e12" stroke-width="2"/>`);
      }
    }
    const r = Math.max(2.5, Math.min(5, this.view.scale * 8));
    for (const [id, q] of this.pos) {
      const [x, y] = this.toScreen(q);
      if (x < -20 || y < -20 || x > w + 20 || y > h + 20) continue;
      parts.push(`<circle class="node" data-node="${esc(id)}" cx="${x.toFixed(1)}" cy="${y.toFixed(1)}" r="${r}" fill="#cfd8dc"><title>${esc(id)} (${q.z.toFixed(0)} m)</title></circle>`);
    }
    for (const [id, c] of this.chargers) {
      const [x, y] = P(id);
      parts.push(`<g class="charger" data-node="${esc(id)}"><rect x="${(x - 7).toFixed(1)}" y="${(y - 7).toFixed(1)}" width="14" height="14" rx="3" fill="#ffd54f" stroke="#0b0e12"/><path d="M${x + 1},${y - 5} L${x - 3},${y + 1} L${x},${y + 1} L${x - 1},${y + 5} L${x + 3},${y - 1} L${x},${y - 1} Z" fill="#0b0e12"/><text x="${x + 10}" y="${y - 8}" fill="#ffd54f" font-size="11">${esc(id)} ${(c.power_w / 1000).toFixed(0)} kW</text><title>charger at ${esc(id)}: ${(c.power_w / 1000).toFixed(1)} kW${c.curve ? " (curved)" : ""}</title></g>`);
    }
    if (this.route) {
      for (const s of this.route.stops) {
        const [x, y] = P(s.node);
        parts.push(`<g class="stop" data-node="${esc(s.node)}"><circle cx="${x}" cy="${y}" r="12" fill="none" stroke="#4fc3f7" stroke-width="3"/><rect x="${x + 14}" y="${y + 4}" width="${s.label.length * 6.6 + 10}" height="18" rx="3" fill="#0b0e12" stroke="#4fc3f7"/><text class="stop-label" x="${x + 19}" y="${y + 17}" fill="#4fc3f7" font-size="12" font-weight="600">${esc(s.label)}</text></g>`);
      }
    }
    const pin = (id, text, color, cls) => {
      if (!id || !this.pos.has(id)) return;
      const [x, y] = P(id);
      parts.push(`<g class="${cls}" data-node="${esc(id)}"><path d="M${x},${y} l-8,-14 a9,9 0 1,1 16,0 z" fill="${color}" stroke="#0b0e12"/><text x="${x}" y="${y - 16}" fill="#0b0e12" font-size="11" font-weight="700" text-anchor="middle">${esc(text)}</text><text x="${x + 10}" y="${y + 14}" fill="${color}" font-size="11">${esc(id)}</text></g>`);
    };
    this.marks.via.forEach((id, i) => pin(id, String(i + 1), "#ba68c8", "via-pin"));
    pin(this.marks.origin, "A", "#66bb6a", "origin-pin");
    pin(this.marks.destination, "B", "#ef5350", "destination-pin");
    // scale bar
    const m = niceLength(120 / this.view.scale);
    const px = m * this.view.scale;
    const label = m >= 1000 ? `${m / 1000} km` : `${m} m`;
    parts.push(`<g class="scale"><line x1="${w - 20 - px}" x2="${w - 20}" y1="${h - 20}" y2="${h - 20}" stroke="#e6e9ee" stroke-width="2"/><line x1="${w - 20 - px}" x2="${w - 20 - px}" y1="${h - 25}" y2="${h - 15}" stroke="#e6e9ee"/><line x1="${w - 20}" x2="${w - 20}" y1="${h - 25}" y2="${h - 15}" stroke="#e6e9ee"/><text x="${w - 20 - px / 2}" y="${h - 28}" fill="#e6e9ee" font-size="11" text-anchor="middle">${label}</text></g>`);
    this.svg.setAttribute("viewBox", `0 0 ${w} ${h}`);
    this.svg.innerHTML = parts.join("");
  }
}
