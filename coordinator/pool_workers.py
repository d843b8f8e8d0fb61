"""The worker pool's records of its workers: what a worker is (:class:`WorkerInfo`, the plain
data the service shows), its lease, and the rules that choose among idle workers.

Plain data and pure functions; the pool (:mod:`coordinator.worker_pool`) changes them in its
own thread.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Literal

from common.refinement import PROTOCOL_VERSION, RefinementJob

WorkerState = Literal["idle", "busy", "overdue", "elsewhere"]


@dataclass
class WorkerInfo:
    """One worker as the pool sees it; plain data (:meth:`to_plain` is JSON-able).

    ``state``: ``idle`` (can take a job), ``busy`` (holds ``job_id``/``job_attempt`` since
    ``job_sent_at``), ``overdue`` (its last job was declared lost for want of an answer; it gets
    no job until it answers), ``elsewhere`` (it holds another coordinator's job). ``host``,
    ``pid``, ``refiners`` and ``protocol`` come from the worker's hello (``None`` until it has
    answered; ``host`` and ``pid`` are read from the id before that when it has the default
    form). ``jobs_done`` counts the results received from it
    (stale ones included), ``busy_s`` the seconds it has held jobs, ``scenes`` the digests of
    the scenes its last answer said it holds. Times are seconds since the epoch.
    """

    worker_id: str
    joined_at: float
    state: WorkerState = "idle"
    host: str | None = None
    pid: int | None = None
    refiners: list[str] | None = None
    protocol: int | None = None
    job_id: str | None = None
    job_attempt: int | None = None
    job_sent_at: float | None = None
    jobs_done: int = 0
    last_result_at: float | None = None
    busy_s: float = 0.0
    scenes: list[str] = field(default_factory=list)

    def to_plain(self) -> dict:
        """The fields as a JSON-able dict."""
        return asdict(self)


@dataclass
class WorkerLease:
    """A job a worker holds: since when (wall clock and monotonic) and until when."""

    job: RefinementJob
    sent_at: float  # wall clock, for WorkerInfo
    deadline: float  # monotonic
    started: float = field(default_factory=time.monotonic)


@dataclass
class PooledWorker:
    """A worker as the pool tracks it: its info, its lease and why it may not take a job."""

    info: WorkerInfo
    lease: WorkerLease | None = None
    overdue: tuple[str, int] | None = None  # (job_id, attempt) lost for want of an answer
    last_problem: str | None = None
    idle_since: float = field(default_factory=time.monotonic)
    elsewhere: set[str] = field(default_factory=set)
    """Other coordinators whose job it holds (their ``busy`` tokens)."""
    refused_until: float = 0.0
    """It answered ``busy``: not offered a job before this (monotonic) time."""

    @property
    def idle(self) -> bool:
        return self.is_idle(time.monotonic())

    def is_idle(self, now: float) -> bool:
        """Whether it can take a job at monotonic time ``now``."""
        return (self.lease is None and self.overdue is None and not self.elsewhere
                and now >= self.refused_until)

    def end_lease(self) -> None:
        """Count the lease's time as busy and drop it."""
        if self.lease is not None:
            self.info.busy_s += time.monotonic() - self.lease.started
            self.lease = None


def preferred_worker(candidates: Sequence[PooledWorker], job: RefinementJob) -> PooledWorker:
    """The candidate ``job`` goes to: one holding its scene, then one that last ran its
    problem, then the one idle the longest (the order of :meth:`WorkerPool.submit`), found in
    one pass without building a sort key per worker."""
    best: list[PooledWorker | None] = [None, None, None, None]
    digest, problem = job.scene_digest, job.problem_key
    for w in candidates:
        rank = (digest not in w.info.scenes) * 2 + (w.last_problem != problem)
        held = best[rank]
        if held is None or w.idle_since < held.idle_since:
            best[rank] = w
    return next(w for w in best if w is not None)


def speaks_our_protocol(info: WorkerInfo) -> bool:
    """Whether a worker reads our jobs (one that has not said yet counts as able)."""
    return info.protocol is None or info.protocol == PROTOCOL_VERSION


def set_idle_state(worker: PooledWorker) -> None:
    """Bring ``worker.info``'s state and job fields in line with a worker that holds no lease."""
    info = worker.info
    if worker.lease is None:
        info.job_id = info.job_attempt = info.job_sent_at = None
        info.state = ("overdue" if worker.overdue is not None else
                      "elsewhere" if worker.elsewhere else "idle")
