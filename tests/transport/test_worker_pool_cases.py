"""The worker pool's bookkeeping under answers it must not trust, and its choice of worker.

Real zenoh throughout: the module's ``cluster`` (two real worker processes, see ``conftest``)
does the real work, and an :class:`Impostor` (its own zenoh session, connected like a worker)
plays the worker that misbehaves: it answers for someone else, for an old attempt, from a
worker id the pool never saw or that left, or speaks another job protocol.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from dataclasses import replace

import msgpack
import pytest
import zenoh

from common.refinement import PROTOCOL_VERSION, RefinementFailure, RefinementResult
from common.transport import Keys, WorkerHello, session_config
from coordinator.worker_pool import JobDone, JobLost, WorkerJoined, WorkerLeft
from tests.transport.conftest import example_job
from tests.transport.test_worker_pool import _info, _slow_job

SLOW_S = 2.0
"""Budget of the slow jobs: they hold their worker's lease this long, far longer than an
impostor's answer takes to arrive."""


def _until(cluster, condition: Callable[[], bool], what: str, timeout: float = 10.0) -> None:
    """Pump the pool's events until ``condition()`` holds; fail after ``timeout`` seconds."""
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() >= end:
            pytest.fail(f"{what}: not within {timeout} s; workers: {cluster.pool.workers()}")
        cluster.events.pump(0.05)


class Impostor:
    """A zenoh session that speaks on a worker's keys: its own client session, connected to the
    coordinator's endpoint as a worker process would be."""

    def __init__(self, endpoint: str) -> None:
        self.session = zenoh.open(session_config(connect=[endpoint], mode="client"))
        self.keys = Keys()
        self.jobs: list[dict] = []
        self._declared: list = []

    def join(self, worker_id: str, *, protocol: int = PROTOCOL_VERSION,
             hello: bool = True) -> None:
        """Declare what a worker declares (job subscriber, info queryable, then its token);
        jobs that come are recorded in :attr:`jobs`, never answered. ``hello=False``: the info
        queryable never replies."""
        says_hello = hello
        message = WorkerHello(worker_id, "impostor-host", os.getpid(), ("pick_place",),
                              protocol, time.time()).to_msgpack()
        info_key = self.keys.info(worker_id)

        def on_query(query: zenoh.Query) -> None:
            if says_hello:
                query.reply(info_key, message)

        def on_job(sample: zenoh.Sample) -> None:
            self.jobs.append(msgpack.unpackb(sample.payload.to_bytes(), raw=False))

        self._declared += [self.session.declare_subscriber(self.keys.job(worker_id), on_job),
                           self.session.declare_queryable(info_key, on_query)]
        self.token = self.session.liveliness().declare_token(self.keys.worker(worker_id))

    def leave(self) -> None:
        """Withdraw the liveliness token (the session stays open and can still publish)."""
        self.token.undeclare()

    def answer(self, coordinator_id: str, worker_id: str, result: RefinementResult) -> None:
        """Put ``result`` on ``worker_id``'s result key for ``coordinator_id``, once the
        coordinator's subscriber is known here (so that the put is not dropped)."""
        publisher = self.session.declare_publisher(self.keys.result(coordinator_id, worker_id))
        end = time.monotonic() + 5.0
        while not publisher.matching_status.matching:
            assert time.monotonic() < end, "the coordinator's result subscriber is not seen"
            time.sleep(0.01)
        publisher.put(result.to_msgpack())
        publisher.undeclare()

    def close(self) -> None:
        self.session.close()


@pytest.fixture
def impostor(cluster):
    impostor = Impostor(cluster.endpoint)
    yield impostor
    impostor.close()


def _failed(job_id: str, attempt: int, reason: str) -> RefinementResult:
    return RefinementResult(job_id, attempt, "failed", (), RefinementFailure(None, (), reason))


