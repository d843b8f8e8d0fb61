"""The service's view of its problems: one record each, its event stream, and its persistence.

The :class:`ProblemHub` is the scheduler's listener (it hears every snapshot and every end, in
the scheduler's thread) and what the HTTP layer reads (in its threads), under one lock:

- a :class:`ProblemRecord` per problem: request, status, times, the last snapshot, the coverage
  timeline, the summary and error once it has ended;
- its **events**, numbered from 1 in order: ``status`` (every change of status), ``snapshot``
  (every coverage change, at most one per :data:`SNAPSHOT_INTERVAL_S`: a snapshot arriving
  sooner waits, and a later one replaces it, until the interval has passed; the last one before
  an end is always sent) and a final ``done`` with the summary. Every event's data has ``t``,
  when it was sent (seconds since the epoch); a snapshot's also ``at``, when the scheduler
  published it (the two differ by the time it was held back). A reader asks for the events
  after the last id it has (:meth:`ProblemHub.events_after`), so a stream resumed with
  ``Last-Event-ID`` has no gaps; :data:`EVENT_LOG_GRACE_S` after a problem's end was stored,
  its log keeps only its last snapshot, status and ``done`` (with their ids): what a client
  resuming later needs is the end;
- persistence through one writer thread (``coordinator.store``), in order: the start, then the
  end with the summary, timeline and final policy file (exported and compressed there, off the
  scheduler's thread).
"""

from __future__ import annotations

import asyncio
import json
import logging
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from common.policy_file import policy_to_plain
from coordinator.policy_export import policy_file
from coordinator.scheduler import Problem
from coordinator.solve_state import SolveState
from coordinator.solve_types import FINAL_STATUSES, CoverageSnapshot
from coordinator.store import ProblemStore, StoredProblem

log = logging.getLogger(__name__)

SNAPSHOT_INTERVAL_S = 0.05
"""Least time between two ``snapshot`` events of one problem (at most 20 per second)."""
VIEW_MAX_AGE_S = 0.05
"""How long a running problem's cached view may be shown (its ``time_s`` goes on)."""
EVENT_LOG_GRACE_S = 60.0
"""How long an ended problem keeps its whole event log (then only its last events)."""


@dataclass(frozen=True)
class Event:
    """One server-sent event of a problem: id (from 1), kind, JSON-able data."""

    id: int
    kind: str
    data: dict[str, Any]


@dataclass
class ProblemRecord:
    """What the service knows of one problem (see the module docstring)."""

    id: str
    seq: int
    request: dict[str, Any]
    created_at: float
    status: str = "queued"
    started_at: float | None = None
    finished_at: float | None = None
    snapshot: dict[str, Any] | None = None
    timeline: list[list[float]] = field(default_factory=list)
    summary: dict[str, Any] | None = None
    error: str | None = None
    events: list[Event] = field(default_factory=list)
    state: SolveState | None = None
    """The live solve, until its end is stored."""
    stored: bool = False
    """Its end is in the database (the policy is read from there)."""
    has_policy: bool = False
    pending: dict[str, Any] | None = None
    """A snapshot held back by the rate limit."""
    last_snapshot_at: float = 0.0
    version: int = 0
    """Counts the changes of what :meth:`ProblemHub.view_json` shows (its cache key)."""
    cached: tuple[int, float, bytes] | None = None

    @property
    def ended(self) -> bool:
        return self.status in FINAL_STATUSES


