// Small helpers shared by the dashboard's modules: elements, SVG, formatting.

const SVG_NS = "http://www.w3.org/2000/svg";

export const $ = (id) => document.getElementById(id);
export const sleep = (ms) => new Promise((resolve) => setTimeout(resolve, ms));

/** An SVG element with attributes (and optional text), appended to `parent` when given. */
export function svg(tag, attrs = {}, parent = null, text = null) {
  const node = document.createElementNS(SVG_NS, tag);
  for (const [key, value] of Object.entries(attrs)) {
    if (value !== null && value !== undefined) node.setAttribute(key, String(value));
  }
  if (text !== null) node.textContent = text;
  if (parent) parent.appendChild(node);
  return node;
}

/** An HTML element with a class and text, appended to `parent` when given. */
export function html(tag, cls = "", text = null, parent = null) {
  const node = document.createElement(tag);
  if (cls) node.className = cls;
  if (text !== null) node.textContent = text;
  if (parent) parent.appendChild(node);
  return node;
}

/** A <title> tooltip on an SVG element. */
export function tip(node, text) {
  svg("title", {}, node, text);
  return node;
}

export function fmtPct(x) {
  if (typeof x !== "number") return "–";
  const pct = x * 100;
  return (pct > 99.9 && pct < 100 ? pct.toFixed(3) : pct.toFixed(1)) + " %";
}

export function fmtTime(s) {
  if (typeof s !== "number") return "–";
  if (s < 60) return s.toFixed(1) + " s";
  if (s < 3600) return `${Math.floor(s / 60)} min ${Math.round(s % 60)} s`;
  return `${Math.floor(s / 3600)} h ${Math.round((s % 3600) / 60)} min`;
}

/** A CSS color from [r, g, b, a] in 0..1 (alpha returned apart). */
export function rgb(color, factor = 1) {
  const channels = (color || [0.6, 0.6, 0.6]).slice(0, 3);
  const [r, g, b] = channels.map((v) => Math.round(255 * Math.min(1, v * factor)));
  return `rgb(${r},${g},${b})`;
}

/** A step of 1, 2 or 5 times a power of ten, near `raw`. */
export function niceStep(raw) {
  const power = Math.pow(10, Math.floor(Math.log10(raw)));
  const unit = raw / power;
  return power * (unit < 1.5 ? 1 : unit < 3.5 ? 2 : unit < 7.5 ? 5 : 10);
}

export function errorText(error) {
  return error && error.message ? error.message : String(error);
}
