"""The coordinator's view of its workers: who is there, who is busy, what came back, what was lost.

A :class:`WorkerPool` lives on the coordinator's open zenoh session (the one that listens for
workers; see :mod:`common.transport`). It subscribes to the workers' liveliness tokens (with
history, so workers that joined before the pool are seen) and to every worker's results, and
sends jobs to workers' job keys.

Threading: zenoh calls the pool's callbacks in its own threads, and they only put what arrived on
a thread-safe queue. Every state change happens in the caller's thread, inside :meth:`events` and
:meth:`submit`; the pool is not meant to be used from several threads at once.

Semantics:

- one job per worker at a time; :meth:`submit` returns ``None`` when no worker is idle;
- scenes: every answer lists the scenes its worker holds (:attr:`WorkerInfo.scenes`); a job goes
  to a worker that holds its scene when one is idle, and then without the scene (its digest
  names it). A worker that answers ``missing-scene`` gets the same job again with its scene; the
  caller never sees that answer;
- a job is *lost* (:class:`JobLost`) when its worker leaves (its liveliness token goes: the process
  ended, or was stopped or cut off for longer than the lease; a worker stuck in a native call
  keeps its token, since zenoh's threads still run) or when no answer came within
  ``job.budget.max_time + grace`` seconds of sending it. A worker whose job overran is not given
  another one until it answers (its late answer, if it comes, is delivered as a *stale*
  :class:`JobDone`);
- a result is *fresh* when it answers the job its worker holds, else ``stale=True`` (a job
  already declared lost, a result from a worker the pool does not know): the coordinator merges
  results idempotently by ``(job_id, attempt)`` or drops them. A job may thus run more than once;
- results that do not decode (malformed, another protocol version) are logged and dropped;
- a roll call every :data:`ROLL_CALL_S` (a liveliness query of the worker tokens) adds any
  worker whose join announcement the pool missed, whatever lost it.

The events are those of :mod:`coordinator.events` (:class:`JobDone`, :class:`JobLost`,
:class:`WorkerJoined`, :class:`WorkerLeft`), which the coordinator's loop reads from any
dispatcher.

No PyBullet, no OMPL: the coordinator imports this.
"""

from __future__ import annotations

import logging
import math
import queue
import secrets
import time
from collections.abc import Sequence
from dataclasses import asdict
from typing import Self

import zenoh

from common.refinement import (
    PROTOCOL_VERSION,
    RefinementJob,
    RefinementResult,
    WireFormatError,
)
from common.transport import (
    DEFAULT_NAMESPACE,
    MAX_ANSWER_BYTES,
    Keys,
    WorkerHello,
    check_worker_id,
    split_worker_id,
)
from coordinator.events import JobDone, JobLost, PoolEvent, WorkerJoined, WorkerLeft
from coordinator.pool_workers import (
    PooledWorker,
    WorkerInfo,
    WorkerLease,
    preferred_worker,
    set_idle_state,
    speaks_our_protocol,
)

__all__ = ["JobDone", "JobLost", "PoolEvent", "WorkerInfo", "WorkerJoined", "WorkerLeft",
           "WorkerPool"]

log = logging.getLogger(__name__)

DEFAULT_GRACE_S = 10.0
"""Seconds a job may run beyond its ``budget.max_time`` (world building, transport) before the
pool declares it lost. Dead and stopped workers are found sooner, by their liveliness token."""
INFO_TIMEOUT_S = 10.0
"""How long the pool waits for a worker's answer to its info query."""
ROLL_CALL_S = 5.0
"""How often the pool asks the network which worker tokens exist (:meth:`WorkerPool._roll_call`):
a worker whose join announcement was lost is found this way."""
BUSY_BACKOFF_S = 1.0
"""How long a worker that answered ``busy`` is not offered a job (unless its ``busy`` token
for the other coordinator goes first)."""