class ProblemHub:
    """Records, events and persistence of the service's problems (see the module docstring).
    ``on_stored(problem_id)`` is called (in the writer's thread) once a problem's end is
    stored."""

    def __init__(self, store: ProblemStore, on_stored: Callable[[str], None] | None = None
                 ) -> None:
        self.store = store
        self.on_stored = on_stored
        self._lock = threading.Lock()
        self._records: dict[str, ProblemRecord] = {}
        self._waiters: dict[str, list[tuple[asyncio.AbstractEventLoop, asyncio.Event]]] = {}
        self._compact: list[tuple[float, ProblemRecord]] = []
        self._held: dict[str, ProblemRecord] = {}
        """The records with a snapshot held back by the rate limit."""
        self._writes: queue.SimpleQueue[Callable[[], None] | None] = queue.SimpleQueue()
        self._writer = threading.Thread(target=self._write_loop, name="stamp-store", daemon=True)
        self._writer.start()

    # -- records --------------------------------------------------------------------------------

    def create(self, problem_id: str, request: dict[str, Any]) -> ProblemRecord:
        """A new problem, stored before this returns (status ``queued``)."""
        created = time.time()
        seq = self.store.insert(problem_id, request, created)
        record = ProblemRecord(problem_id, seq, request, created)
        with self._lock:
            self._records[problem_id] = record
            self._append(record, "status", {"status": "queued"})
        return record

    def load(self, stored: StoredProblem) -> ProblemRecord:
        """A problem read back from the database at start-up (an ended one keeps its summary,
        timeline and policy; an unfinished one is queued again by the caller)."""
        record = ProblemRecord(stored.id, stored.seq, stored.request, stored.created_at)
        with self._lock:
            self._records[stored.id] = record
            if stored.status in FINAL_STATUSES:
                summary = stored.summary or {}
                record.status, record.summary, record.error = (stored.status, summary,
                                                               stored.error)
                record.started_at, record.finished_at = stored.started_at, stored.finished_at
                record.timeline, record.stored = stored.timeline, True
                record.has_policy = stored.has_policy
                record.snapshot = _snapshot_of_summary(summary)
                self._append(record, "snapshot", dict(record.snapshot))
                self._append(record, "status", {"status": stored.status})
                self._append(record, "done", self._done_data(record))
            else:
                self.store.requeued(stored.id)
                self._append(record, "status", {"status": "queued"})
        return record

    def fail(self, problem_id: str, error: str) -> None:
        """End a problem that cannot be solved at all (its request no longer builds)."""
        record = self._records[problem_id]
        with self._lock:
            record.status, record.error, record.finished_at = "failed", error, time.time()
            record.summary = {"status": "failed", "error": error}
            record.version += 1
            self._append(record, "status", {"status": "failed"})
            self._append(record, "done", self._done_data(record))
            record.stored = True
        self.store.finished(problem_id, "failed", record.summary, [], error, None,
                            record.finished_at)
        self._notify(problem_id)

    def get(self, problem_id: str) -> ProblemRecord | None:
        return self._records.get(problem_id)

    def view(self, problem_id: str) -> dict[str, Any] | None:
        """The problem as plain data (a consistent copy), or ``None`` if unknown."""
        with self._lock:
            record = self._records.get(problem_id)
            return None if record is None else _view(record, timeline=True)

    def view_json(self, problem_id: str, max_age: float = VIEW_MAX_AGE_S) -> bytes | None:
        """:meth:`view` as JSON bytes, made again only when the record changed or, while it
        runs (its time goes on), when the last one is ``max_age`` seconds old."""
        with self._lock:
            record = self._records.get(problem_id)
            if record is None:
                return None
            now = time.monotonic()
            cached = record.cached
            if cached is not None and cached[0] == record.version and (
                    record.ended or now - cached[1] < max_age):
                return cached[2]
            body = json.dumps(_view(record, timeline=True)).encode()
            record.cached = (record.version, now, body)
            return body

    def listing(self, status: str | None, limit: int, offset: int) -> tuple[list[dict], int]:
        """A page of problems, newest first, optionally of one status; and how many match."""
        with self._lock:
            matching = [r for r in self._records.values() if status in (None, r.status)]
            matching.sort(key=lambda r: -r.seq)
            page = matching[offset:offset + limit]
            return [_view(r, timeline=False) for r in page], len(matching)

    def attach(self, problem: Problem) -> None:
        """Link a record to its solve in the scheduler (its live policy)."""
        with self._lock:
            record = self._records[problem.id]
            record.state = problem.state
            record.version += 1

    # -- the scheduler's listener ---------------------------------------------------------------

    def snapshot(self, problem: Problem, snap: CoverageSnapshot) -> None:
        record = self._records.get(problem.id)
        if record is None:
            return
        data = {**snap.to_plain(), "at": time.time()}  # "t" says when it was sent
        with self._lock:
            record.snapshot = data
            record.version += 1
            if snap.status != "queued":
                record.timeline.append([round(snap.elapsed, 4), snap.coverage])
            if snap.status != record.status:
                self._flush(record, force=True)
                self._append(record, "snapshot", data)
                if snap.status == "running" and record.started_at is None:
                    record.started_at = problem.started_at or time.time()
                    started = record.started_at
                    self._writes.put(lambda: self.store.started(problem.id, started))
                record.status = snap.status
                self._append(record, "status", {"status": snap.status})
            else:
                record.pending = data
                self._flush(record)
        self._notify(problem.id)

    def finished(self, problem: Problem) -> None:
        record = self._records.get(problem.id)
        if record is None:
            return
        state = problem.state
        with self._lock:
            self._flush(record, force=True)
            record.finished_at = time.time()
            record.summary = state.summary(record.snapshot["workers"] if record.snapshot else 0)
            record.error = state.error
            record.status = state.status
            record.version += 1
            self._append(record, "done", self._done_data(record))
            summary, timeline = dict(record.summary), list(record.timeline)
        self._notify(problem.id)
        self._writes.put(lambda: self._store_end(record, state, summary, timeline))

    def tick(self) -> None:
        """Send the snapshots the rate limit held back whose time has come; shorten the logs of
        problems whose end was stored :data:`EVENT_LOG_GRACE_S` ago."""
        now = time.monotonic()
        ready = []
        with self._lock:
            while self._compact and now - self._compact[0][0] >= EVENT_LOG_GRACE_S:
                _, record = self._compact.pop(0)
                last: dict[str, Event] = {}
                for event in record.events:
                    last[event.kind] = event
                record.events = sorted(last.values(), key=lambda e: e.id)
            for record in list(self._held.values()):
                if now - record.last_snapshot_at >= SNAPSHOT_INTERVAL_S:
                    self._flush(record)
                    ready.append(record.id)
        for problem_id in ready:
            self._notify(problem_id)

    # -- events ---------------------------------------------------------------------------------

    def _append(self, record: ProblemRecord, kind: str, data: dict[str, Any]) -> None:
        """Add an event (the lock is held)."""
        next_id = record.events[-1].id + 1 if record.events else 1
        record.events.append(Event(next_id, kind, {**data, "t": time.time()}))

    def _flush(self, record: ProblemRecord, force: bool = False) -> None:
        """Send the held-back snapshot if its time has come (or ``force``; the lock is held)."""
        if record.pending is None:
            return
        now = time.monotonic()
        if force or now - record.last_snapshot_at >= SNAPSHOT_INTERVAL_S:
            self._append(record, "snapshot", record.pending)
            record.pending = None
            record.last_snapshot_at = now
            self._held.pop(record.id, None)
        else:
            self._held[record.id] = record

    def _done_data(self, record: ProblemRecord) -> dict[str, Any]:
        summary = record.summary or {}
        keep = ("coverage", "goal_probability", "refined_paths", "total_paths", "time_s",
                "worker_time_s", "refined_actions")
        return {"status": record.status, "error": record.error,
                **{k: summary[k] for k in keep if k in summary}}

    def events_after(self, problem_id: str, after: int) -> tuple[list[Event], bool]:
        """The events with ids above ``after``, and whether the stream is complete (the last
        one is ``done``)."""
        with self._lock:
            record = self._records[problem_id]
            fresh = [e for e in record.events if e.id > after]
            done = bool(record.events) and record.events[-1].kind == "done"
            return fresh, done

    async def wait(self, problem_id: str, after: int, timeout: float) -> None:
        """Wait (asynchronously) until problem ``problem_id`` has an event after ``after``, or
        ``timeout`` seconds."""
        loop = asyncio.get_running_loop()
        ready = asyncio.Event()
        entry = (loop, ready)
        with self._lock:
            record = self._records[problem_id]
            if record.events and record.events[-1].id > after:
                return
            self._waiters.setdefault(problem_id, []).append(entry)
        try:
            await asyncio.wait_for(ready.wait(), timeout)
        except TimeoutError:
            pass
        finally:
            with self._lock:
                waiting = self._waiters.get(problem_id, [])
                if entry in waiting:
                    waiting.remove(entry)

    def _notify(self, problem_id: str) -> None:
        with self._lock:
            waiting = list(self._waiters.get(problem_id, ()))
        for loop, ready in waiting:
            try:
                loop.call_soon_threadsafe(ready.set)
            except RuntimeError:  # the loop has closed (the server is stopping)
                pass

    # -- persistence ----------------------------------------------------------------------------

    def _store_end(self, record: ProblemRecord, state: SolveState, summary: dict[str, Any],
                   timeline: list[list[float]]) -> None:
        policy = None
        if state.dag is not None:
            policy = json.dumps(policy_to_plain(policy_file(state))).encode()
        self.store.finished(record.id, state.status, summary, timeline, state.error, policy,
                            record.finished_at)
        with self._lock:
            record.stored, record.has_policy = True, policy is not None
            record.state = None
            record.version += 1
            self._compact.append((time.monotonic(), record))
        if self.on_stored is not None:
            self.on_stored(record.id)

    def _write_loop(self) -> None:
        while True:
            write = self._writes.get()
            if write is None:
                return
            try:
                write()
            except Exception:  # noqa: BLE001 - a failed write is logged; the service goes on
                log.exception("writing to %s failed", self.store.path)

    def close(self, timeout: float = 30.0) -> None:
        """Finish the writes queued so far, then stop the writer."""
        self._writes.put(None)
        self._writer.join(timeout)


