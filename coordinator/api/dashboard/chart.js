// The coverage chart: coverage and goal probability against time, a mark per snapshot.

import { $, fmtPct, niceStep, svg, tip } from "./dom.js";
import { state } from "./state.js";

const MAX_POINT_MARKS = 400;   // chart point markers drawn at most

/** The chart's first points: the problem's timeline (coverage only) and its present state. */
export function seedPoints(view) {
  state.points = (view.timeline || []).map(([t, c]) => ({ t, c, g: null }));
  const last = state.points[state.points.length - 1];
  if (last && Math.abs(last.t - view.time_s) < 1e-3) last.g = view.goal_probability;
  scheduleChart();
}

/** A point from the stream, if it is newer than the last one. */
export function addPoint(t, c, g) {
  if (typeof t !== "number" || typeof c !== "number") return;
  const last = state.points[state.points.length - 1];
  if (last && t <= last.t + 1e-6) {
    if (Math.abs(t - last.t) <= 1e-6 && last.g === null && typeof g === "number") last.g = g;
    return;
  }
  state.points.push({ t, c, g: typeof g === "number" ? g : null });
  scheduleChart();
}

let chartQueued = false;
/** Redraw the chart once per frame at most. */
function scheduleChart() {
  if (chartQueued) return;
  chartQueued = true;
  requestAnimationFrame(() => {
    chartQueued = false;
    renderChart();
  });
}

export function renderChart() {
  const chart = $("coverage-chart");
  chart.replaceChildren();
  const W = 720, H = 240, L = 46, R = 16, T = 14, B = 32;
  const points = state.points;
  chart.setAttribute("data-points", points.length);
  const end = Math.max(state.facts.time || 0, points.length ? points[points.length - 1].t : 0);
  const step = niceStep(Math.max(end, 1) / 6);
  const xMax = Math.max(step, Math.ceil((end * 1.02) / step) * step);
  const x = (t) => L + ((W - L - R) * t) / xMax;
  const y = (p) => T + (H - T - B) * (1 - p);
  drawAxes(chart, { W, H, L, R, T, B, x, y, xMax, step });
  if (!points.length) {
    svg("text", { x: W / 2, y: H / 2, class: "chart-empty" }, chart, "no coverage yet");
    return;
  }
  const tEnd = Math.max(end, points[points.length - 1].t);
  const line = stepPath(points.map((p) => [x(p.t), y(p.c)]), x(tEnd));
  svg("path", { d: `${line} V ${y(0)} H ${x(points[0].t)} Z`, class: "area" }, chart);
  svg("path", { d: line, class: "coverage-line" }, chart);
  const goal = points.filter((p) => p.g !== null).map((p) => [x(p.t), y(p.g)]);
  if (goal.length) svg("path", { d: stepPath(goal, x(tEnd)), class: "goal-line" }, chart);
  drawPointMarks(chart, points, x, y);
}

/** A step line through [x, y] pairs, held flat to `xEnd`. */
function stepPath(xy, xEnd) {
  let d = `M ${xy[0][0].toFixed(1)} ${xy[0][1].toFixed(1)}`;
  for (let i = 1; i < xy.length; i++) {
    d += ` H ${xy[i][0].toFixed(1)} V ${xy[i][1].toFixed(1)}`;
  }
  return d + ` H ${Math.max(xEnd, xy[xy.length - 1][0]).toFixed(1)}`;
}

function drawAxes(chart, g) {
  const axes = svg("g", { class: "axes" }, chart);
  for (const p of [0, 0.25, 0.5, 0.75, 1]) {
    svg("line", { x1: g.L, x2: g.W - g.R, y1: g.y(p), y2: g.y(p), class: "grid" }, axes);
    svg("text", { x: g.L - 6, y: g.y(p) + 4, class: "tick y" }, axes, p.toFixed(2));
  }
  for (let t = 0; t <= g.xMax + 1e-9; t += g.step) {
    svg("line", { x1: g.x(t), x2: g.x(t), y1: g.y(0), y2: g.y(0) + 4, class: "axis" }, axes);
    svg("text", { x: g.x(t), y: g.y(0) + 17, class: "tick x" }, axes, +t.toFixed(3));
  }
  svg("line", { x1: g.L, x2: g.W - g.R, y1: g.y(0), y2: g.y(0), class: "axis" }, axes);
  svg("text", { x: g.W - g.R, y: g.H - 2, class: "axis-label" }, axes, "seconds");
}

/** One circle per point (evenly thinned out past MAX_POINT_MARKS). */
function drawPointMarks(chart, points, x, y) {
  const marks = svg("g", { class: "points" }, chart);
  const stride = Math.ceil(points.length / MAX_POINT_MARKS);
  points.forEach((p, i) => {
    if (i % stride && i !== points.length - 1) return;
    const dot = svg("circle", { cx: x(p.t), cy: y(p.c), r: 2.6, class: "point" }, marks);
    tip(dot, `${p.t.toFixed(2)} s: coverage ${fmtPct(p.c)}` +
        (p.g !== null ? `, goal probability ${fmtPct(p.g)}` : ""));
  });
}
