"""Fixtures of the transport tests: a real coordinator session, worker pool and worker processes.

``cluster`` (one per module) is a coordinator session listening on a free loopback port, a
:class:`~coordinator.worker_pool.WorkerPool` on it and two real worker processes
(:class:`~coordinator.local_workers.LocalWorkers`, logs in a temporary folder), both joined.
Tests that share it target workers by id and wait for the events they cause by what they
are (:class:`EventStream`), so that one test's events never confuse another.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace

import pytest
import zenoh

from common.pick_place import example_problem
from common.refinement import RefinementJob
from common.transport import free_tcp_endpoint, session_config
from coordinator.local_workers import LocalWorkers
from coordinator.worker_pool import JobDone, PoolEvent, WorkerJoined, WorkerPool

JOIN_TIMEOUT_S = 20.0


def example_job(job_id: str, **changes) -> RefinementJob:
    """The two-step pick-and-place example as a job (refines in well under a second)."""
    ex = example_problem()
    job = RefinementJob(job_id=job_id, problem_key="example", domain="pick_place",
                        scene=ex.problem.scene, start=ex.start, steps=ex.steps, seed=1,
                        params=ex.problem.params.to_plain())
    return replace(job, **changes)


class EventStream:
    """A pool's events for tests: wait for the one you expect, keep the others for later waits.

    ``history`` is every event in arrival order (for assertions on order).
    """

    def __init__(self, pool: WorkerPool) -> None:
        self.pool = pool
        self.backlog: list[PoolEvent] = []
        self.history: list[PoolEvent] = []

    def wait_for(self, matches: Callable[[PoolEvent], bool], timeout: float = 10.0) -> PoolEvent:
        """The oldest event not yet taken that ``matches`` (waiting up to ``timeout`` seconds);
        the test fails if none comes."""
        end = time.monotonic() + timeout
        while True:
            for index, event in enumerate(self.backlog):
                if matches(event):
                    return self.backlog.pop(index)
            left = end - time.monotonic()
            if left <= 0:
                pytest.fail(f"no matching event within {timeout} s; pending: {self.backlog}")
            self.pump(left)

    def pump(self, timeout: float) -> None:
        """Take what the pool has (waiting up to ``timeout`` for something) into the backlog."""
        fresh = self.pool.events(timeout)
        self.backlog += fresh
        self.history += fresh

    def done(self, *job_ids: str, timeout: float = 10.0) -> dict[str, JobDone]:
        """The first :class:`JobDone` of each of ``job_ids``, by job id."""
        wanted = set(job_ids)
        answers: dict[str, JobDone] = {}
        end = time.monotonic() + timeout
        while wanted - set(answers):
            event = self.wait_for(
                lambda e: isinstance(e, JobDone) and e.result.job_id in wanted - set(answers),
                max(end - time.monotonic(), 0.0),
            )
            answers[event.result.job_id] = event
        return answers


@dataclass
class Cluster:
    endpoint: str
    session: zenoh.Session
    pool: WorkerPool
    events: EventStream
    workers: LocalWorkers
    worker_ids: list[str]  # by LocalWorkers index
    join_s: float  # from starting the processes to the last WorkerJoined


@pytest.fixture(scope="module")
def cluster(tmp_path_factory) -> Iterator[Cluster]:
    endpoint = free_tcp_endpoint()
    log_dir = tmp_path_factory.mktemp("worker-logs")
    with zenoh.open(session_config(listen=[endpoint])) as session, WorkerPool(session) as pool:
        events = EventStream(pool)
        started = time.monotonic()
        with LocalWorkers(endpoint, 2, log_dir=log_dir, verbose=True) as workers:
            joined = [events.wait_for(lambda e: isinstance(e, WorkerJoined), JOIN_TIMEOUT_S)
                      for _ in range(2)]
            join_s = time.monotonic() - started
            ids = sorted((e.worker_id for e in joined), key=workers.index_of)
            yield Cluster(endpoint, session, pool, events, workers, ids, join_s)
