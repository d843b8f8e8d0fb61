"""What the worker side tells the coordinator's loop: a job answered, a job lost, a worker come
or gone. ``coordinator.worker_pool.WorkerPool.events`` returns these; so does any other
dispatcher (a test's in-process one)."""

from __future__ import annotations

from dataclasses import dataclass

from common.refinement import RefinementJob, RefinementResult


@dataclass(frozen=True)
class JobDone:
    """A worker answered a job. ``stale``: the pool did not have this job leased to this worker
    (declared lost and answered late, answered twice, or sent by a worker it does not know); the
    loop merges only fresh answers, once per job and attempt."""

    worker_id: str
    result: RefinementResult
    stale: bool = False


@dataclass(frozen=True)
class JobLost:
    """A job will not be answered: its worker left, or it overran its budget."""

    worker_id: str
    job: RefinementJob
    reason: str


@dataclass(frozen=True)
class WorkerJoined:
    worker_id: str


@dataclass(frozen=True)
class WorkerLeft:
    worker_id: str


PoolEvent = JobDone | JobLost | WorkerJoined | WorkerLeft