def test_a_result_of_an_earlier_attempt_is_stale_and_the_lease_of_the_current_one_stays(
        cluster, impostor, caplog):
    """A late duplicate of attempt 1 arrives while attempt 2 of the same job runs: it is
    delivered stale (the coordinator drops it), attempt 2 stays leased, and attempt 2's own
    answer is the job's fresh answer. Matching results by job id alone would take the old
    answer for the new attempt's."""
    pool, events = cluster.pool, cluster.events
    worker_id = cluster.worker_ids[0]
    first = example_job("retried", attempt=1)
    assert pool.submit(first, worker_id=worker_id) == worker_id
    old = events.wait_for(lambda e: isinstance(e, JobDone) and e.result.job_id == "retried")
    assert (old.result.attempt, old.stale) == (1, False)

    second = replace(_slow_job("retried", SLOW_S), attempt=2)
    assert pool.submit(second, worker_id=worker_id) == worker_id
    with caplog.at_level(logging.INFO, logger="coordinator.worker_pool"):
        impostor.answer(pool.coordinator_id, worker_id, old.result)
        late = events.wait_for(lambda e: isinstance(e, JobDone) and e.result.job_id == "retried")
    assert (late.worker_id, late.result.attempt, late.stale) == (worker_id, 1, True)
    assert f"stale result for job retried (attempt 1) from {worker_id}" in caplog.text
    held = _info(cluster, worker_id)
    assert (held.state, held.job_id, held.job_attempt) == ("busy", "retried", 2)
    assert worker_id not in pool.idle_workers()

    own = events.wait_for(lambda e: isinstance(e, JobDone) and e.result.job_id == "retried",
                          SLOW_S + 10.0)
    assert (own.worker_id, own.result.attempt, own.stale) == (worker_id, 2, False)
    assert own.result.status == "timeout"
    assert worker_id in pool.idle_workers()


def test_a_job_goes_to_the_idle_worker_that_last_ran_its_problem(cluster):
    """Of two idle workers holding the job's scene, the one that last ran the job's problem
    gets it, although the other has been idle longer (the fallback choice): its refiner's
    caches are warm for that problem."""
    pool, events = cluster.pool, cluster.events
    warm, cold = cluster.worker_ids
    scene = replace(example_job("x").scene, metadata=(("name", "preference"),))

    def job(job_id: str, problem: str):
        return example_job(job_id, scene=scene, problem_key=problem)

    assert pool.submit(job("pref-cold", "problem-Q"), worker_id=cold) == cold
    assert not events.done("pref-cold")["pref-cold"].stale
    for round_ in range(2):
        if round_ == 0:
            assert pool.submit(job("pref-warm", "problem-P"), worker_id=warm) == warm
            assert not events.done("pref-warm")["pref-warm"].stale
        # The cold worker is the fallback: idle the longest, holding the same scene.
        infos = {w: _info(cluster, w) for w in (warm, cold)}
        assert all(scene.digest() in i.scenes for i in infos.values())
        assert infos[cold].last_result_at < infos[warm].last_result_at
        assert sorted(pool.idle_workers()) == sorted([warm, cold])
        assert pool.submit(job(f"pref-{round_}", "problem-P")) == warm
        done = events.done(f"pref-{round_}")[f"pref-{round_}"]
        assert (done.worker_id, done.stale) == (warm, False)


def test_with_no_other_preference_the_job_goes_to_the_worker_idle_the_longest(cluster):
    """Both workers hold the scene and last ran the same problem: the one whose answer came
    first has been idle longer and gets the next job; run in the other order, the other does.
    (Each answer restarts its worker's idle time, so the order the workers joined in does not
    decide.)"""
    pool, events = cluster.pool, cluster.events
    scene = replace(example_job("x").scene, metadata=(("name", "idle-longest"),))

    def job(job_id: str):
        return example_job(job_id, scene=scene, problem_key="problem-I")

    for round_, order in enumerate((cluster.worker_ids, cluster.worker_ids[::-1])):
        for worker_id in order:
            name = f"idle-{round_}-{worker_id}"
            assert pool.submit(job(name), worker_id=worker_id) == worker_id
            assert not events.done(name)[name].stale
        assert sorted(pool.idle_workers()) == sorted(order)
        assert pool.submit(job(f"idle-{round_}")) == order[0]
        assert events.done(f"idle-{round_}")[f"idle-{round_}"].worker_id == order[0]


