// Line charts as plain SVG: axes with round ticks, several series, horizontal reference lines
// (the battery reserve) and labelled markers (charging stops). Null values break a line.

const NS = "http://www.w3.org/2000/svg";

export function esc(text) {
  return String(text).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
}

/** Round tick values covering [lo, hi], about `count` of them. */
export function ticks(lo, hi, count = 5) {
  if (!(hi > lo)) {
    const d = Math.abs(lo) > 0 ? Math.abs(lo) * 0.1 : 1;
    lo -= d;
    hi += d;
  }
  const raw = (hi - lo) / count;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((s) => s >= raw);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) {
    out.push(Math.abs(v) < step * 1e-9 ? 0 : v);
  }
  return { values: out, step };
}

function fmt(v, step) {
  const digits = Math.max(0, -Math.floor(Math.log10(step) + 1e-9));
  return v.toFixed(Math.min(digits, 6));
}

/**
 * Draw a chart into `el` (replacing its content).
 *
 * spec: { series: [{x: [], y: [], color, label, width, dash}], xLabel, yLabel,
 *         yMin, yMax (optional fixed range), hlines: [{y, label, color, dash}],
 *         markers: [{x, label, color}] }
 */
export function lineChart(el, spec) {
  const width = Math.max(el.clientWidth || 480, 240);
  const height = Math.max(el.clientHeight || 210, 120);
  const pad = { l: 52, r: 12, t: 22, b: 34 };
  const xs = [];
  const ys = [];
  for (const s of spec.series) {
    s.x.forEach((x, i) => {
      if (x != null && s.y[i] != null && Number.isFinite(x) && Number.isFinite(s.y[i])) {
        xs.push(x);
        ys.push(s.y[i]);
      }
    });
  }
  for (const h of spec.hlines || []) ys.push(h.y);
  let x0 = Math.min(...xs);
  let x1 = Math.max(...xs);
  if (!Number.isFinite(x0)) {
    x0 = 0;
    x1 = 1;
  }
  if (!(x1 > x0)) x1 = x0 + 1;
  let y0 = spec.yMin ?? Math.min(...ys);
  let y1 = spec.yMax ?? Math.max(...ys);
  if (!Number.isFinite(y0) || !Number.isFinite(y1)) {
    y0 = 0;
    y1 = 1;
  }
  if (spec.yMin == null || spec.yMax == null) {
    const t = ticks(y0, y1, 4);
    y0 = spec.yMin ?? Math.min(y0, t.values[0]);
    y1 = spec.yMax ?? Math.max(y1, t.values[t.values.length - 1]);
    if (!(y1 > y0)) y1 = y0 + 1;
  }
  const W = width - pad.l - pad.r;
  const H = height - pad.t - pad.b;
  const sx = (x) => pad.l + ((x - x0) / (x1 - x0)) * W;
  const sy = (y) => pad.t + (1 - (y - y0) / (y1 - y0)) * H;
  const parts = [];
  const xt = ticks(x0, x1, Math.max(2, Math.floor(W / 80)));
  const yt = ticks(y0, y1, 4);
  for (const v of xt.values) {
    if (v < x0 - 1e-12 || v > x1 + 1e-12 || !Number.isFinite(sx(v))) continue;
    parts.push(`<line x1="${sx(v)}" x2="${sx(v)}" y1="${pad.t}" y2="${pad.t + H}" stroke="#2c3441"/>`);
    parts.push(`<text x="${sx(v)}" y="${pad.t + H + 14}" fill="#9aa4b2" font-size="11" text-anchor="middle">${fmt(v, xt.step)}</text>`);
  }
  for (const v of yt.values) {
    if (v < y0 - 1e-12 || v > y1 + 1e-12 || !Number.isFinite(sy(v))) continue;
    parts.push(`<line x1="${pad.l}" x2="${pad.l + W}" y1="${sy(v)}" y2="${sy(v)}" stroke="#2c3441"/>`);
    parts.push(`<text x="${pad.l - 6}" y="${sy(v) + 4}" fill="#9aa4b2" font-size="11" text-anchor="end">${fmt(v, yt.step)}</text>`);
  }
  parts.push(`<rect x="${pad.l}" y="${pad.t}" width="${W}" height="${H}" fill="none" stroke="#3b4556"/>`);
  parts.push(`<text x="${pad.l + W / 2}" y="${height - 4}" fill="#9aa4b2" font-size="11" text-anchor="middle">${esc(spec.xLabel || "")}</text>`);
  parts.push(`<text transform="translate(12 ${pad.t + H / 2}) rotate(-90)" fill="#9aa4b2" font-size="11" text-anchor="middle">${esc(spec.yLabel || "")}</text>`);
  for (const h of spec.hlines || []) {
    const y = sy(h.y);
    if (!Number.isFinite(y)) continue;
    parts.push(`<line class="hline" x1="${pad.l}" x2="${pad.l + W}" y1="${y}" y2="${y}" stroke="${h.color}" stroke-width="1.5" stroke-dasharray="${h.dash || "6 4"}"/>`);
    parts.push(`<text x="${pad.l + W - 4}" y="${y - 4}" fill="${h.color}" font-size="11" text-anchor="end">${esc(h.label)}</text>`);
  }
  spec.series.forEach((s, k) => {
    let d = "";
    let pen = false;
    s.x.forEach((x, i) => {
      const y = s.y[i];
      if (x == null || y == null || !Number.isFinite(x) || !Number.isFinite(y)) {
        pen = false;
        return;
      }
      d += `${pen ? "L" : "M"}${sx(x).toFixed(2)} ${sy(y).toFixed(2)}`;
      pen = true;
    });
    parts.push(`<path class="series" data-series="${k}" d="${d}" fill="none" stroke="${s.color}" stroke-width="${s.width || 2}" stroke-linejoin="round"${s.dash ? ` stroke-dasharray="${s.dash}"` : ""}/>`);
  });
  for (const m of spec.markers || []) {
    const x = sx(m.x);
    if (!Number.isFinite(x)) continue;
    parts.push(`<line class="marker" x1="${x}" x2="${x}" y1="${pad.t}" y2="${pad.t + H}" stroke="${m.color}" stroke-dasharray="2 3"/>`);
    parts.push(`<text x="${x + 4}" y="${pad.t + 11}" fill="${m.color}" font-size="11">${esc(m.label)}</text>`);
  }
  const legend = spec.series.filter((s) => s.label);
  legend.forEach((s, i) => {
    const lx = pad.l + i * 120;
    parts.push(`<line x1="${lx}" x2="${lx + 16}" y1="10" y2="10" stroke="${s.color}" stroke-width="2"/>`);
    parts.push(`<text x="${lx + 20}" y="14" fill="#e6e9ee" font-size="11">${esc(s.label)}</text>`);
  });
  el.innerHTML = `<svg xmlns="${NS}" viewBox="0 0 ${width} ${height}" preserveAspectRatio="none">${parts.join("")}</svg>`;
}
