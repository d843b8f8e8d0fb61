"""The worker pool against real worker processes over real zenoh sessions, refining for real."""

from __future__ import annotations

import json
import logging
import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path

import msgpack
import pytest

from common.refinement import PROTOCOL_VERSION, Budget
from common.transport import LEASE_MS, Keys, free_tcp_endpoint
from coordinator.local_workers import LocalWorkers
from coordinator.worker_pool import JobDone, JobLost, WorkerJoined, WorkerLeft
from tests.transport.conftest import example_job

ROOT = Path(__file__).resolve().parents[2]


def _until_hellos(cluster, count: int, timeout: float = 10.0) -> list:
    """The pool's workers once ``count`` of them have answered the info query."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        infos = cluster.pool.workers()
        if sum(i.refiners is not None for i in infos) >= count:
            return infos
        cluster.events.pump(0.05)
    pytest.fail(f"no hello from {count} workers within {timeout} s: {cluster.pool.workers()}")


def _info(cluster, worker_id: str):
    """The pool's current view of one worker."""
    return next(i for i in cluster.pool.workers() if i.worker_id == worker_id)


def test_both_workers_join_and_say_who_they_are(cluster):
    assert cluster.join_s < 10.0
    infos = _until_hellos(cluster, 2)
    assert sorted(i.pid for i in infos) == sorted(cluster.workers.pids)
    assert cluster.pool.worker_count() == 2
    for info in infos:
        assert info.state == "idle" and info.protocol == PROTOCOL_VERSION
        assert "pick_place" in info.refiners
        plain = info.to_plain()  # what GET /v1/workers will serve
        assert (plain["worker_id"], plain["pid"], plain["state"], plain["refiners"]) == (
            info.worker_id, info.pid, "idle", list(info.refiners))
        json.dumps(plain)
    assert sorted(cluster.pool.idle_workers()) == sorted(cluster.worker_ids)


def test_example_job_is_refined_by_a_worker(cluster):
    job = example_job("refine-me", attempt=3)
    busy_before = {i.worker_id: i.busy_s for i in cluster.pool.workers()}
    sent = time.monotonic()
    worker_id = cluster.pool.submit(job)
    assert worker_id in cluster.worker_ids
    busy = next(i for i in cluster.pool.workers() if i.worker_id == worker_id)
    assert (busy.state, busy.job_id, busy.job_attempt) == ("busy", "refine-me", 3)
    done = cluster.events.done("refine-me")["refine-me"]
    assert (done.worker_id, done.stale) == (worker_id, False)
    assert done.result.status == "refined" and done.result.attempt == 3
    assert len(done.result.concretizations) == len(job.steps)
    assert worker_id in cluster.pool.idle_workers()
    # The worker's busy time grew by the job's time with it: more than nothing, less than the
    # time since it was sent (the fixture's workers have run other tests' jobs before).
    grown = _info(cluster, worker_id).busy_s - busy_before[worker_id]
    assert 0.0 < grown <= time.monotonic() - sent


def test_a_job_for_an_unknown_domain_gets_a_worker_error_and_the_worker_serves_on(cluster):
    worker_id = cluster.worker_ids[0]
    bad = example_job("nope-job", domain="nope", problem_key="nope-problem")
    assert cluster.pool.submit(bad, worker_id=worker_id) == worker_id
    done = cluster.events.done("nope-job")["nope-job"]
    failure = done.result.failure
    assert done.result.status == "failed" and not done.stale
    assert failure.depth is None and failure.facts == ()
    assert failure.reason.startswith("worker error:") and "nope" in failure.reason
    assert cluster.workers.alive() == [True, True]
    assert cluster.pool.submit(example_job("after-nope"), worker_id=worker_id) == worker_id
    assert cluster.events.done("after-nope")["after-nope"].result.status == "refined"


