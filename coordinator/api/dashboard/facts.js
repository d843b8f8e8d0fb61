// The selected problem's facts: the detail panel's title, status badge, numbers and errors.

import { $, fmtPct, fmtTime } from "./dom.js";
import { state } from "./state.js";

export function showDetailError(text) {
  const box = $("detail-error");
  box.textContent = text;
  box.hidden = !text;
}

/** Merge fresh numbers (a view, a list item, a snapshot or `done`) into the facts. */
export function mergeFacts(data) {
  const facts = state.facts;
  for (const key of ["domain", "problem", "seed", "status", "coverage", "goal_probability",
                     "refined_paths", "total_paths", "workers", "jobs_in_flight", "error"]) {
    if (data[key] !== undefined) facts[key] = data[key];
  }
  const time = data.time_s !== undefined ? data.time_s : data.elapsed;
  if (typeof time === "number") facts.time = time;
  renderFacts();
}

export function renderFacts() {
  const f = state.facts;
  $("detail-title").textContent = f.domain
    ? `${f.domain} / ${f.problem || "–"} · seed ${f.seed}  (${f.id})`
    : f.id ? `problem ${f.id}` : "No problem selected";
  const badge = $("status");
  badge.textContent = f.status || "–";
  badge.className = `badge status-${f.status || "none"}`;
  $("fact-coverage").textContent = fmtPct(f.coverage);
  $("fact-goal").textContent = fmtPct(f.goal_probability);
  $("fact-paths").textContent = f.total_paths !== undefined
    ? `${f.refined_paths} / ${f.total_paths}` : "–";
  $("fact-time").textContent = fmtTime(f.time);
  $("fact-workers").textContent = f.workers ?? "–";
  $("fact-jobs").textContent = f.jobs_in_flight ?? "–";
  showDetailError(f.error || "");
  $("stream-state").textContent = state.streamState;
}

export function setStreamState(value) {
  state.streamState = value;
  $("stream-state").textContent = value;
}
