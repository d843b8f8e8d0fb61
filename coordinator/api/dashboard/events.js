// The event stream: fetch + ReadableStream (so the bearer token can go along), with
// text/event-stream parsed here.

import { api, detailOf, HttpError } from "./api.js";
import { errorText, sleep } from "./dom.js";
import { setStreamState } from "./facts.js";
import { setError } from "./message.js";
import { state } from "./state.js";

const RECONNECT_MS = 1000;     // wait before resuming an event stream

/** Follow the selected problem's events until `done` (resuming with Last-Event-ID), calling
 * `onEvent({event, data, id})` for each. */
export async function followEvents(gen, onEvent) {
  const path = `/v1/problems/${encodeURIComponent(state.selected)}/events`;
  let lastId = null;
  let done = false;
  while (gen === state.gen && !done) {
    const controller = new AbortController();
    state.stream = controller;
    setStreamState(lastId ? "reconnecting" : "connecting");
    try {
      const headers = { Accept: "text/event-stream" };
      if (lastId !== null) headers["Last-Event-ID"] = lastId;
      const response = await api(path, { headers, signal: controller.signal });
      if (!response.ok) throw new HttpError(response.status, await detailOf(response));
      setStreamState("live");
      setError("stream", null);
      await readEvents(response.body, (event) => {
        if (gen !== state.gen) return;
        if (event.id !== null) lastId = event.id;
        if (event.event === "done") done = true;
        onEvent(event);
      });
    } catch (error) {
      if (gen !== state.gen || error.name === "AbortError") return;
      if (error.status === 401 || error.status === 404) { setStreamState(""); return; }
      setError("stream", `events: ${errorText(error)}`);
    }
    if (!done && gen === state.gen) {
      setStreamState("reconnecting");
      await sleep(RECONNECT_MS);
    }
  }
  if (gen === state.gen) setStreamState("ended");
}

/** Read a text/event-stream body, calling `onEvent({event, data, id})` for each event. */
export async function readEvents(body, onEvent) {
  const reader = body.pipeThrough(new TextDecoderStream()).getReader();
  const parser = eventParser(onEvent);
  for (;;) {
    const { value, done } = await reader.read();
    if (done) return;  // an unfinished event at the end is dropped, as EventSource does
    parser.push(value);
  }
}

/** A text/event-stream parser: push text chunks, get whole events. */
export function eventParser(onEvent) {
  let buffer = "";
  let type = "";
  let data = [];
  let id = null;  // the last event id persists across events
  function line(text) {
    if (text === "") {  // a blank line ends the event
      if (data.length) onEvent({ event: type || "message", data: data.join("\n"), id });
      type = "";
      data = [];
      return;
    }
    if (text.startsWith(":")) return;  // a comment (keep-alive ping)
    const colon = text.indexOf(":");
    const field = colon < 0 ? text : text.slice(0, colon);
    let value = colon < 0 ? "" : text.slice(colon + 1);
    if (value.startsWith(" ")) value = value.slice(1);
    if (field === "event") type = value;
    else if (field === "data") data.push(value);
    else if (field === "id" && !value.includes("\0")) id = value;
  }
  return {
    push(chunk) {
      buffer += chunk;
      for (;;) {
        const match = /\r\n|\r|\n/.exec(buffer);
        if (!match) return;
        // a "\r" at the very end may be half of a "\r\n" split across chunks
        if (match[0] === "\r" && match.index === buffer.length - 1) return;
        line(buffer.slice(0, match.index));
        buffer = buffer.slice(match.index + match[0].length);
      }
    },
  };
}
