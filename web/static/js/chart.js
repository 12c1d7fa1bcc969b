// Line charts on <canvas>, drawn by hand: streaming (a time window) or static series.

const PALETTE = ["#0b5cad", "#c2410c", "#15803d", "#7e22ce", "#b91c1c", "#0e7490", "#a16207", "#4b5563"];

export function colour(i) {
  return PALETTE[i % PALETTE.length];
}

/** "Nice" tick values covering [lo, hi]. */
export function ticks(lo, hi, target = 5) {
  if (!(hi > lo)) return [lo];
  const raw = (hi - lo) / target;
  const mag = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((s) => s >= raw) || raw;
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(+v.toPrecision(12));
  return out;
}

function fitCanvas(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth || 300;
  const h = canvas.clientHeight || 150;
  if (canvas.width !== Math.round(w * dpr) || canvas.height !== Math.round(h * dpr)) {
    canvas.width = Math.round(w * dpr);
    canvas.height = Math.round(h * dpr);
  }
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return { ctx, w, h };
}

/**
 * A chart of y(x) series. options: {series: [{label, colour, dash}], xLabel, yLabel,
 * window: seconds kept when streaming (null keeps all), yRange: [lo, hi] or null}.
 */
export class LineChart {
  constructor(canvas, { series, xLabel = "t (s)", yLabel = "", window = 10, yRange = null, maxPoints = 2000, integerX = false }) {
    this.integerX = integerX;
    this.canvas = canvas;
    this.series = series.map((s, i) => ({ colour: colour(i), dash: null, ...s }));
    this.xLabel = xLabel;
    this.yLabel = yLabel;
    this.window = window;
    this.yRange = yRange;
    this.maxPoints = maxPoints;
    this.x = [];
    this.y = this.series.map(() => []);
    this.dirty = true;
    this.draws = 0;
    new ResizeObserver(() => {
      this.dirty = true;
      this.draw();
    }).observe(canvas);
  }

  /** Replace all data: xs (n), ys (one array of n per series). */
  setData(xs, ys) {
    this.x = Array.from(xs);
    this.y = this.series.map((_, i) => Array.from(ys[i] || []));
    this.dirty = true;
    this.draw();
  }

  /** Append one sample (values: one per series) and drop what left the window. */
  push(x, values) {
    this.x.push(x);
    values.forEach((v, i) => this.y[i] && this.y[i].push(v));
    const cut = this.window ? x - this.window : -Infinity;
    let drop = 0;
    while (drop < this.x.length && (this.x[drop] < cut || this.x.length - drop > this.maxPoints)) drop++;
    if (drop) {
      this.x.splice(0, drop);
      this.y.forEach((a) => a.splice(0, drop));
    }
    this.dirty = true;
  }

