// The impairment map as heat-map slices: one panel per z layer of the RBF grid, the
// vertical component of the learned force, on a diverging colour scale in newtons.
import { el } from "./common.js";
import { ticks } from "./chart.js";

/** Diverging blue-white-red: v in [-1, 1] -> "rgb(...)". Negative (down) is blue. */
export function divergingColour(v) {
  const t = Math.max(-1, Math.min(1, v));
  const lo = [33, 102, 172]; // strong blue
  const mid = [247, 247, 247];
  const hi = [178, 24, 43]; // strong red
  const [a, b, u] = t < 0 ? [mid, lo, -t] : [mid, hi, t];
  const c = a.map((ai, i) => Math.round(ai + (b[i] - ai) * u));
  return `rgb(${c[0]},${c[1]},${c[2]})`;
}

function unique(values) {
  const out = [];
  for (const v of [...values].sort((p, q) => p - q)) {
    if (!out.length || Math.abs(v - out[out.length - 1]) > 1e-6) out.push(v);
  }
  return out;
}

function nearestIndex(list, v) {
  let best = 0;
  for (let i = 1; i < list.length; i++) if (Math.abs(list[i] - v) < Math.abs(list[best] - v)) best = i;
  return best;
}

/**
 * Draw the map into `container` (replacing its content). map: the API's impairment-map
 * JSON. Returns {layers, limitN} for the caller (and tests).
 */
export function drawImpairmentMap(container, map) {
  const centres = map.centres_m;
  const force = map.force_n;
  const xs = unique(centres.map((c) => c[0]));
  const ys = unique(centres.map((c) => c[1]));
  const zs = unique(centres.map((c) => c[2]));
  let limit = 0;
  for (const f of force) limit = Math.max(limit, Math.abs(f[2]));
  const limitN = limit > 0 ? limit : 1;
  const grids = zs.map(() => ys.map(() => xs.map(() => null)));
  centres.forEach((c, n) => {
    const k = nearestIndex(zs, c[2]);
    grids[k][nearestIndex(ys, c[1])][nearestIndex(xs, c[0])] = force[n][2];
  });
  const panels = el("div", { class: "heat-panels" });
  // Top layer first: the clinician reads the stack from above, like the arm's workspace.
  for (let k = zs.length - 1; k >= 0; k--) {
    const canvas = el("canvas", {
      class: "heat",
      role: "img",
      "aria-label": `Vertical force at z = ${(zs[k] * 100).toFixed(0)} cm, ${xs.length} by ${ys.length} centres`,
    });
    const fig = el(
      "figure",
      { class: "heat-slice" },
      canvas,
      el("figcaption", {}, `z = ${(zs[k] * 100).toFixed(0)} cm (layer ${k + 1} of ${zs.length})`),
    );
    panels.append(fig);
    requestAnimationFrame(() => drawSlice(canvas, grids[k], xs, ys, limitN));
  }
  const bar = el("canvas", { class: "heat-bar", role: "img", "aria-label": `Colour scale from ${(-limitN).toFixed(1)} N to ${limitN.toFixed(1)} N` });
  const legend = el(
    "div",
    { class: "heat-legend" },
    el("span", { class: "legend-title" }, "F_z (N)"),
    bar,
    el("p", { class: "hint" }, "Red: the map lifts the arm (the patient needs support upward); blue: it pushes down. x to the right, y forward; each cell is one RBF centre."),
  );
  container.replaceChildren(panels, legend);
  requestAnimationFrame(() => drawBar(bar, limitN));
  return { layers: zs.length, limitN };
}

function drawSlice(canvas, grid, xs, ys, limitN) {
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth || 240;
  const h = canvas.clientHeight || 160;
  canvas.width = Math.round(w * dpr);
  canvas.height = Math.round(h * dpr);
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  const pad = { l: 34, r: 4, t: 4, b: 20 };
  const cw = (w - pad.l - pad.r) / xs.length;
  const ch = (h - pad.t - pad.b) / ys.length;
  ctx.fillStyle = "#ffffff";
  ctx.fillRect(0, 0, w, h);
  ctx.font = "10px system-ui, sans-serif";
  for (let j = 0; j < ys.length; j++) {
    for (let i = 0; i < xs.length; i++) {
      const v = grid[j][i];
      const x = pad.l + i * cw;
      const y = pad.t + (ys.length - 1 - j) * ch; // y forward is up on the page
      ctx.fillStyle = v === null ? "#e5e7eb" : divergingColour(v / limitN);
      ctx.fillRect(x, y, cw - 1, ch - 1);
      if (v !== null && cw > 26 && ch > 14) {
        ctx.fillStyle = Math.abs(v / limitN) > 0.6 ? "#ffffff" : "#111827";
        ctx.textAlign = "center";
        ctx.textBaseline = "middle";
        ctx.fillText(v.toFixed(1), x + cw / 2, y + ch / 2);
      }
    }
  }
  ctx.fillStyle = "#334155";
  ctx.textAlign = "center";
  ctx.textBaseline = "top";
  xs.forEach((xv, i) => {
    if (i % 2 === 0) ctx.fillText((xv * 100).toFixed(0), pad.l + (i + 0.5) * cw, h - pad.b + 4);
  });
  ctx.textAlign = "right";
  ctx.textBaseline = "middle";
  ys.forEach((yv, j) => ctx.fillText((yv * 100).toFixed(0), pad.l - 4, pad.t + (ys.length - 1 - j + 0.5) * ch));
}

function drawBar(canvas, limitN) {
  const dpr = window.devicePixelRatio || 1;
  const w = canvas.clientWidth || 260;
  const h = canvas.clientHeight || 40;
  canvas.width = Math.round(w * dpr);
  canvas.height = Math.round(h * dpr);
  const ctx = canvas.getContext("2d");
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  ctx.fillStyle = "#ffffff";
  ctx.fillRect(0, 0, w, h);
  const l = 12;
  const r = w - 12;
  for (let x = l; x < r; x++) {
    ctx.fillStyle = divergingColour(((x - l) / (r - l)) * 2 - 1);
    ctx.fillRect(x, 2, 1, 16);
  }
  ctx.strokeStyle = "#64748b";
  ctx.strokeRect(l, 2, r - l, 16);
  ctx.fillStyle = "#1e293b";
  ctx.font = "11px system-ui, sans-serif";
  ctx.textAlign = "center";
  ctx.textBaseline = "top";
  for (const t of ticks(-limitN, limitN, 4)) {
    const x = l + ((t + limitN) / (2 * limitN)) * (r - l);
    ctx.fillRect(x, 18, 1, 4);
    ctx.fillText(`${+t.toPrecision(3)}`, x, 23);
  }
}
