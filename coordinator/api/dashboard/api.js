// Requests: fetch with the bearer token; a 401 asks for the token (the token form). The token
// also comes from the URL fragment (#token=...&problem=...) and is kept for the tab.

import { $, html } from "./dom.js";
import { renderMessage } from "./message.js";
import { state } from "./state.js";

const TOKEN_KEY = "stamp-token";

export class HttpError extends Error {
  constructor(status, message) {
    super(message);
    this.status = status;
  }
}

/** fetch(path) with the token; throws HttpError(401) after showing the token form. */
export async function api(path, options = {}) {
  const headers = new Headers(options.headers || {});
  if (state.token) headers.set("Authorization", `Bearer ${state.token}`);
  const response = await fetch(path, { ...options, headers, cache: "no-store" });
  if (response.status === 401) {
    askToken();
    throw new HttpError(401, "token needed");
  }
  return response;
}

/** The JSON answer of GET `path`; throws HttpError with the server's detail otherwise. */
export async function getJson(path) {
  const response = await api(path);
  if (!response.ok) throw new HttpError(response.status, await detailOf(response));
  return response.json();
}

export async function detailOf(response) {
  try {
    const body = await response.json();
    if (typeof body.detail === "string") return body.detail;
    return `${response.status} ${JSON.stringify(body.detail || body)}`;
  } catch (_) {
    return `${response.status} ${response.statusText}`;
  }
}

// ---------------------------------------------------------------------------------------------
// The token

function askToken() {
  if (state.needToken) return;
  state.needToken = true;
  const form = $("token-form");
  form.hidden = false;
  $("token-input").focus();
  for (const id of ["problems", "workers"]) {
    const list = $(id);
    if (!list.querySelector("[data-id], [data-worker]")) {
      list.replaceChildren(html("li", "empty", "waiting for the token"));
    }
  }
  renderMessage();
}

/** The token form: keep the token for this tab and start over with it (`restart`). */
export function watchTokenForm(restart) {
  $("token-form").addEventListener("submit", (event) => {
    event.preventDefault();
    const value = $("token-input").value.trim();
    if (!value) return;
    useToken(value);
    $("token-input").value = "";
    $("token-form").hidden = true;
    state.needToken = false;
    renderMessage();
    restart();
  });
}

function useToken(value) {
  state.token = value;
  try {
    sessionStorage.setItem(TOKEN_KEY, value);
  } catch (_) { /* storage refused: keep it in memory */ }
}

/** The token kept for this tab, if any. */
export function restoreToken() {
  try {
    state.token = sessionStorage.getItem(TOKEN_KEY);
  } catch (_) { /* no storage */ }
}

// ---------------------------------------------------------------------------------------------
// The URL fragment: #token=...&problem=...

/** Take the token out of the fragment (and use it); the problem it names, if any. */
export function readHash() {
  const params = new URLSearchParams(location.hash.replace(/^#/, ""));
  const token = params.get("token");
  if (token) {
    useToken(token);
    params.delete("token");  // keep the token out of the address bar and history
    const rest = params.toString();
    history.replaceState(null, "", location.pathname + location.search + (rest ? "#" + rest : ""));
  }
  return params.get("problem");
}
