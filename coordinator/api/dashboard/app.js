// The stamp dashboard: problems, workers, and for the selected problem its live coverage
// (Server-Sent Events read with fetch, so the bearer token can go along), its scene seen from
// above and its policy DAG. Native ES modules (ES2020), no dependencies, no build step; every
// drawing is SVG made here. This module holds the selection, the polling and the wiring.

import { getJson, readHash, restoreToken, watchTokenForm } from "./api.js";
import { addPoint, renderChart, seedPoints } from "./chart.js";
import { refreshDag, renderDag } from "./dag.js";
import { $, errorText } from "./dom.js";
import { followEvents } from "./events.js";
import { mergeFacts, renderFacts, showDetailError } from "./facts.js";
import { markSelected, refreshWorkers, renderProblems } from "./lists.js";
import { renderMessage, setError } from "./message.js";
import { loadScene } from "./scene.js";
import { ACTIVE, state } from "./state.js";

const POLL_MS = 2000;          // problems and workers

// ---------------------------------------------------------------------------------------------
// Problems and workers, polled

async function refreshProblems() {
  try {
    const page = await getJson("/v1/problems?limit=100");
    renderProblems(page, choose);
    setError("problems", null);
    state.updatedAt = new Date();
    const newest = page.items[0];
    if (state.auto && newest && newest.id !== state.selected) select(newest.id, false);
    const mine = page.items.find((item) => item.id === state.selected);
    // While the stream is live it is the source of truth; otherwise the list is.
    if (mine && (state.streamState !== "live" || !ACTIVE.has(mine.status))) mergeFacts(mine);
  } catch (error) {
    if (error.status !== 401) setError("problems", `problems: ${errorText(error)}`);
  }
}

function refreshLists() {
  return Promise.allSettled([refreshProblems(), refreshWorkers()]);
}

async function pollLoop() {
  await refreshLists();
  renderMessage();
  setTimeout(pollLoop, POLL_MS);
}

/** A click on a problem: select it through the URL fragment (so it can be bookmarked). */
function choose(id) {
  if (location.hash === `#problem=${encodeURIComponent(id)}`) select(id, true);
  else location.hash = `problem=${encodeURIComponent(id)}`;
}

// ---------------------------------------------------------------------------------------------
// The selected problem

/** Select problem `id` (`explicit`: by the user, which stops following the newest). */
function select(id, explicit) {
  if (explicit) state.auto = false;
  if (id === state.selected) return;
  state.selected = id;
  reselect();
}

/** Start over with the selected problem: facts, chart, scene, DAG, event stream. */
function reselect() {
  const gen = ++state.gen;
  if (state.stream) state.stream.abort();
  clearTimeout(state.dagTimer);
  state.facts = { id: state.selected };
  state.points = [];
  ["detail", "scene", "dag", "stream"].forEach((source) => setError(source, null));
  markSelected();
  renderFacts();
  renderChart();
  $("scene").replaceChildren();
  $("dag").replaceChildren();
  state.dag = null;
  $("scene-note").textContent = "loading…";
  $("dag-note").textContent = "loading…";
  $("dag-info").textContent = "";
  loadProblem(gen);
}

async function loadProblem(gen) {
  const id = state.selected;
  const path = `/v1/problems/${encodeURIComponent(id)}`;
  try {
    const view = await getJson(path);
    if (gen !== state.gen) return;
    seedPoints(view);
    mergeFacts(view);
  } catch (error) {
    if (gen !== state.gen) return;
    if (error.status !== 401) showDetailError(errorText(error));
    return;
  }
  loadScene(gen);
  refreshDag(gen);
  followEvents(gen, onEvent);
}

/** One event of the selected problem's stream. */
function onEvent(event) {
  let data;
  try {
    data = JSON.parse(event.data);
  } catch (_) {
    return;
  }
  if (event.event === "status") {
    mergeFacts({ status: data.status });
  } else if (event.event === "snapshot") {
    if (data.status !== "queued") addPoint(data.elapsed, data.coverage, data.goal_probability);
    mergeFacts(data);
  } else if (event.event === "done") {
    addPoint(data.time_s, data.coverage, data.goal_probability);
    mergeFacts(data);
    refreshDag(state.gen, true);
    refreshLists();
  }
}

// ---------------------------------------------------------------------------------------------
// The URL fragment and the token form

function onHashChange() {
  const hadToken = /(^#|&)token=/.test(location.hash);
  const problem = readHash();
  if (hadToken && state.needToken) {
    state.needToken = false;
    $("token-form").hidden = true;
    refreshLists();
  }
  if (problem) select(problem, true);
  else state.auto = true;
}

/** A token given through the form: start over with it. */
function onToken() {
  refreshLists();
  if (state.selected) reselect();
}

// ---------------------------------------------------------------------------------------------
// Start

function start() {
  window.addEventListener("error", (event) => setError("page", `page error: ${event.message}`));
  window.addEventListener("unhandledrejection",
                          (event) => setError("page", `page error: ${errorText(event.reason)}`));
  restoreToken();
  const problem = readHash();
  watchTokenForm(onToken);
  window.addEventListener("hashchange", onHashChange);
  window.addEventListener("resize", () => { if (state.dag) renderDag(state.dag); });
  renderFacts();
  renderChart();
  if (problem) select(problem, true);
  pollLoop();
}

start();