  /** Redraw if new data arrived (call from requestAnimationFrame). */
  draw() {
    if (!this.dirty) return;
    this.dirty = false;
    this.draws += 1;
    const { ctx, w, h } = fitCanvas(this.canvas);
    const pad = { l: 52, r: 10, t: 24, b: 30 };
    ctx.clearRect(0, 0, w, h);
    ctx.fillStyle = "#ffffff";
    ctx.fillRect(0, 0, w, h);
    const n = this.x.length;
    let x0 = n ? this.x[0] : 0;
    let x1 = n ? this.x[n - 1] : 1;
    if (this.window && n) x0 = Math.min(x0, x1 - this.window);
    if (!(x1 > x0)) {
      x0 -= 0.5;
      x1 += 0.5;
    }
    let [y0, y1] = this.yRange || [Infinity, -Infinity];
    if (!this.yRange) {
      for (const arr of this.y) for (const v of arr) if (Number.isFinite(v)) {
        if (v < y0) y0 = v;
        if (v > y1) y1 = v;
      }
      if (!Number.isFinite(y0)) [y0, y1] = [0, 1];
      const m = (y1 - y0) * 0.08 || Math.abs(y0) * 0.1 || 1;
      y0 -= m;
      y1 += m;
    }
    const px = (v) => pad.l + ((v - x0) / (x1 - x0)) * (w - pad.l - pad.r);
    const py = (v) => h - pad.b - ((v - y0) / (y1 - y0)) * (h - pad.t - pad.b);
    // Grid and ticks.
    ctx.font = "11px system-ui, sans-serif";
    ctx.strokeStyle = "#e2e8f0";
    ctx.fillStyle = "#334155";
    ctx.lineWidth = 1;
    ctx.textAlign = "right";
    ctx.textBaseline = "middle";
    for (const t of ticks(y0, y1, 4)) {
      ctx.beginPath();
      ctx.moveTo(pad.l, py(t));
      ctx.lineTo(w - pad.r, py(t));
      ctx.stroke();
      ctx.fillText(+t.toPrecision(4), pad.l - 4, py(t));
    }
    ctx.textAlign = "center";
    ctx.textBaseline = "top";
    for (const t of ticks(x0, x1, 5).filter((v) => !this.integerX || Number.isInteger(v))) {
      ctx.beginPath();
      ctx.moveTo(px(t), pad.t);
      ctx.lineTo(px(t), h - pad.b);
      ctx.stroke();
      ctx.fillText(+t.toPrecision(4), px(t), h - pad.b + 3);
    }
    ctx.strokeStyle = "#64748b";
    ctx.strokeRect(pad.l, pad.t, w - pad.l - pad.r, h - pad.t - pad.b);
    ctx.fillText(this.xLabel, (pad.l + w - pad.r) / 2, h - 13);
    ctx.save();
    ctx.translate(11, (pad.t + h - pad.b) / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.textBaseline = "middle";
    ctx.fillText(this.yLabel, 0, 0);
    ctx.restore();
    // Series.
    ctx.save();
    ctx.beginPath();
    ctx.rect(pad.l, pad.t, w - pad.l - pad.r, h - pad.t - pad.b);
    ctx.clip();
    this.series.forEach((s, i) => {
      const ys = this.y[i];
      ctx.strokeStyle = s.colour;
      ctx.lineWidth = 1.8;
      ctx.setLineDash(s.dash || []);
      ctx.beginPath();
      let pen = false;
      for (let k = 0; k < n; k++) {
        const v = ys[k];
        if (!Number.isFinite(v)) {
          pen = false;
          continue;
        }
        if (pen) ctx.lineTo(px(this.x[k]), py(v));
        else ctx.moveTo(px(this.x[k]), py(v));
        pen = true;
      }
      ctx.stroke();
      // Few points (one per session): mark each, or a lone point would not show.
      if (!this.window && n <= 40) {
        ctx.fillStyle = s.colour;
        for (let k = 0; k < n; k++) {
          if (!Number.isFinite(ys[k])) continue;
          ctx.beginPath();
          ctx.arc(px(this.x[k]), py(ys[k]), 3.5, 0, 2 * Math.PI);
          ctx.fill();
        }
      }
    });
    ctx.restore();
    ctx.setLineDash([]);
    // Legend along the top.
    let lx = pad.l;
    ctx.textAlign = "left";
    ctx.textBaseline = "middle";
    for (const s of this.series) {
      ctx.strokeStyle = s.colour;
      ctx.lineWidth = 2.5;
      ctx.setLineDash(s.dash || []);
      ctx.beginPath();
      ctx.moveTo(lx, 11);
      ctx.lineTo(lx + 16, 11);
      ctx.stroke();
      ctx.setLineDash([]);
      ctx.fillStyle = "#1e293b";
      ctx.fillText(s.label, lx + 20, 11);
      lx += 28 + ctx.measureText(s.label).width;
    }
  }
}

/**
 * A 2-D path (x horizontal, y vertical, equal scale) with start and target marks.
 * points: [[x, y], ...] in metres.
 */
export function drawPath(canvas, points, { start = null, target = null, xLabel = "x (m)", yLabel = "y (m)" } = {}) {
  const { ctx, w, h } = fitCanvas(canvas);
  const pad = 52;
  ctx.fillStyle = "#ffffff";
  ctx.fillRect(0, 0, w, h);
  const all = points.concat(start ? [start] : [], target ? [target] : []);
  if (!all.length) return;
  let [xa, xb, ya, yb] = [Infinity, -Infinity, Infinity, -Infinity];
  for (const [x, y] of all) {
    xa = Math.min(xa, x);
    xb = Math.max(xb, x);
    ya = Math.min(ya, y);
    yb = Math.max(yb, y);
  }
  const span = Math.max(xb - xa, yb - ya, 0.02) * 1.15;
  const cx = (xa + xb) / 2;
  const cy = (ya + yb) / 2;
  const s = Math.min(w - 2 * pad, h - 2 * pad) / span;
  const px = (x) => w / 2 + (x - cx) * s;
  const py = (y) => h / 2 - (y - cy) * s;
  ctx.font = "11px system-ui, sans-serif";
  ctx.strokeStyle = "#e2e8f0";
  ctx.fillStyle = "#334155";
  ctx.textAlign = "center";
  ctx.textBaseline = "top";
  for (const t of ticks(cx - span / 2, cx + span / 2, 4)) {
    ctx.beginPath();
    ctx.moveTo(px(t), 10);
    ctx.lineTo(px(t), h - pad + 4);
    ctx.stroke();
    ctx.fillText(+t.toPrecision(3), px(t), h - pad + 6);
  }
  ctx.textAlign = "right";
  ctx.textBaseline = "middle";
  for (const t of ticks(cy - span / 2, cy + span / 2, 4)) {
    ctx.beginPath();
    ctx.moveTo(pad - 4, py(t));
    ctx.lineTo(w - 10, py(t));
    ctx.stroke();
    ctx.fillText(+t.toPrecision(3), pad - 6, py(t));
  }
  ctx.textAlign = "center";
  ctx.fillText(xLabel, w / 2, h - 10);
  ctx.save();
  ctx.translate(10, h / 2);
  ctx.rotate(-Math.PI / 2);
  ctx.fillText(yLabel, 0, 0);
  ctx.restore();
  ctx.strokeStyle = colour(0);
  ctx.lineWidth = 2;
  ctx.beginPath();
  points.forEach(([x, y], k) => (k ? ctx.lineTo(px(x), py(y)) : ctx.moveTo(px(x), py(y))));
  ctx.stroke();
  const mark = (p, fill, label) => {
    if (!p) return;
    ctx.fillStyle = fill;
    ctx.beginPath();
    ctx.arc(px(p[0]), py(p[1]), 6, 0, 2 * Math.PI);
    ctx.fill();
    ctx.fillStyle = "#0f172a";
    ctx.textAlign = "left";
    ctx.fillText(label, px(p[0]) + 9, py(p[1]));
  };
  mark(start, "#64748b", "start");
  mark(target, "#15803d", "target");
}