def test_undecodable_job_payloads_do_not_stop_a_worker(cluster):
    worker_id = cluster.worker_ids[1]
    jobs_key = Keys().job(worker_id)
    cluster.session.put(jobs_key, b"\xc1 not msgpack")  # no job id: dropped
    nowhere = example_job("no-reply-to").to_plain()  # reply_to "": no one to answer
    cluster.session.put(jobs_key, msgpack.packb(nowhere))
    wrong = example_job("old-protocol", reply_to=cluster.pool.coordinator_id).to_plain() | {
        "v": 99}
    cluster.session.put(jobs_key, msgpack.packb(wrong))  # an id and a coordinator: answered
    answer = cluster.events.done("old-protocol")["old-protocol"]
    assert answer.stale  # the pool never sent it
    assert answer.result.status == "failed"
    assert answer.result.failure.reason.startswith("worker error: unreadable job")
    assert cluster.pool.submit(example_job("after-garbage"), worker_id=worker_id) == worker_id
    done = cluster.events.done("after-garbage")["after-garbage"]
    assert done.result.status == "refined" and not done.stale


def test_submit_returns_none_when_every_worker_is_busy(cluster):
    first = cluster.pool.submit(example_job("busy-1"))
    second = cluster.pool.submit(example_job("busy-2"))
    assert {first, second} == set(cluster.worker_ids)
    assert cluster.pool.idle_workers() == []
    assert cluster.pool.submit(example_job("busy-3")) is None
    with pytest.raises(ValueError, match="in flight"):
        cluster.pool.submit(example_job("busy-1"))
    assert set(cluster.events.done("busy-1", "busy-2")) == {"busy-1", "busy-2"}
    assert sorted(cluster.pool.idle_workers()) == sorted(cluster.worker_ids)


def test_results_that_do_not_decode_are_dropped(cluster, caplog):
    results_key = Keys().result(cluster.pool.coordinator_id, cluster.worker_ids[0])
    wrong = {"v": 99, "kind": "refinement-result", "job_id": "x", "attempt": 0}
    with caplog.at_level(logging.WARNING, logger="coordinator.worker_pool"):
        cluster.session.put(results_key, msgpack.packb(wrong))
        cluster.session.put(results_key, b"\xc1")
        cluster.session.put(results_key, msgpack.packb({"v": 1, "kind": "refinement-result"}))
        assert cluster.pool.events(0.5) == []
    dropped = [r.getMessage() for r in caplog.records if "dropped a result" in r.getMessage()]
    assert len(dropped) == 3 and "version 99" in dropped[0]
    assert cluster.pool.submit(example_job("after-bad-results")) is not None
    cluster.events.done("after-bad-results")


def test_a_job_without_an_answer_in_time_is_lost_and_its_late_answer_is_stale(cluster):
    worker_id = cluster.worker_ids[0]
    pool = cluster.pool
    grace, pool.grace = pool.grace, 0.0
    try:
        # A scene the worker has not seen makes it build a world (~0.05 s), far beyond 1 ms.
        scene = replace(example_job("x").scene, metadata=(("name", "overrun"),))
        job = example_job("overrun", scene=scene, budget=Budget(max_time=0.001))
        assert pool.submit(job, worker_id=worker_id) == worker_id
        lost = cluster.events.wait_for(lambda e: isinstance(e, JobLost) and e.job == job)
        assert lost.worker_id == worker_id and "no answer within" in lost.reason
        overdue = next(i for i in pool.workers() if i.worker_id == worker_id)
        assert overdue.state == "overdue" and worker_id not in pool.idle_workers()
        assert pool.submit(example_job("not-now"), worker_id=worker_id) is None
        late = cluster.events.done("overrun")["overrun"]
        assert late.stale and late.worker_id == worker_id
        assert worker_id in pool.idle_workers()
    finally:
        pool.grace = grace


def test_killing_a_busy_worker_loses_its_job_and_the_worker(cluster, tmp_path):
    pool, events = cluster.pool, cluster.events
    with LocalWorkers(cluster.endpoint, 1, log_dir=tmp_path) as extra:
        joined = events.wait_for(lambda e: isinstance(e, WorkerJoined), 20.0)
        worker_id = joined.worker_id
        assert extra.index_of(worker_id) == 0
        job = example_job("doomed", scene=replace(example_job("x").scene,
                                                  metadata=(("name", "doomed"),)))
        assert pool.submit(job, worker_id=worker_id) == worker_id
        killed = time.monotonic()
        extra.kill(0)
        lost = events.wait_for(lambda e: e == JobLost(worker_id, job, "its worker left"), 5.0)
        assert time.monotonic() - killed < 2.0
        left = events.wait_for(lambda e: e == WorkerLeft(worker_id), 1.0)
        assert events.history.index(lost) < events.history.index(left)
        assert extra.alive() == [False]
    assert worker_id not in [i.worker_id for i in pool.workers()]


