// The side panels: the problems (newest first) and the workers.

import { getJson } from "./api.js";
import { $, errorText, fmtPct, fmtTime, html } from "./dom.js";
import { setError } from "./message.js";
import { state } from "./state.js";

function statusBadge(status, parent, id = null) {
  const badge = html("span", `badge status-${status}`, status, parent);
  if (id) badge.id = id;
  return badge;
}

/** The problems list; `onChoose(id)` on a click (or Enter) on a problem. */
export function renderProblems(page, onChoose) {
  const list = $("problems");
  list.replaceChildren();
  $("problems-count").textContent = page.total ? `(${page.total})` : "";
  if (!page.items.length) html("li", "empty", "no problems yet", list);
  for (const item of page.items) {
    const row = html("li", item.id === state.selected ? "problem selected" : "problem", null, list);
    row.dataset.id = item.id;
    row.tabIndex = 0;
    const head = html("div", "problem-head", null, row);
    html("span", "mono", item.id, head);
    const badge = statusBadge(item.status, head);
    badge.classList.add("status");
    html("div", "problem-name",
         `${item.domain} / ${item.problem || "–"} · seed ${item.seed}`, row);
    const bar = html("div", "bar", null, row);
    html("div", "bar-fill", null, bar).style.width = `${Math.round(100 * item.coverage)}%`;
    html("div", "problem-meta", `${fmtPct(item.coverage)} · ${item.refined_paths}/` +
         `${item.total_paths} paths · ${fmtTime(item.time_s)}`, row);
    row.addEventListener("click", () => onChoose(item.id));
    row.addEventListener("keydown", (event) => { if (event.key === "Enter") onChoose(item.id); });
  }
}

/** Mark the selected problem's row. */
export function markSelected() {
  for (const row of document.querySelectorAll("#problems .problem")) {
    row.classList.toggle("selected", row.dataset.id === state.selected);
  }
}

export async function refreshWorkers() {
  try {
    renderWorkers(await getJson("/v1/workers"));
    setError("workers", null);
  } catch (error) {
    if (error.status !== 401) setError("workers", `workers: ${errorText(error)}`);
  }
}

function renderWorkers(rows) {
  const list = $("workers");
  list.replaceChildren();
  $("workers-count").textContent = `(${rows.length})`;
  if (!rows.length) html("li", "empty", "no workers online", list);
  for (const worker of rows) {
    const row = html("li", "worker", null, list);
    row.dataset.worker = worker.worker_id;
    const head = html("div", "problem-head", null, row);
    html("span", "mono", worker.worker_id, head);
    statusBadge(worker.state, head);
    const where = worker.host ? `${worker.host}:${worker.pid ?? "?"}` : "";
    html("div", "problem-meta", `${where} · ${worker.jobs_done} jobs · busy ` +
         `${fmtTime(worker.busy_s)}`, row);
    if (worker.problem) {
      const on = html("div", "problem-meta", "on ", row);
      const link = html("a", "mono", worker.problem, on);
      link.href = `#problem=${encodeURIComponent(worker.problem)}`;
    }
  }
}