def test_holding_the_scene_counts_before_having_run_the_problem(cluster):
    """One worker holds the job's scene but last ran another problem; the other last ran
    another problem on another scene. The scene decides: building a world costs more than a
    problem's warm caches save. (Both idle, the scene holder idle the shorter time.)"""
    pool, events = cluster.pool, cluster.events
    holder, other = cluster.worker_ids
    ours = replace(example_job("x").scene, metadata=(("name", "ours"),))
    theirs = replace(example_job("x").scene, metadata=(("name", "theirs"),))
    assert pool.submit(example_job("scene-theirs", scene=theirs, problem_key="problem-R"),
                       worker_id=other) == other
    assert not events.done("scene-theirs")["scene-theirs"].stale
    assert pool.submit(example_job("scene-ours", scene=ours, problem_key="problem-Q"),
                       worker_id=holder) == holder
    assert not events.done("scene-ours")["scene-ours"].stale
    assert sorted(pool.idle_workers()) == sorted([holder, other])
    assert pool.submit(example_job("scene-next", scene=ours, problem_key="problem-P")) == holder
    assert events.done("scene-next")["scene-next"].worker_id == holder


def test_a_pool_opened_after_its_workers_joined_sees_them_at_once(cluster):
    """Both workers hold their tokens before this second pool exists: it learns of them from
    the tokens' history on its first call, not at its first roll call (ROLL_CALL_S later)."""
    from coordinator.worker_pool import ROLL_CALL_S, WorkerPool

    started = time.monotonic()
    with WorkerPool(cluster.session) as late:
        joined: set[str] = set()
        while len(joined) < 2 and time.monotonic() - started < ROLL_CALL_S / 2:
            joined |= {e.worker_id for e in late.events(0.1) if isinstance(e, WorkerJoined)}
        assert joined == set(cluster.worker_ids)


def test_a_pool_opened_while_a_worker_runs_another_coordinators_job_keeps_off_it(cluster):
    """The worker's busy token (for the first pool's job) exists before the second pool does:
    from the token's history the second pool knows the worker is busy elsewhere, and offers it
    nothing until the job is done."""
    from coordinator.worker_pool import WorkerPool

    worker_id = cluster.worker_ids[0]
    slow = _slow_job("slow-seen-late", SLOW_S)
    assert cluster.pool.submit(slow, worker_id=worker_id) == worker_id
    deadline = time.monotonic() + 10
    while not any(r.ok is not None for r in
                  cluster.session.liveliness().get(Keys().all_busy, timeout=0.5)):
        assert time.monotonic() < deadline, "the worker never said it was busy"
    with WorkerPool(cluster.session) as late:
        while _state(late, worker_id) is None:
            assert time.monotonic() < deadline, "the second pool never saw the worker"
            late.events(0.05)
        late.events(0.2)
        assert _state(late, worker_id) == "elsewhere"
        assert late.submit(example_job("too-soon"), worker_id=worker_id) is None
        assert not _answered(cluster, "slow-seen-late")  # all this while it was running
        cluster.events.done("slow-seen-late", timeout=SLOW_S + 10)
        while _state(late, worker_id) != "idle":
            assert time.monotonic() < deadline + SLOW_S, "the worker stayed busy elsewhere"
            late.events(0.05)


def _state(pool, worker_id: str) -> str | None:
    """A pool's state for one worker (``None``: it does not know the worker)."""
    return next((i.state for i in pool.workers() if i.worker_id == worker_id), None)


def _answered(cluster, job_id: str) -> bool:
    """Whether the first pool has heard the answer to ``job_id`` (without waiting)."""
    cluster.events.pump(0.0)
    return any(isinstance(e, JobDone) and e.result.job_id == job_id for e in cluster.events.backlog)