def _snapshot_of_summary(summary: dict[str, Any]) -> dict[str, Any]:
    """The last snapshot of an ended problem, from its stored summary."""
    return {"elapsed": summary.get("time_s", 0.0), "coverage": summary.get("coverage", 0.0),
            "goal_probability": summary.get("goal_probability", 0.0),
            "refined_paths": summary.get("refined_paths", 0),
            "total_paths": summary.get("total_paths", 0),
            "prg_nodes": summary.get("prg_nodes", 0), "jobs_in_flight": 0,
            "workers": summary.get("workers", 0),
            "refined_actions": summary.get("refined_actions", 0),
            "jobs_done": (summary.get("jobs") or {}).get("done", 0),
            "status": summary.get("status", "failed")}


def _view(record: ProblemRecord, timeline: bool) -> dict[str, Any]:
    """The record as the API shows it (the lock is held)."""
    snap = record.snapshot or {}
    summary = record.summary or {}
    request = record.request
    out = {
        "id": record.id,
        "domain": request.get("domain"),
        "problem": summary.get("problem", request.get("problem")),
        "params": summary.get("params", request.get("params") or {}),
        "seed": request.get("seed", 0),
        "priority": request.get("priority", 1.0),
        "status": record.status,
        "created_at": record.created_at,
        "started_at": record.started_at,
        "finished_at": record.finished_at,
        "coverage": snap.get("coverage", 0.0),
        "goal_probability": snap.get("goal_probability", 0.0),
        "refined_paths": snap.get("refined_paths", 0),
        "total_paths": snap.get("total_paths", 0),
        "prg_nodes": snap.get("prg_nodes", 0),
        "refined_actions": snap.get("refined_actions", 0),
        "jobs_in_flight": snap.get("jobs_in_flight", 0),
        "time_s": _time_solving(record, snap),
        "worker_time_s": summary.get("worker_time_s", snap.get("worker_time_s", 0.0)),
        "error": record.error,
        "has_policy": record.has_policy or record.state is not None and (
            record.state.dag is not None),
    }
    if timeline:
        out["timeline"] = [list(p) for p in record.timeline]
        out["request"] = dict(request)
    return out


def _time_solving(record: ProblemRecord, snap: dict[str, Any]) -> float:
    """Seconds of solving: the last snapshot's, or for a running problem the time since it
    started (snapshots come only when something changes)."""
    elapsed = snap.get("elapsed", 0.0)
    if record.status == "running" and record.started_at is not None:
        elapsed = max(elapsed, time.time() - record.started_at)
    return round(elapsed, 4)