def test_an_in_process_worker_stops_when_its_stop_event_is_set(cluster):
    from workers.service import run_worker

    stop = threading.Event()
    codes: list[int] = []
    thread = threading.Thread(
        target=lambda: codes.append(run_worker([cluster.endpoint], worker_id="in-process",
                                               stop=stop)),
        daemon=True,
    )
    thread.start()
    try:
        cluster.events.wait_for(lambda e: e == WorkerJoined("in-process"), 20.0)
        assert cluster.pool.submit(example_job("in-process-job"), worker_id="in-process")
        done = cluster.events.done("in-process-job")["in-process-job"]
        assert done.result.status == "refined"
    finally:
        stop.set()
        thread.join(5.0)
    assert codes == [0]
    cluster.events.wait_for(lambda e: e == WorkerLeft("in-process"), 5.0)


@pytest.mark.slow
def test_a_hung_worker_is_dropped_after_the_lease_and_rejoins_when_it_resumes(cluster, tmp_path):
    pool, events = cluster.pool, cluster.events
    with LocalWorkers(cluster.endpoint, 1, log_dir=tmp_path) as extra:
        worker_id = events.wait_for(lambda e: isinstance(e, WorkerJoined), 20.0).worker_id
        job = example_job("hung", problem_key="hung")
        assert pool.submit(job, worker_id=worker_id) == worker_id
        os.kill(extra.pids[0], signal.SIGSTOP)
        stopped = time.monotonic()
        try:
            events.wait_for(lambda e: e == WorkerLeft(worker_id), 10.0)
            waited = time.monotonic() - stopped
        finally:
            os.kill(extra.pids[0], signal.SIGCONT)
        assert LEASE_MS / 1000 - 0.5 < waited < LEASE_MS / 1000 + 1.5
        events.wait_for(lambda e: e == JobLost(worker_id, job, "its worker left"), 0.0)
        events.wait_for(lambda e: e == WorkerJoined(worker_id), 10.0)
    events.wait_for(lambda e: e == WorkerLeft(worker_id), 5.0)


LAUNCH_AND_WAIT = """
import sys, time
from coordinator.local_workers import LocalWorkers
workers = LocalWorkers(sys.argv[1], 1)  # no coordinator listens: the worker keeps retrying
print(workers.pids[0], flush=True)
time.sleep(60)
"""


def test_local_workers_exit_when_their_launcher_dies():
    launcher = subprocess.Popen([sys.executable, "-c", LAUNCH_AND_WAIT, free_tcp_endpoint()],
                                stdout=subprocess.PIPE, text=True, cwd=ROOT)
    try:
        worker_pid = int(launcher.stdout.readline())
    finally:
        launcher.kill()
        launcher.wait()
    end = time.monotonic() + 5.0
    while _running(worker_pid) and time.monotonic() < end:
        time.sleep(0.05)
    assert not _running(worker_pid)


def _running(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie awaiting its reaper counts as gone)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return False
    return state != "Z"


def test_a_worker_holding_the_scene_gets_jobs_naming_it_and_one_lacking_it_gets_it_sent(cluster):
    """Scenes travel once per worker: after a worker answers a job of a scene, the next job of
    that scene goes to it by digest only; a worker that lacks a scene the pool thought it held
    answers ``missing-scene``, and the pool sends the job again with its scene, unseen by the
    caller."""
    first, second = cluster.worker_ids
    scene = example_job("x").scene

    def job(job_id, name):
        return example_job(job_id, scene=replace(scene, metadata=(("name", name),)))

    seen: list[tuple[str, dict]] = []
    spies = [cluster.session.declare_subscriber(Keys().job(w), lambda sample, w=w: seen.append(
        (w, msgpack.unpackb(sample.payload.to_bytes(), raw=False)))) for w in (first, second)]
    try:
        one, two = job("scene-1", "new-to-first"), job("scene-2", "new-to-first")
        assert cluster.pool.submit(one, worker_id=first) == first
        assert cluster.events.done("scene-1")["scene-1"].result.status == "refined"
        info = next(i for i in cluster.pool.workers() if i.worker_id == first)
        assert one.scene_digest in info.scenes
        assert cluster.pool.submit(two, worker_id=first) == first
        assert cluster.events.done("scene-2")["scene-2"].result.status == "refined"
        # The pool's view made wrong on purpose: the second worker "holds" a scene it never saw.
        three = job("scene-3", "new-to-second")
        cluster.pool._workers[second].info.scenes.append(three.scene_digest)
        assert cluster.pool.submit(three, worker_id=second) == second
        done = cluster.events.done("scene-3")
        assert done["scene-3"].result.status == "refined" and not done["scene-3"].stale
        assert three.scene_digest in done["scene-3"].result.scenes
    finally:
        for spy in spies:
            spy.undeclare()
    carried = [(w, m["job_id"], m["scene"] is not None) for w, m in seen]
    assert carried == [(first, "scene-1", True), (first, "scene-2", False),
                       (second, "scene-3", False), (second, "scene-3", True)]


