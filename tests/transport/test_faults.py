"""Faults inside a job, with real worker processes: a refinement stuck in native code, one that
crashes its process, and a poison node in a solve. The refinements are the test-only library
``tests.faulty_refiners`` (the toy domain, with faults on the schemas a job's params name)."""

from __future__ import annotations

import os
import time
from collections.abc import Iterator

import pytest
import zenoh

from common.refinement import ActionRef, Budget, PathStep, RefinementJob
from common.transport import free_tcp_endpoint, session_config
from coordinator.local_workers import LocalWorkers
from coordinator.scheduler import Scheduler
from coordinator.solve_types import SolveOptions
from coordinator.worker_pool import WorkerJoined, WorkerLeft, WorkerPool
from tests.coordinator.test_hplan import TOSS
from tests.coordinator.toy import outcomes, state_of
from tests.transport.conftest import EventStream

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def faulty(tmp_path_factory) -> Iterator[tuple[WorkerPool, EventStream, list[str]]]:
    """A pool and two workers that know the faulty refiners."""
    endpoint = free_tcp_endpoint()
    previous = os.environ.get("STAMP_REFINERS")
    os.environ["STAMP_REFINERS"] = "faulty=tests.faulty_refiners:make_refiners"
    try:
        with zenoh.open(session_config(listen=[endpoint])) as session, \
                WorkerPool(session) as pool, \
                LocalWorkers(endpoint, 2, log_dir=tmp_path_factory.mktemp("logs"), verbose=True):
            events = EventStream(pool)
            ids = [events.wait_for(lambda e: isinstance(e, WorkerJoined), 30.0).worker_id
                   for _ in range(2)]
            yield pool, events, ids
    finally:
        if previous is None:
            os.environ.pop("STAMP_REFINERS", None)
        else:
            os.environ["STAMP_REFINERS"] = previous


def _job(job_id: str, schema: str, fault: str | None, max_time: float = 5.0) -> RefinementJob:
    action = ActionRef(schema, ("h", "g", "rh"))
    return RefinementJob(job_id, "faults", "faulty", TOSS.scene, state_of(["(at h)"]),
                         (PathStep(action, "ok", outcomes(action)),),
                         budget=Budget(max_time=max_time),
                         params={"faults": {schema: fault} if fault else {}})


def _served_on(pool, events, worker_id: str, job_id: str) -> None:
    assert pool.submit(_job(job_id, "move", None), worker_id=worker_id) == worker_id
    assert events.done(job_id, timeout=30)[job_id].result.status == "refined"


def test_a_refinement_stuck_in_native_code_is_stopped_at_its_budget(faulty):
    pool, events, (worker_id, _) = faulty
    sent = time.monotonic()
    assert pool.submit(_job("hang", "crawl", "hang", max_time=1.0), worker_id=worker_id)
    answer = events.done("hang", timeout=10)["hang"]
    waited = time.monotonic() - sent
    assert 1.0 <= waited < 2.0, waited  # the budget and the watchdog's grace, not 10 s or 30
    assert answer.result.status == "timeout" and not answer.stale
    assert "ran past its budget of 1 s" in answer.result.failure.reason
    assert answer.result.scenes == ()  # a fresh executor: no world yet
    assert not [e for e in events.backlog if e == WorkerLeft(worker_id)]
    _served_on(pool, events, worker_id, "after-hang")


@pytest.mark.parametrize("fault, signal_name", [("crash", "SIGSEGV"), ("abort", "SIGABRT")])
def test_a_refinement_that_kills_its_process_is_answered_crashed(faulty, fault, signal_name):
    pool, events, (_, worker_id) = faulty
    assert pool.submit(_job(fault, "crawl", fault), worker_id=worker_id)
    answer = events.done(fault, timeout=30)[fault]
    assert answer.result.status == "crashed"
    assert f"crashed the worker's executor (signal {signal_name})" in answer.result.failure.reason
    _served_on(pool, events, worker_id, f"after-{fault}")
    assert not [e for e in events.history if e == WorkerLeft(worker_id)]


def test_a_poison_node_is_tried_on_each_worker_then_given_up_and_the_rest_solved(faulty):
    from dataclasses import replace

    pool, events, ids = faulty
    # toss: heads (0.8) goes on by crawl, which crashes every time; tails (0.2) by move.
    poisoned = replace(TOSS, refiners="faulty", refiner_params={"faults": {"crawl": "crash"}})
    scheduler = Scheduler(pool)
    problem = scheduler.submit(poisoned, SolveOptions(time_limit=60.0, explore=0.0))
    snaps = list(scheduler.follow(problem.id))
    state = problem.state
    assert state.status == "partial" and snaps[-1].coverage == pytest.approx(0.2)
    assert state.stats.crashes == 3
    (failed,) = state.stats.failed_nodes
    node = state.dag.nodes[failed["node"]]
    assert node.kind == "failed" and node.action is not None
    assert "crashed workers 3 times" in failed["reason"] and "SIGSEGV" in failed["reason"]
    assert set(node.crashed_on[:2]) == set(ids)  # the second try went to the other worker
    summary = state.summary()
    assert summary["failed_nodes"] == [failed] and summary["crashes"] == 3
    assert snaps[-1].goal_probability == pytest.approx(1.0)  # given up, not proved impossible
