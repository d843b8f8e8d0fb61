// The status line: connected, the errors of each source, or a request for the token.

import { $ } from "./dom.js";
import { state } from "./state.js";

export function setError(source, message) {
  if (message) state.errors[source] = message;
  else delete state.errors[source];
  renderMessage();
}

export function renderMessage() {
  const box = $("message");
  const errors = Object.values(state.errors);
  if (state.needToken) {
    box.textContent = state.token ? "The token was refused." : "This service needs a token.";
    box.className = "message warn";
  } else if (errors.length) {
    box.textContent = errors.join(" · ");
    box.className = "message error";
  } else {
    const at = state.updatedAt ? state.updatedAt.toLocaleTimeString() : "…";
    box.textContent = `connected · updated ${at}`;
    box.className = "message ok";
  }
}