class WorkerPool:
    """Workers on ``session`` under ``namespace`` (see the module docstring).

    ``grace``: seconds beyond a job's ``budget.max_time`` before it counts as lost (read at each
    :meth:`submit`, so it may be changed). ``coordinator_id`` (default: a fresh random one)
    names this pool to workers: its jobs are answered on its own result key. The session stays
    the caller's: :meth:`close` undeclares what the pool declared and leaves the session open.
    """

    def __init__(
        self,
        session: zenoh.Session,
        namespace: str = DEFAULT_NAMESPACE,
        *,
        grace: float = DEFAULT_GRACE_S,
        coordinator_id: str | None = None,
    ) -> None:
        self._session = session
        self._keys = Keys(namespace)
        self.coordinator_id = check_worker_id(coordinator_id or f"c{secrets.token_hex(4)}")
        self.grace = grace
        self._inbox: queue.SimpleQueue[tuple] = queue.SimpleQueue()
        self._workers: dict[str, PooledWorker] = {}
        self._pending: list[PoolEvent] = []
        self._woken = False
        self._closed = False
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._next_deadline = math.inf
        """No lease ends before this (monotonic; see :meth:`_expire`)."""
        self._roll_called = time.monotonic()
        self._left: dict[str, float] = {}
        """When each worker that left was seen leaving (monotonic): a roll call answered from
        before that does not bring it back."""
        self._early_busy: dict[str, set[str]] = {}
        """The coordinators busy tokens say a not yet joined worker works for: the two
        subscribers' histories come in any order, so a busy token may come before its
        worker's."""
        inbox = self._inbox  # the callbacks hold the queue only, never the pool
        self._results = session.declare_subscriber(
            self._keys.results_for(self.coordinator_id),
            lambda sample: inbox.put(("result", str(sample.key_expr), sample.payload.to_bytes())),
        )
        self._liveliness = session.liveliness().declare_subscriber(
            self._keys.all_workers,
            lambda sample: inbox.put(("live", str(sample.key_expr), sample.kind)),
            history=True,
        )
        self._busy = session.liveliness().declare_subscriber(
            self._keys.all_busy,
            lambda sample: inbox.put(("busy", str(sample.key_expr), sample.kind)),
            history=True,
        )

    # -- the caller's API -------------------------------------------------------------------

    def submit(self, job: RefinementJob, *, worker_id: str | None = None,
               avoid: Sequence[str] = ()) -> str | None:
        """Send ``job`` to an idle worker and return its id, or ``None`` if none is idle.

        With ``worker_id``, only that worker is considered. Workers in ``avoid`` (ones the job's
        node crashed) are not considered while the pool knows another (idle or not: the job
        then waits for it). Then the pool prefers a worker that holds the job's scene (it is
        sent without it), then one that last ran the same problem, then the one idle the
        longest. A
        worker whose hello says it speaks another job protocol is never chosen; the refiner
        libraries in a hello (:attr:`WorkerInfo.refiners`) are information only: a worker given a
        job it cannot load answers with a ``worker error`` result. ``ValueError`` if
        ``(job_id, attempt)`` is already in flight.
        """
        self._check_open()
        self._drain()
        key = (job.job_id, job.attempt)
        now = time.monotonic()
        candidates = []
        for w in self._workers.values():
            lease = w.lease
            if lease is not None:
                if (lease.job.job_id, lease.job.attempt) == key:
                    raise ValueError(f"job {job.job_id} attempt {job.attempt} is already in "
                                     "flight")
            elif w.is_idle(now) and speaks_our_protocol(w.info):
                candidates.append(w)
        if worker_id is not None:
            candidates = [w for w in candidates if w.info.worker_id == worker_id]
        elif avoid and any(w.info.worker_id not in avoid and speaks_our_protocol(w.info)
                           for w in self._workers.values()):
            candidates = [w for w in candidates if w.info.worker_id not in avoid]
        if not candidates:
            return None
        chosen = preferred_worker(candidates, job)
        target = chosen.info.worker_id
        self._send(target, job, scene=job.scene_digest not in chosen.info.scenes)
        sent_at = time.time()
        deadline = time.monotonic() + job.budget.max_time + self.grace
        chosen.lease = WorkerLease(job, sent_at, deadline)
        self._next_deadline = min(self._next_deadline, deadline)
        chosen.last_problem = job.problem_key
        info = chosen.info
        info.state, info.job_id, info.job_attempt, info.job_sent_at = (
            "busy", job.job_id, job.attempt, sent_at)
        log.debug("job %s (attempt %d) sent to %s", job.job_id, job.attempt, target)
        return target

    def _send(self, worker_id: str, job: RefinementJob, *, scene: bool = True) -> None:
        """Put ``job`` on the worker's job key, answerable to this pool (``scene``: with the
        scene, else naming it by digest). Each worker's key has a publisher, declared on the
        first job and kept while the worker is known: zenoh then resolves the key and its
        route once, not on every job."""
        publisher = self._publishers.get(worker_id)
        if publisher is None:
            publisher = self._publishers[worker_id] = self._session.declare_publisher(
                self._keys.job(worker_id), congestion_control=zenoh.CongestionControl.BLOCK)
        publisher.put(job.to_msgpack(reply_to=self.coordinator_id, scene=scene))

    def _forget_publisher(self, worker_id: str) -> None:
        publisher = self._publishers.pop(worker_id, None)
        if publisher is not None:
            try:
                publisher.undeclare()
            except zenoh.ZError as exc:  # the session was closed first
                log.debug("undeclare: %s", exc)

    def wake(self) -> None:
        """Make a waiting :meth:`events` return now, or the next call return at once
        (callable from any thread)."""
        self._inbox.put(("wake",))

    def events(self, timeout: float) -> list[PoolEvent]:
        """What happened since the last call (in order), waiting up to ``timeout`` seconds for
        at least one event; an empty list when nothing happened in that time."""
        self._check_open()
        end = time.monotonic() + max(timeout, 0.0)
        while True:
            self._drain()
            self._expire()
            self._roll_call()
            if self._pending or self._woken:
                self._woken = False
                return self._take_pending()
            now = time.monotonic()
            if now >= end:
                return []
            wake = min(end, self._roll_called + ROLL_CALL_S, self._next_deadline)
            try:
                item = self._inbox.get(timeout=max(wake - now, 0.0))
            except queue.Empty:
                continue
            self._handle(item)

    def _take_pending(self) -> list[PoolEvent]:
        events, self._pending = self._pending, []
        return events

    def idle_workers(self) -> list[str]:
        """Ids of the workers that can take a job now (as of the last :meth:`events` or
        :meth:`submit`): idle, and not known to speak another job protocol."""
        now = time.monotonic()
        return [w.info.worker_id for w in self._workers.values()
                if w.is_idle(now) and speaks_our_protocol(w.info)]

    def worker_count(self) -> int:
        """How many workers the pool knows (what :meth:`workers` would list, without copies)."""
        return len(self._workers)

    def workers(self) -> list[WorkerInfo]:
        """Every known worker, in joining order (copies: changing them changes nothing)."""
        return [WorkerInfo(**asdict(w.info)) for w in self._workers.values()]

    def close(self) -> None:
        """Undeclare the pool's subscribers (idempotent); the session stays open."""
        if self._closed:
            return
        self._closed = True
        for worker_id in list(self._publishers):
            self._forget_publisher(worker_id)
        for declared in (self._results, self._liveliness, self._busy):
            try:
                declared.undeclare()
            except zenoh.ZError as exc:  # the session was closed first: nothing left to undo
                log.debug("undeclare: %s", exc)

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- state changes, in the caller's thread ------------------------------------------------

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("the worker pool is closed")

    def _drain(self) -> None:
        while True:
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                return
            self._handle(item)

    def _handle(self, item: tuple) -> None:
        kind = item[0]
        if kind == "wake":
            self._woken = True
        elif kind == "busy":
            self._on_busy(item[1], item[2])
        elif kind == "live":
            self._on_liveliness(item[1], item[2])
        elif kind == "result":
            self._on_result(item[1], item[2])
        elif kind == "info":
            self._on_info(item[1], item[2])
        elif kind == "present":
            self._on_present(item[1], item[2])

    def _on_liveliness(self, key: str, sample_kind: zenoh.SampleKind) -> None:
        worker_id = self._keys.worker_id_in(key, "workers")
        if worker_id is None:
            log.warning("ignoring a liveliness token on %s", key)
            return
        if sample_kind == zenoh.SampleKind.PUT:
            if worker_id in self._workers:
                return
            info = WorkerInfo(worker_id, joined_at=time.time())
            parts = split_worker_id(worker_id)
            if parts is not None:
                info.host, info.pid = parts[0], parts[1]
            worker = PooledWorker(info)
            worker.elsewhere |= self._early_busy.pop(worker_id, set())
            set_idle_state(worker)
            self._workers[worker_id] = worker
            self._pending.append(WorkerJoined(worker_id))
            log.info("worker %s joined", worker_id)
            self._ask_info(worker_id)
            return
        worker = self._workers.pop(worker_id, None)
        if worker is None:
            return
        self._forget_publisher(worker_id)
        self._left[worker_id] = time.monotonic()
        if worker.lease is not None:
            self._pending.append(JobLost(worker_id, worker.lease.job, "its worker left"))
        self._pending.append(WorkerLeft(worker_id))
        log.info("worker %s left", worker_id)

    def _roll_call(self) -> None:
        """Every :data:`ROLL_CALL_S`: ask which worker tokens exist (answers: ``present``)."""
        now = time.monotonic()
        if now < self._roll_called + ROLL_CALL_S:
            return
        self._roll_called = now
        inbox = self._inbox

        def on_reply(reply: zenoh.Reply) -> None:
            sample = reply.ok
            if sample is not None:
                inbox.put(("present", str(sample.key_expr), now))

        try:
            self._session.liveliness().get(self._keys.all_workers, on_reply,
                                           timeout=ROLL_CALL_S)
        except zenoh.ZError as exc:
            log.debug("roll call: %s", exc)

    def _on_present(self, key: str, asked_at: float) -> None:
        """A roll call's answer: a worker the pool does not know joins (unless it was seen
        leaving after the question was asked)."""
        worker_id = self._keys.worker_id_in(key, "workers")
        if worker_id is None or worker_id in self._workers:
            return
        if self._left.get(worker_id, -1.0) >= asked_at:
            return
        log.warning("worker %s was missed: its token exists but its join was never announced",
                    worker_id)
        self._on_liveliness(key, zenoh.SampleKind.PUT)

    def _on_busy(self, key: str, sample_kind: zenoh.SampleKind) -> None:
        """A worker began or ended a job of some coordinator: one of another coordinator makes
        it unavailable here until it ends."""
        pair = self._keys.pair_in(key, "busy")
        if pair is None:
            return
        worker_id, coordinator = pair
        if coordinator == self.coordinator_id:
            return
        worker = self._workers.get(worker_id)
        if worker is None:  # kept for when it joins
            early = self._early_busy.setdefault(worker_id, set())
            if sample_kind == zenoh.SampleKind.PUT:
                early.add(coordinator)
            else:
                early.discard(coordinator)
                if not early:
                    del self._early_busy[worker_id]
            return
        if sample_kind == zenoh.SampleKind.PUT:
            worker.elsewhere.add(coordinator)
        else:
            worker.elsewhere.discard(coordinator)
            worker.refused_until = 0.0
        set_idle_state(worker)

    def _ask_info(self, worker_id: str) -> None:
        inbox = self._inbox

        def on_reply(reply: zenoh.Reply) -> None:
            sample = reply.ok
            if sample is not None:
                inbox.put(("info", worker_id, sample.payload.to_bytes()))

        try:
            self._session.get(self._keys.info(worker_id), on_reply, timeout=INFO_TIMEOUT_S)
        except zenoh.ZError as exc:
            log.warning("cannot ask worker %s for its info: %s", worker_id, exc)

    def _on_info(self, worker_id: str, payload: bytes) -> None:
        worker = self._workers.get(worker_id)
        if worker is None:
            return
        try:
            hello = WorkerHello.from_msgpack(payload)
        except WireFormatError as exc:
            log.warning("worker %s: unreadable hello: %s", worker_id, exc)
            return
        info = worker.info
        info.host, info.pid, info.refiners, info.protocol = (
            hello.host, hello.pid, list(hello.refiners), hello.protocol)
        if hello.protocol != PROTOCOL_VERSION:
            log.warning("worker %s speaks job protocol %d, this coordinator %d: no jobs for it",
                        worker_id, hello.protocol, PROTOCOL_VERSION)

    def _on_result(self, key: str, payload: bytes) -> None:
        pair = self._keys.pair_in(key, "results")
        if pair is None or pair[0] != self.coordinator_id:
            log.warning("dropped a result on %s (not a result key of this coordinator)", key)
            return
        worker_id = pair[1]
        if len(payload) > MAX_ANSWER_BYTES:
            self._refuse_large(worker_id, len(payload))
            return
        try:
            result = RefinementResult.from_msgpack(payload)
        except WireFormatError as exc:
            log.warning("dropped a result from %s: %s", worker_id, exc)
            return
        except Exception as exc:  # noqa: BLE001 - a bad payload must never take the pool down
            log.warning("dropped a result from %s that does not decode: %r", worker_id, exc)
            return
        answer = (result.job_id, result.attempt)
        worker = self._workers.get(worker_id)
        stale = True
        if worker is not None:
            worker.info.scenes = list(result.scenes)
            lease = worker.lease
            current = lease is not None and (lease.job.job_id, lease.job.attempt) == answer
            if current and result.status == "missing-scene" and lease.job.scene is not None:
                log.info("worker %s lacks the scene of job %s: sending it", worker_id,
                         result.job_id)
                self._send(worker_id, lease.job)
                return
            if current and result.status == "busy":
                # Another coordinator's job came first: this one goes back, the worker waits.
                worker.end_lease()
                worker.refused_until = time.monotonic() + BUSY_BACKOFF_S
                set_idle_state(worker)
                self._pending.append(JobLost(worker_id, lease.job, "the worker was busy with "
                                                                   "another coordinator's job"))
                return
            worker.info.jobs_done += 1
            worker.info.last_result_at = time.time()
            if current:
                stale = False
                worker.end_lease()
            elif worker.overdue == answer:
                worker.overdue = None
            if worker.idle:
                worker.idle_since = time.monotonic()
            set_idle_state(worker)
        if stale:
            log.info("stale result for job %s (attempt %d) from %s", *answer, worker_id)
        self._pending.append(JobDone(worker_id, result, stale))

    def _refuse_large(self, worker_id: str, size: int) -> None:
        """An answer over :data:`MAX_ANSWER_BYTES`: not read; the job it answers is lost."""
        log.warning("dropped an answer of %d bytes from %s (the limit is %d)", size, worker_id,
                    MAX_ANSWER_BYTES)
        worker = self._workers.get(worker_id)
        if worker is None or worker.lease is None:
            return
        job = worker.lease.job
        worker.end_lease()
        set_idle_state(worker)
        self._pending.append(JobLost(worker_id, job, f"its answer was {size} bytes, over the "
                                                     f"limit of {MAX_ANSWER_BYTES}"))

    def _expire(self) -> None:
        """Declare lost every job past its deadline. The workers are scanned only once the
        earliest deadline has come (``_next_deadline``, which may be early, never late: a lease
        that ends leaves it as it is, and the scan sets it again)."""
        now = time.monotonic()
        if now < self._next_deadline:
            return
        self._next_deadline = math.inf
        for worker_id, worker in self._workers.items():
            lease = worker.lease
            if lease is None:
                continue
            if now < lease.deadline:
                self._next_deadline = min(self._next_deadline, lease.deadline)
                continue
            job = lease.job
            worker.end_lease()
            worker.overdue = (job.job_id, job.attempt)
            set_idle_state(worker)
            allowed = job.budget.max_time + self.grace
            self._pending.append(JobLost(worker_id, job, f"no answer within {allowed:g} s"))
            log.warning("job %s (attempt %d) on %s: no answer within %g s", job.job_id,
                        job.attempt, worker_id, allowed)