def test_events_waits_its_timeout_out_when_nothing_happens(cluster):
    """``events(timeout)`` returns nothing only after ``timeout`` seconds (a loop around it
    sleeps there rather than spinning). A lower bound: a loaded machine only makes it longer."""
    pool, events = cluster.pool, cluster.events
    events.pump(0.2)  # the joins and hellos
    for _ in range(5):
        started = time.monotonic()
        if pool.events(0.3) == []:
            assert time.monotonic() - started >= 0.3
            break
    else:
        pytest.fail("events kept coming with no job out")
    # And no wait at all when asked for none, nor once woken (from any thread): upper bounds
    # far above any scheduling delay.
    started = time.monotonic()
    pool.events(0.0)
    assert time.monotonic() - started < 0.5
    pool.wake()
    started = time.monotonic()
    pool.events(5.0)
    assert time.monotonic() - started < 0.5


def test_a_closed_pool_refuses_to_be_used(cluster):
    from coordinator.worker_pool import WorkerPool

    late = WorkerPool(cluster.session)
    late.close()
    late.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        late.submit(example_job("after-close"))
    with pytest.raises(RuntimeError, match="closed"):
        late.events(0.0)


def test_a_worker_speaking_another_protocol_is_never_given_a_job(cluster, impostor, caplog):
    """A worker whose hello says job protocol ``PROTOCOL_VERSION + 1`` cannot read our jobs:
    the pool says so when the hello comes, never sends it a job, even asked for it by id, and
    ``submit`` returns ``None`` when only that worker is free."""
    pool, events = cluster.pool, cluster.events
    other = PROTOCOL_VERSION + 1
    with caplog.at_level(logging.WARNING, logger="coordinator.worker_pool"):
        impostor.join("future-worker", protocol=other)
        events.wait_for(lambda e: e == WorkerJoined("future-worker"), 10.0)
        _until(cluster, lambda: _info(cluster, "future-worker").protocol == other,
               "the hello of future-worker")
    assert (f"worker future-worker speaks job protocol {other}, this coordinator "
            f"{PROTOCOL_VERSION}: no jobs for it") in caplog.text
    try:
        # Not offered as idle either: the scheduler would build jobs for it on every turn.
        assert "future-worker" not in pool.idle_workers()
        assert pool.submit(example_job("for-the-future"), worker_id="future-worker") is None
        first, second = cluster.worker_ids
        # jobs that run a while, so that no answer frees a worker before the third submit
        assert pool.submit(_slow_job("proto-1", SLOW_S), worker_id=first) == first
        assert pool.submit(_slow_job("proto-2", SLOW_S), worker_id=second) == second
        assert pool.submit(example_job("proto-3")) is None  # only future-worker is free
        assert set(events.done("proto-1", "proto-2")) == {"proto-1", "proto-2"}
        fallback = pool.submit(example_job("proto-4"))
        assert fallback in cluster.worker_ids
        events.done("proto-4")
        assert impostor.jobs == []
        info = _info(cluster, "future-worker")
        assert info.state == "idle"  # idle, yet never chosen
        assert (info.jobs_done, info.busy_s, info.job_id) == (0, 0.0, None)  # it never worked
    finally:
        impostor.leave()
        events.wait_for(lambda e: e == WorkerLeft("future-worker"), 10.0)


def test_results_from_a_worker_never_seen_or_gone_are_stale_and_the_real_answer_counts(
        cluster, impostor):
    """A job in flight on a real worker is answered first by a worker id the pool never saw,
    then by a worker that held the same job and left: both answers are stale (not the job's
    answer), the real worker keeps its lease and nothing is counted for it, and its own answer
    is the fresh one."""
    pool, events = cluster.pool, cluster.events
    real = cluster.worker_ids[1]
    job = _slow_job("haunted", SLOW_S)

    impostor.join("departed-worker")
    events.wait_for(lambda e: e == WorkerJoined("departed-worker"), 10.0)
    assert pool.submit(job, worker_id="departed-worker") == "departed-worker"
    end = time.monotonic() + 5.0
    while not impostor.jobs:
        assert time.monotonic() < end, "the departing worker never got its job"
        time.sleep(0.01)
    impostor.leave()
    events.wait_for(lambda e: e == JobLost("departed-worker", job, "its worker left"), 10.0)
    events.wait_for(lambda e: e == WorkerLeft("departed-worker"), 1.0)

    assert pool.submit(job, worker_id=real) == real  # the same job and attempt, again
    counted = _info(cluster, real).jobs_done
    for stranger in ("ghost-worker", "departed-worker"):
        impostor.answer(pool.coordinator_id, stranger, _failed("haunted", 0, stranger))
        heard = events.wait_for(lambda e: isinstance(e, JobDone)
                                and e.result.job_id == "haunted")
        assert (heard.worker_id, heard.stale) == (stranger, True)
        held = _info(cluster, real)
        assert (held.state, held.job_id, held.job_attempt) == ("busy", "haunted", 0)
        assert held.jobs_done == counted
        assert stranger not in [i.worker_id for i in pool.workers()]

    own = events.wait_for(lambda e: isinstance(e, JobDone) and e.result.job_id == "haunted",
                          SLOW_S + 10.0)
    assert (own.worker_id, own.stale, own.result.status) == (real, False, "timeout")
    assert _info(cluster, real).jobs_done == counted + 1
    assert real in pool.idle_workers()


