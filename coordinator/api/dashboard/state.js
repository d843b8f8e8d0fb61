// The dashboard's shared mutable state: one object every module reads and writes.

export const ACTIVE = new Set(["queued", "running"]);

export const state = {
  token: null,
  selected: null,   // the selected problem's id
  auto: true,       // the selection follows the newest problem
  gen: 0,           // bumped on every (re)selection: stale answers are dropped
  facts: {},        // what is known of the selected problem
  points: [],       // chart points: {t, c (coverage), g (goal probability or null)}
  stream: null,     // the AbortController of the event stream
  streamState: "",  // "", "connecting", "live", "reconnecting", "ended"
  dagTimer: null,
  dagBusy: false,
  dag: null,        // the DAG drawn last (redrawn when the window resizes)
  errors: {},       // source -> message, shown in the status line
  needToken: false,
  updatedAt: null,
};
