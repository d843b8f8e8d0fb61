// The policy DAG: fetched (again while the problem runs), laid out in layers by depth, drawn.

import { api, detailOf, HttpError } from "./api.js";
import { $, errorText, svg, tip } from "./dom.js";
import { setError } from "./message.js";
import { ACTIVE, state } from "./state.js";

const DAG_MS = 3000;           // the DAG of a running problem
const MAX_DAG_NODES = 400;     // nodes drawn at most

/** Fetch and draw the DAG; again in DAG_MS while the problem runs (not when `final`). */
export async function refreshDag(gen, final = false) {
  clearTimeout(state.dagTimer);
  if (state.dagBusy) {  // one at a time: try again shortly
    state.dagTimer = setTimeout(() => refreshDag(gen, final), 300);
    return;
  }
  state.dagBusy = true;
  try {
    const response = await api(`/v1/problems/${encodeURIComponent(state.selected)}/dag`);
    if (gen !== state.gen) return;
    if (response.status === 409) {
      state.dag = null;
      $("dag").replaceChildren();
      $("dag-note").textContent = "no policy yet";
      $("dag-info").textContent = "";
    } else if (!response.ok) {
      throw new HttpError(response.status, await detailOf(response));
    } else {
      renderDag(await response.json());
    }
    setError("dag", null);
  } catch (error) {
    if (gen === state.gen && error.status !== 401) setError("dag", `DAG: ${errorText(error)}`);
  } finally {
    state.dagBusy = false;
  }
  if (gen === state.gen && !final && ACTIVE.has(state.facts.status || "queued")) {
    state.dagTimer = setTimeout(() => refreshDag(gen), DAG_MS);
  }
}

/** Nodes placed in layers by depth, each layer ordered by its parents' positions. */
function layoutDag(dag) {
  const reachable = dag.nodes.filter((n) => n.depth !== null && n.depth !== undefined);
  reachable.sort((a, b) => a.depth - b.depth || a.id - b.id);
  const shown = reachable.slice(0, MAX_DAG_NODES);
  const parents = new Map();
  for (const e of dag.edges) {
    if (!parents.has(e.to)) parents.set(e.to, []);
    parents.get(e.to).push(e.from);
  }
  const layers = [];
  for (const n of shown) (layers[n.depth] = layers[n.depth] || []).push(n);
  const pos = new Map();
  const DX = 16, PAD = 18;
  const DY = Math.max(26, Math.min(46, 440 / Math.max(1, layers.length - 1)));
  const widest = Math.max(1, ...layers.map((layer) => (layer || []).length));
  const width = Math.max(360, widest * DX + 2 * PAD);
  layers.forEach((layer, depth) => {
    if (!layer) return;
    const key = (n) => {
      const xs = (parents.get(n.id) || []).filter((p) => pos.has(p)).map((p) => pos.get(p)[0]);
      return xs.length ? xs.reduce((a, b) => a + b, 0) / xs.length : Infinity;
    };
    const keyed = layer.map((n) => [key(n), n]).sort((a, b) => a[0] - b[0] || a[1].id - b[1].id);
    keyed.forEach(([, n], i) => {
      pos.set(n.id, [width / 2 + (i - (keyed.length - 1) / 2) * DX, PAD + depth * DY]);
    });
  });
  return { shown, pos, width, height: PAD * 2 + Math.max(0, layers.length - 1) * DY,
           left: dag.nodes.length - shown.length };
}

export function renderDag(dag) {
  state.dag = dag;
  const view = $("dag");
  view.replaceChildren();
  const { shown, pos, width, height, left } = layoutDag(dag);
  // Shrink a wide DAG to the panel, down to 45 % of its size; past that, scroll.
  const room = view.parentElement.clientWidth || width;
  const drawnWidth = Math.min(width, Math.max(room, width * 0.45));
  view.setAttribute("width", Math.floor(drawnWidth));
  view.setAttribute("height", Math.ceil((height * drawnWidth) / width));
  view.setAttribute("viewBox", `0 0 ${width} ${height}`);
  const edges = svg("g", { class: "edges" }, view);
  let refined = 0;
  for (const e of dag.edges) {
    if (e.refined) refined++;
    const a = pos.get(e.from), b = pos.get(e.to);
    if (!a || !b) continue;
    const midY = (a[1] + b[1]) / 2;
    const path = svg("path", {
      d: `M ${a[0]} ${a[1]} C ${a[0]} ${midY} ${b[0]} ${midY} ${b[0]} ${b[1]}`,
      class: `edge ${e.refined ? "refined" : "unrefined"}`,
      "stroke-width": (0.8 + 2.2 * (e.probability || 0)).toFixed(2),
    }, edges);
    tip(path, `${e.action} → ${e.outcome} (p = ${(+e.probability).toFixed(3)})` +
        (e.refined ? ", refined" : ", not refined"));
  }
  const nodes = svg("g", { class: "nodes" }, view);
  for (const n of shown) {
    const [x, y] = pos.get(n.id);
    const kind = n.leaf || "inner";
    const dot = svg("circle", { cx: x, cy: y, r: n.id === dag.root ? 7 : 5,
      class: `node ${kind}${n.id === dag.root ? " root" : ""}`, "data-node": n.id }, nodes);
    tip(dot, `node ${n.id} · depth ${n.depth}\n${n.action || (n.leaf ? `leaf: ${n.leaf}` : "")}`);
  }
  $("dag-info").textContent = `${dag.nodes.length} nodes · ${dag.edges.length} edges · ` +
    `${refined} refined`;
  $("dag-note").textContent = left > 0
    ? `showing the first ${shown.length} nodes by depth; ${left} left out` : "";
}