def _slow_job(job_id: str, seconds: float):
    """A pick of a can boxed in by six others: every grasp fails, so the job runs until its
    time budget is spent."""
    import math

    from common.pick_place import outcomes, pick_place_scene, start_state
    from common.refinement import ActionRef, PathStep, RefinementJob

    ring = [(f"ring{k}", 0.55 + 0.07 * math.cos(k * math.pi / 3),
             0.25 + 0.07 * math.sin(k * math.pi / 3)) for k in range(6)]
    problem = pick_place_scene([("red", 0.55, 0.25), *ring])
    pick = ActionRef("pick", ("red", "grasp_red", "traj_red"))
    return RefinementJob(job_id, "boxed-in", "pick_place", problem.scene,
                         start_state(problem.scene),
                         (PathStep(pick, "ok", outcomes(pick, problem.params)),),
                         budget=Budget(samples_per_action=10**6, max_time=seconds),
                         params=problem.params.to_plain())


def test_a_worker_holds_one_job_and_another_coordinator_waits_until_it_is_done(cluster):
    from common.refinement import RefinementFailure, RefinementResult
    from coordinator.worker_pool import WorkerPool
    from tests.transport.conftest import EventStream

    worker_id = cluster.worker_ids[0]
    with WorkerPool(cluster.session) as other:
        assert other.coordinator_id != cluster.pool.coordinator_id
        theirs = EventStream(other)
        deadline = time.monotonic() + 10
        while worker_id not in other.idle_workers():
            assert time.monotonic() < deadline, "the second coordinator never saw the worker"
            theirs.pump(0.05)
        answers: list[RefinementResult] = []
        probe = cluster.session.declare_subscriber(
            Keys().result("probe", worker_id),
            lambda sample: answers.append(RefinementResult.from_msgpack(sample.payload.to_bytes())))
        try:
            slow = _slow_job("slow-1", 1.5)
            assert cluster.pool.submit(slow, worker_id=worker_id) == worker_id
            # A job from a third coordinator while the worker holds slow-1: answered busy.
            sneaky = replace(example_job("sneaky"), reply_to="probe")
            cluster.session.put(Keys().job(worker_id), sneaky.to_msgpack())
            while not answers:
                assert time.monotonic() < deadline, "the worker did not refuse the second job"
                time.sleep(0.01)
            assert (answers[0].job_id, answers[0].status) == ("sneaky", "busy")
        finally:
            probe.undeclare()
        # The busy token tells the second coordinator to keep off until slow-1 is done.
        while next(i for i in other.workers() if i.worker_id == worker_id).state != "elsewhere":
            assert time.monotonic() < deadline
            theirs.pump(0.05)
        assert worker_id not in other.idle_workers()
        assert other.submit(example_job("not-yet"), worker_id=worker_id) is None
        done = cluster.events.done("slow-1")["slow-1"]
        assert done.result.status == "timeout" and not done.stale
        while worker_id not in other.idle_workers():
            assert time.monotonic() < deadline + 10
            theirs.pump(0.05)
        job = example_job("now")
        assert other.submit(job, worker_id=worker_id) == worker_id
        # Had another coordinator's job come first, the worker's "busy" would send it back:
        refusal = RefinementResult("now", 0, "busy", (), RefinementFailure(None, (), "busy"))
        other._inbox.put(("result", Keys().result(other.coordinator_id, worker_id),
                          refusal.to_msgpack()))
        lost = theirs.wait_for(lambda e: isinstance(e, JobLost) and e.job == job)
        assert lost.reason == "the worker was busy with another coordinator's job"
        assert worker_id not in other.idle_workers()  # it backs off for a moment
        assert not [e for e in theirs.history if isinstance(e, JobDone) and not e.stale
                    and e.result.job_id != "now"]


