// The scene, seen from above: one shape per body, the robot's base, labels and a scale bar.

import { getJson } from "./api.js";
import { $, errorText, niceStep, rgb, svg, tip } from "./dom.js";
import { setError } from "./message.js";
import { state } from "./state.js";

export async function loadScene(gen) {
  try {
    const scene = await getJson(`/v1/problems/${encodeURIComponent(state.selected)}/scene`);
    if (gen !== state.gen) return;
    renderScene(scene);
    setError("scene", null);
  } catch (error) {
    if (gen !== state.gen) return;
    $("scene-note").textContent = error.status === 401 ? "" : `no scene: ${errorText(error)}`;
  }
}

/** Yaw (rotation about z) of a quaternion [qx, qy, qz, qw]. */
function yawOf(pose) {
  const [, , , qx = 0, qy = 0, qz = 0, qw = 1] = pose || [];
  return Math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz));
}

/** A body's footprint on the x-y plane: centre, half extents of its bounding box, top. */
function footprint(body) {
  const shape = body.shape || {};
  const [px = 0, py = 0, pz = 0] = body.pose || [];
  const yaw = yawOf(body.pose);
  const fp = { body, shape, x: px, y: py, yaw, kind: shape.type, top: pz };
  if (shape.type === "box") {
    const [hx, hy, hz] = shape.half_extents || [0, 0, 0];
    const c = Math.abs(Math.cos(yaw)), s = Math.abs(Math.sin(yaw));
    Object.assign(fp, { hx, hy, ex: hx * c + hy * s, ey: hx * s + hy * c, top: pz + hz });
  } else if (shape.type === "cylinder" || shape.type === "sphere") {
    const r = shape.radius || 0;
    const top = pz + (shape.type === "sphere" ? r : (shape.height || 0) / 2);
    Object.assign(fp, { r, ex: r, ey: r, top });
  } else {
    Object.assign(fp, { kind: "marker", ex: 0.04, ey: 0.04 });
  }
  return fp;
}

function extentOf(items) {
  const box = { x0: Infinity, y0: Infinity, x1: -Infinity, y1: -Infinity };
  for (const f of items) {
    box.x0 = Math.min(box.x0, f.x - f.ex);
    box.x1 = Math.max(box.x1, f.x + f.ex);
    box.y0 = Math.min(box.y0, f.y - f.ey);
    box.y1 = Math.max(box.y1, f.y + f.ey);
  }
  return box;
}

const areaOf = (b) => Math.max(0, b.x1 - b.x0) * Math.max(0, b.y1 - b.y0);

/** Fixed boxes much larger than everything else (floors): drawn faint, not fitted. */
function floorLike(items) {
  return new Set(items.filter((f) => {
    if (f.kind !== "box" || f.body.movable) return false;
    const others = items.filter((o) => o !== f);
    return others.length > 0 && 4 * f.ex * f.ey > 4 * areaOf(extentOf(others));
  }));
}

function renderScene(scene) {
  const view = $("scene");
  view.replaceChildren();
  const items = (scene.bodies || []).map(footprint);
  const robot = scene.robot || null;
  const floors = floorLike(items);
  const fitted = items.filter((f) => !floors.has(f));
  if (robot && robot.base_pose) {
    fitted.push({ x: robot.base_pose[0], y: robot.base_pose[1], ex: 0.1, ey: 0.1 });
  }
  const box = extentOf(fitted.length ? fitted : items);
  if (!isFinite(box.x0)) {
    $("scene-note").textContent = "the scene has no bodies";
    return;
  }
  const spanX = Math.max(box.x1 - box.x0, 0.2), spanY = Math.max(box.y1 - box.y0, 0.2);
  const W = 400, H = Math.round(Math.min(520, Math.max(240, (W * spanY) / spanX))), pad = 24;
  const k = Math.min((W - 2 * pad) / spanX, (H - 2 * pad) / spanY);
  const cx = (box.x0 + box.x1) / 2, cy = (box.y0 + box.y1) / 2;
  const toScreen = (x, y) => [W / 2 + (x - cx) * k, H / 2 - (y - cy) * k];
  view.setAttribute("viewBox", `0 0 ${W} ${H}`);
  const order = [...floors, ...items.filter((f) => !floors.has(f)).sort((a, b) => a.top - b.top)];
  const shapes = svg("g", { class: "bodies" }, view);
  const labels = svg("g", { class: "labels" }, view);
  const wanted = order.map((f) => drawBody(shapes, f, toScreen, k, floors.has(f)));
  const taken = robot ? [drawRobot(view, robot, toScreen)] : [];
  placeLabels(labels, wanted.filter(Boolean), taken);
  drawScaleBar(view, k, H);
  const faint = [...floors].map((f) => f.body.name).join(", ");
  const hidden = floors.size ? ` · ${faint} drawn faint` : "";
  $("scene-note").textContent = `${items.length} bodies${hidden}`;
}