def test_a_worker_that_never_says_hello_is_known_by_its_id(cluster, impostor):
    """Until its hello, a worker's host and pid are read from its id (``host-pid-suffix``)."""
    impostor.join("rack7-4242-a1b2c3", hello=False)
    cluster.events.wait_for(lambda e: e == WorkerJoined("rack7-4242-a1b2c3"), 10.0)
    info = _info(cluster, "rack7-4242-a1b2c3")
    assert (info.host, info.pid, info.refiners) == ("rack7", 4242, None)
    impostor.leave()
    cluster.events.wait_for(lambda e: e == WorkerLeft("rack7-4242-a1b2c3"), 10.0)


@pytest.mark.parametrize("over", [0, 1])
def test_an_answer_of_exactly_the_size_limit_is_read(cluster, impostor, monkeypatch, over):
    """The limit is the largest answer read: one byte more and its job is lost."""
    import coordinator.worker_pool as pool_module

    pool, events = cluster.pool, cluster.events
    impostor.join("sized-worker")
    events.wait_for(lambda e: e == WorkerJoined("sized-worker"), 10.0)
    job = example_job(f"sized-{over}")
    assert pool.submit(job, worker_id="sized-worker") == "sized-worker"
    answer = _failed(job.job_id, 0, "x" * 100)
    monkeypatch.setattr(pool_module, "MAX_ANSWER_BYTES", len(answer.to_msgpack()) - over)
    impostor.answer(pool.coordinator_id, "sized-worker", answer)
    heard = events.wait_for(lambda e: (isinstance(e, JobDone) and e.result.job_id == job.job_id)
                            or (isinstance(e, JobLost) and e.job == job), 10.0)
    assert isinstance(heard, JobLost if over else JobDone)
    impostor.leave()


def test_a_busy_token_heard_before_its_worker_joined_counts_when_it_joins(cluster, impostor):
    """The pool's subscribers to workers and to busy tokens each get their history in their own
    order: a worker busy for another coordinator may be heard busy before it is heard at all.
    When it joins it is busy elsewhere, not idle; when the token goes, idle."""
    pool, events = cluster.pool, cluster.events
    busy = impostor.session.liveliness().declare_token(Keys().busy("early-worker", "c-other"))
    end = time.monotonic() + 5.0
    while not any(r.ok is not None for r in
                  cluster.session.liveliness().get(Keys().busy("early-worker", "*"),
                                                   timeout=0.5)):
        assert time.monotonic() < end, "the busy token is not seen"
    events.pump(0.2)  # the pool hears it now, of a worker it does not know
    impostor.join("early-worker")
    events.wait_for(lambda e: e == WorkerJoined("early-worker"), 10.0)
    assert _info(cluster, "early-worker").state == "elsewhere"
    assert "early-worker" not in pool.idle_workers()
    busy.undeclare()
    _until(cluster, lambda: _info(cluster, "early-worker").state == "idle",
           "early-worker idle once its busy token is gone")
    impostor.leave()
    events.wait_for(lambda e: e == WorkerLeft("early-worker"), 10.0)