def test_an_answer_over_the_size_limit_is_not_read_and_its_job_is_lost(cluster, monkeypatch):
    import coordinator.worker_pool as pool_module

    monkeypatch.setattr(pool_module, "MAX_ANSWER_BYTES", 1000)  # a refined example is larger
    worker_id = cluster.worker_ids[1]
    job = example_job("too-big")
    assert cluster.pool.submit(job, worker_id=worker_id) == worker_id
    lost = cluster.events.wait_for(lambda e: isinstance(e, JobLost) and e.job == job)
    assert lost.reason.startswith("its answer was ") and "over the limit of 1000" in lost.reason
    assert worker_id in cluster.pool.idle_workers()
    info = _info(cluster, worker_id)  # what GET /v1/workers shows of it: idle, no job
    assert (info.state, info.job_id, info.job_attempt) == ("idle", None, None)


def test_a_worker_whose_coordinator_goes_away_joins_the_next_one_with_a_new_session(tmp_path):
    """The coordinator's session closes and another listens at the same endpoint: the worker,
    whose only link closed, drops its session for a new one and serves the new coordinator."""
    import zenoh

    from common.transport import session_config
    from coordinator.worker_pool import WorkerPool
    from tests.transport.conftest import EventStream
    from workers.service import POLL_S

    endpoint = free_tcp_endpoint()
    with LocalWorkers(endpoint, 1, log_dir=tmp_path, verbose=True) as workers:
        for round_ in (1, 2):
            with zenoh.open(session_config(listen=[endpoint])) as session, \
                    WorkerPool(session) as pool:
                events = EventStream(pool)
                worker_id = events.wait_for(lambda e: isinstance(e, WorkerJoined), 20.0).worker_id
                assert pool.submit(example_job(f"round-{round_}"), worker_id=worker_id)
                done = events.done(f"round-{round_}", timeout=20.0)[f"round-{round_}"]
                assert done.result.status == "refined"
                if round_ == 2:
                    workers.close()  # while its coordinator is still there: no loss to see
            if round_ == 1:
                # Nobody listens for a while (a restart takes some): long enough for the worker
                # to see its link gone before zenoh could reconnect the old session to the next.
                time.sleep(4 * POLL_S)
    log_text = "".join(p.read_text() for p in tmp_path.glob("*.log"))
    assert log_text.count("joining again with a new session") == 1, log_text[-2000:]


def test_a_worker_whose_join_was_never_announced_is_found_by_the_roll_call(tmp_path, monkeypatch,
                                                                           caplog):
    """The pool hears no liveliness announcement at all (its subscriber is gone, as when a
    router fails to pass a token on): the roll call still finds the worker, which then works."""
    import zenoh

    from common.transport import session_config
    from coordinator import worker_pool
    from tests.transport.conftest import EventStream

    monkeypatch.setattr(worker_pool, "ROLL_CALL_S", 0.5)
    endpoint = free_tcp_endpoint()
    with zenoh.open(session_config(listen=[endpoint])) as session, \
            worker_pool.WorkerPool(session) as pool:
        pool._liveliness.undeclare()
        events = EventStream(pool)
        with LocalWorkers(endpoint, 1, log_dir=tmp_path), caplog.at_level(logging.WARNING):
            worker_id = events.wait_for(lambda e: isinstance(e, WorkerJoined), 20.0).worker_id
            assert f"worker {worker_id} was missed" in caplog.text
            assert pool.submit(example_job("roll-called"), worker_id=worker_id)
            assert events.done("roll-called", timeout=20.0)["roll-called"].result.status \
                == "refined"
            assert [e for e in events.history if isinstance(e, WorkerJoined)] \
                == [WorkerJoined(worker_id)]