/** One shape (class "body") per body; the label a movable or marker body wants, if any. */
function drawBody(shapes, f, toScreen, k, faint) {
  const [sx, sy] = toScreen(f.x, f.y);
  const color = f.body.color || [0.6, 0.6, 0.6, 1];
  const attrs = {
    class: `body ${f.body.movable ? "movable" : "fixed"}${faint ? " faint" : ""}`,
    "data-body": f.body.name, fill: rgb(color), stroke: rgb(color, 0.6),
    "fill-opacity": faint ? 0.25 : (color[3] ?? 1),
  };
  let node;
  let radius;
  if (f.kind === "box") {
    const w = 2 * f.hx * k, h = 2 * f.hy * k;
    node = svg("rect", { ...attrs, x: -w / 2, y: -h / 2, width: w, height: h,
      transform: `translate(${sx.toFixed(1)} ${sy.toFixed(1)}) ` +
                 `rotate(${((-f.yaw * 180) / Math.PI).toFixed(2)})` },
    shapes);
    radius = Math.max(w, h) / 2;
  } else if (f.kind === "cylinder" || f.kind === "sphere") {
    radius = Math.max(f.r * k, 2);
    node = svg("circle", { ...attrs, cx: sx, cy: sy, r: radius }, shapes);
  } else {
    radius = 7;
    node = svg("path", { ...attrs, class: `${attrs.class} marker`,
      d: `M ${sx} ${sy - 7} L ${sx + 7} ${sy} L ${sx} ${sy + 7} L ${sx - 7} ${sy} Z` }, shapes);
  }
  const shape = f.shape.type === "urdf" ? `urdf ${f.shape.path}` : f.shape.type || "shape";
  tip(node, `${f.body.name} (${shape}${f.body.movable ? ", movable" : ""})`);
  if (!f.body.movable && f.kind !== "marker") return null;
  return { text: f.body.name, sx, sy, radius, inside: f.kind === "box" };
}

/** Labels placed greedily where they overlap no label placed before them: above a body,
 * below, right, left (inside a box: its middle, then just above or below it). */
function placeLabels(group, wanted, taken) {
  const overlaps = (a, b) => a.x0 < b.x1 && b.x0 < a.x1 && a.y0 < b.y1 && b.y0 < a.y1;
  for (const q of wanted) {
    const w = 6 * q.text.length + 4, h = 12, r = q.radius + 3;
    const spots = q.inside
      ? [[0, 0], [0, -h], [0, h]]
      : [[0, -r - h / 2], [0, r + h / 2], [r + w / 2, 0], [-r - w / 2, 0]];
    const boxes = spots.map(([dx, dy]) => ({ x0: q.sx + dx - w / 2, x1: q.sx + dx + w / 2,
                                             y0: q.sy + dy - h / 2, y1: q.sy + dy + h / 2 }));
    const box = boxes.find((b) => !taken.some((t) => overlaps(b, t))) || boxes[0];
    taken.push(box);
    svg("text", { x: (box.x0 + box.x1) / 2, y: box.y1 - 3, class: "label" }, group, q.text);
  }
}

/** The robot's base: a ring with a heading tick, and its name; the room they take. */
function drawRobot(view, robot, toScreen) {
  const pose = robot.base_pose || [0, 0, 0, 0, 0, 0, 1];
  const [sx, sy] = toScreen(pose[0], pose[1]);
  const yaw = yawOf(pose);
  const g = svg("g", { class: "robot", transform: `translate(${sx} ${sy})` }, view);
  tip(g, `robot ${robot.name || ""} (${robot.kind || "?"})`);
  svg("circle", { r: 9 }, g);
  svg("line", { x1: 0, y1: 0, x2: 14 * Math.cos(yaw), y2: -14 * Math.sin(yaw) }, g);
  const name = robot.name || "robot";
  svg("text", { x: 0, y: 23, class: "label robot-label" }, g, name);
  const w = 6 * name.length + 4;  // the room its label takes, for placeLabels
  return { x0: sx - w / 2, x1: sx + w / 2, y0: sy - 10, y1: sy + 26 };
}

function drawScaleBar(view, k, H) {
  const metres = niceStep(60 / k);
  const px = metres * k;
  const g = svg("g", { class: "scale", transform: `translate(12 ${H - 12})` }, view);
  svg("path", { d: `M 0 -4 V 0 H ${px} V -4` }, g);
  const text = metres >= 1 ? `${metres} m` : `${Math.round(metres * 100)} cm`;
  svg("text", { x: px + 6, y: 0 }, g, text);
}
