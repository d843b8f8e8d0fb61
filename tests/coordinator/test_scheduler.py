"""The scheduler: many problems on one pool, with scripted refiners (``tests.coordinator.toy``).

Fair shares are derived by hand; the rest checks what a user of a shared service relies on:
both problems solve, a serial problem leaves the other workers to the others, cancelling stops
a problem's jobs and drops its late answers, time limits hold per problem, and one problem's
error or slow root solve never holds up another.
"""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import pytest

from common.refinement import ActionRef
from coordinator.abstract_model import AbstractModel
from coordinator.scheduler import Scheduler, fair_share
from coordinator.solve_types import SolveOptions
from tests.coordinator.test_hplan import COINS, GATHER, ROUTES, TOSS
from tests.coordinator.toy import FakeDispatcher, instance, outcomes, run_all

CHAIN = instance(
    "chain", "a b c d g - loc r1 r2 r3 r4 r5 - traj",
    ["(at s)", "(link s a r1)", "(link a b r2)", "(link b c r3)", "(link c d r4)",
     "(link d g r5)"], "(at g)", ["(at s)"])
"""Five moves in a row: one RTL path, so never more than one job at a time."""


def _problem(pid, in_flight=0, priority=1.0, seq=0):
    return SimpleNamespace(id=pid, seq=seq, priority=priority,
                           state=SimpleNamespace(leases=dict.fromkeys(range(in_flight))))


def test_fair_share_splits_idle_workers_by_priority_among_those_that_can_use_them():
    a, b = _problem("a", seq=0), _problem("b", seq=1)
    assert fair_share([a, b], {"a": 9, "b": 9}, 4) == {"a": 2, "b": 2}
    # Priority 3 against 1, by hand: a (a tie, a is older), b (0 < 1/3), a (1/3 < 1), a (2/3 < 1).
    heavy = _problem("a", priority=3.0, seq=0)
    assert fair_share([heavy, b], {"a": 9, "b": 9}, 4) == {"a": 3, "b": 1}
    # Jobs already in flight count: a holds 2, so b gets the next two, then they alternate.
    busy = _problem("a", in_flight=2, seq=0)
    assert fair_share([busy, b], {"a": 9, "b": 9}, 3) == {"a": 1, "b": 2}
    # A problem that can use one job (its first path) leaves the rest to the other.
    assert fair_share([a, b], {"a": 1, "b": 9}, 4) == {"a": 1, "b": 3}
    assert fair_share([a, b], {"a": 1, "b": 1}, 4) == {"a": 1, "b": 1}
    assert fair_share([a, b], {"a": 0, "b": 0}, 4) == {}


def test_two_problems_on_one_pool_both_solve_with_full_coverage():
    dispatcher = FakeDispatcher(workers_count=3, seed=2)
    scheduler = Scheduler(dispatcher)
    coins = scheduler.submit(COINS, SolveOptions(time_limit=20.0))
    gather = scheduler.submit(GATHER, SolveOptions(time_limit=20.0))
    published = run_all(scheduler)
    for problem in (coins, gather):
        assert problem.state.status == "solved"
        assert problem.last.coverage == pytest.approx(1.0)
        mine = [s.coverage for p, s in published if p is problem]
        assert mine == sorted(mine) and mine[-1] == pytest.approx(1.0)
    assert coins.state.dag.refined_edges() == 15 and gather.state.stats.refined_actions == 6
    owners = {j.job_id.split("/")[1] for j in dispatcher.submitted}
    assert owners == {coins.id, gather.id}


def test_a_problem_in_its_first_path_phase_leaves_the_other_workers_to_the_other():
    in_flight = []
    dispatcher = FakeDispatcher(workers_count=4, seed=1, max_steps=1)
    scheduler = Scheduler(dispatcher)
    chain = scheduler.submit(CHAIN, SolveOptions(time_limit=20.0))
    coins = scheduler.submit(COINS, SolveOptions(time_limit=20.0))
    # No refinement is answered until both have refined at once (their root solves run in
    # threads of their own, in either order), so the two overlap whichever ends first.
    overlapped = []

    def hold(job) -> bool:
        if not overlapped and chain.state.refining and coins.state.refining:
            overlapped.append(True)
        return bool(job.steps) and not overlapped

    dispatcher.hold = hold

    def on_workers(problem) -> int:  # refinement jobs only, not world warm-ups
        return sum(problem.id in job_id and bool(job.steps)
                   for job_id, (_, job) in dispatcher.in_flight.items())

    # Counted while both refine: the chain's root solve (the first, so the slower to start) may
    # end after coins has taken every worker.
    dispatcher.on_submit = lambda job: in_flight.append(
        (chain.state.refining and coins.state.refining, on_workers(chain), on_workers(coins)))
    run_all(scheduler)
    assert chain.state.status == coins.state.status == "solved"
    while_both = [(c, k) for both, c, k in in_flight if both]
    assert max(c for c, _ in while_both) == 1  # the chain never had two workers at once
    # so coins had the other three (and, for a turn, the fourth: the chain's worker is handed
    # out before the chain's answer is merged, when the chain has nothing to send yet)
    assert max(k for _, k in while_both) >= 3


def test_cancelling_stops_a_problems_jobs_and_drops_its_late_answers():
    dispatcher = FakeDispatcher(workers_count=2, seed=3)
    scheduler = Scheduler(dispatcher)
    coins = scheduler.submit(COINS, SolveOptions(time_limit=20.0))
    toss = scheduler.submit(TOSS, SolveOptions(time_limit=20.0))
    dispatcher.hold = lambda job: coins.id in job.job_id and bool(job.steps)  # coins' wait
    for _ in range(2000):  # until coins has a job out
        scheduler.advance()
        if coins.state.leases:
            break
        scheduler.wait(0.005)
    assert coins.state.leases
    assert scheduler.cancel(coins.id) and not scheduler.cancel(coins.id)
    sent = len([j for j in dispatcher.submitted if coins.id in j.job_id])
    dispatcher.hold = False  # now its late answer comes
    run_all(scheduler)
    assert coins.state.status == "cancelled" and coins.last.status == "cancelled"
    assert coins.state.stats.refined_actions == 0 and not coins.state.leases
    assert scheduler.dropped >= 1  # its late answer reached nobody
    assert len([j for j in dispatcher.submitted if coins.id in j.job_id]) == sent
    assert toss.state.status == "solved" and toss.last.coverage == pytest.approx(1.0)


def test_each_problem_keeps_its_own_time_limit():
    dispatcher = FakeDispatcher(workers_count=2, seed=4)
    stuck = lambda a, n: () if a.args[-1:] == ("r1",) else None  # r1 never refines
    dispatcher.fail = stuck
    scheduler = Scheduler(dispatcher)
    slow = scheduler.submit(ROUTES, SolveOptions(time_limit=0.3, explore=0.0))
    quick = scheduler.submit(TOSS, SolveOptions(time_limit=20.0))
    started = time.perf_counter()
    run_all(scheduler)
    assert slow.state.status == "timeout" and slow.last.coverage == 0.0
    assert 0.3 <= slow.state.elapsed() < 2.0 and time.perf_counter() - started < 5.0
    assert quick.state.status == "solved"


def test_an_error_inside_one_problem_fails_it_alone():
    def broken(action: ActionRef):
        if action.schema == "toss":
            raise RuntimeError("the domain has a bug")
        return outcomes(action)

    bad = instance("bad", "g - loc rh rt - traj",
                   ["(at s)", "(link h g rh)", "(link t g rt)"], "(at g)", ["(at s)"])
    from dataclasses import replace

    bad = replace(bad, outcomes=broken)
    scheduler = Scheduler(FakeDispatcher(workers_count=2))
    failing = scheduler.submit(bad, SolveOptions(time_limit=20.0))
    fine = scheduler.submit(GATHER, SolveOptions(time_limit=20.0))
    run_all(scheduler)
    assert failing.state.status == "failed" and "the domain has a bug" in failing.state.error
    assert failing.last.status == "failed"
    assert fine.state.status == "solved"


def test_a_slow_root_solve_holds_up_no_other_problem():
    class SlowRoot(AbstractModel):
        def solve(self, state, steps_left, max_time=math.inf):
            time.sleep(1.0)
            return super().solve(state, steps_left, max_time)

    scheduler = Scheduler(FakeDispatcher(workers_count=2))
    slow = scheduler.submit(COINS, SolveOptions(time_limit=20.0), model=SlowRoot(COINS))
    quick = scheduler.submit(TOSS, SolveOptions(time_limit=20.0))
    while not quick.state.finished:
        scheduler.advance()
        scheduler.wait(0.01)
    assert quick.state.status == "solved" and slow.state.dag is None  # still in its root solve
    run_all(scheduler)
    assert slow.state.status == "solved"


def test_while_the_root_solve_runs_each_idle_worker_builds_the_problems_world_once():
    """A job of no steps per worker, naming the problem's scene, sent before any refinement job
    (the worlds build meanwhile), and never twice to one worker; its answer is dropped."""
    class SlowRoot(AbstractModel):
        def solve(self, state, steps_left, max_time=math.inf):
            time.sleep(0.3)
            return super().solve(state, steps_left, max_time)

    sent = []
    scheduler = Scheduler(FakeDispatcher(workers_count=2, on_submit=sent.append))
    coins = scheduler.submit(COINS, SolveOptions(time_limit=20.0), model=SlowRoot(COINS))
    run_all(scheduler)
    assert coins.state.status == "solved"
    warm_ups = [j for j in sent if not j.steps]
    assert sorted(j.job_id.rsplit("/", 1)[-1] for j in warm_ups) == ["w0", "w1"]
    assert all(j.scene_digest == COINS.scene.digest() for j in warm_ups)
    assert [bool(j.steps) for j in sent[:2]] == [False, False]  # both before any refinement
    assert scheduler.dropped == 2


def test_max_active_queues_the_others_highest_priority_first():
    scheduler = Scheduler(FakeDispatcher(workers_count=2), max_active=1)
    first = scheduler.submit(TOSS, SolveOptions(time_limit=20.0))
    scheduler.advance()  # it starts: the one active problem
    low = scheduler.submit(GATHER, SolveOptions(time_limit=20.0, priority=1.0))
    high = scheduler.submit(ROUTES, SolveOptions(time_limit=20.0, priority=5.0))
    published = run_all(scheduler)
    starts = [p.id for p in sorted((first, low, high), key=lambda p: p.started_at)]
    assert starts == [first.id, high.id, low.id]
    ended_before = {p.id for p, s in published if s.status == "solved"}
    assert ended_before == {first.id, low.id, high.id}
    # While the first ran, the others were not started (no snapshot of theirs said running).
    order = [(p.id, s.status) for p, s in published if s.status in ("running", "solved")]
    assert order.index((first.id, "solved")) < order.index((high.id, "running"))


def test_answers_for_jobs_the_scheduler_did_not_send_are_dropped_not_merged():
    from coordinator.events import JobDone
    from tests.coordinator.toy import fake_refine

    dispatcher = FakeDispatcher(workers_count=1)
    scheduler = Scheduler(dispatcher)
    problem = scheduler.submit(TOSS, SolveOptions(time_limit=20.0))
    run_all(scheduler)
    first = dispatcher.submitted[0]
    assert first.job_id.startswith(f"{scheduler.token}/{problem.id}/")
    before = (scheduler.dropped, problem.state.stats.refined_actions)
    assert scheduler.foreign == 0
    # The same answer again, as another scheduler's job (another token) and twice as a late one.
    from dataclasses import replace

    foreign = replace(first, job_id=first.job_id.replace(scheduler.token, "other", 1))
    for job in (foreign, first, first):
        dispatcher.inject.append(JobDone("w0", fake_refine(job, lambda a, n: None, {})))
    scheduler.wait()
    scheduler.advance()
    assert scheduler.dropped == before[0] + 3
    assert scheduler.foreign == 1  # the other scheduler's; the two late ones were ours
    assert problem.state.stats.refined_actions == before[1]


def test_a_problem_cancelled_in_line_never_starts_and_says_so():
    heard = []
    scheduler = Scheduler(FakeDispatcher(workers_count=1), max_active=1, listener=SimpleNamespace(
        snapshot=lambda p, s: heard.append((p.id, s.status)),
        finished=lambda p: heard.append((p.id, "finished")), tick=lambda: None))
    first = scheduler.submit(TOSS, SolveOptions(time_limit=20.0))
    scheduler.advance()
    waiting = scheduler.submit(GATHER, SolveOptions(time_limit=20.0))
    assert scheduler.cancel(waiting.id)
    run_all(scheduler)
    assert waiting.started_at is None and waiting.state.stats.jobs_submitted == 0
    assert heard.index((waiting.id, "cancelled")) < heard.index((waiting.id, "finished"))
    assert (first.id, "solved") in heard


def test_an_answer_the_pool_calls_stale_is_not_merged_even_for_the_job_in_flight():
    # The pool marks stale what comes from a worker it does not know or that holds no such job
    # (a replay, a worker gone): the loop must not take it as the answer of the job in flight.
    from coordinator.events import JobDone
    from tests.coordinator.toy import fake_refine

    dispatcher = FakeDispatcher(workers_count=1, hold=lambda job: bool(job.steps))
    scheduler = Scheduler(dispatcher)
    problem = scheduler.submit(TOSS, SolveOptions(time_limit=20.0))
    deadline = time.monotonic() + 20.0
    while not dispatcher.submitted and time.monotonic() < deadline:
        scheduler.advance()
        scheduler.wait()
    (job,) = dispatcher.submitted
    forged = fake_refine(job, lambda a, n: None, {})
    dispatcher.inject.append(JobDone("ghost", forged, stale=True))
    scheduler.wait()
    scheduler.advance()
    solve = problem.state
    assert solve.stats.stale_results == 1 and solve.stats.refined_actions == 0
    assert job.job_id in solve.leases
    dispatcher.hold = False
    run_all(scheduler)
    assert solve.status == "solved" and solve.stats.jobs_done >= 1
    assert solve.stats.stale_results == 1


def test_a_cancelled_command_does_not_hold_up_the_ones_behind_it():
    scheduler = Scheduler(FakeDispatcher(workers_count=1))
    dropped = scheduler.call_soon(lambda: "never")
    kept = scheduler.call_soon(lambda: "ran")
    assert dropped.cancel()
    scheduler.advance()  # one turn runs every command queued before it
    assert kept.done() and kept.result() == "ran"
    assert dropped.cancelled()


def test_forgetting_an_ended_problem_keeps_the_answers_of_the_others():
    dispatcher = FakeDispatcher(workers_count=2, seed=3, hold=lambda job: bool(job.steps))
    scheduler = Scheduler(dispatcher)
    coins = scheduler.submit(COINS, SolveOptions(time_limit=20.0))
    toss = scheduler.submit(TOSS, SolveOptions(time_limit=5.0))
    for _ in range(2000):  # until both have a job out (held)
        scheduler.advance()
        if coins.state.leases and toss.state.leases:
            break
        scheduler.wait(0.005)
    assert coins.state.leases and toss.state.leases
    assert scheduler.cancel(coins.id)
    scheduler.forget(coins.id)
    dispatcher.hold = False  # coins' late answer reaches nobody; toss's must still reach toss
    run_all(scheduler)
    assert toss.state.status == "solved" and toss.last.coverage == pytest.approx(1.0)
    assert scheduler.problems() == [toss]


class Described(FakeDispatcher):
    """Workers described as the pool describes them (``WorkerInfo``), holding their jobs."""

    def workers(self):
        from coordinator.pool_workers import WorkerInfo

        holding = {worker: job_id for job_id, (worker, _) in self.in_flight.items()}
        return [WorkerInfo(w, joined_at=0.0, job_id=holding.get(w)) for w in self._names()]

    def _names(self) -> list[str]:
        return FakeDispatcher.workers(self)

    def idle_workers(self) -> list[str]:
        busy = {w for w, _ in self.in_flight.values()}
        return [w for w in self._names() if w not in busy]


def test_the_worker_rows_name_the_problem_whose_job_each_worker_holds():
    dispatcher = Described(workers_count=2, hold=lambda job: bool(job.steps))
    scheduler = Scheduler(dispatcher)
    chain = scheduler.submit(CHAIN, SolveOptions(time_limit=20.0))
    for _ in range(2000):  # until its one job is out (CHAIN has one path: one job at a time)
        scheduler.advance()
        if chain.state.leases:
            break
        scheduler.wait(0.005)
    assert len(chain.state.leases) == 1
    rows = {r["worker_id"]: r["problem"] for r in scheduler.worker_rows()}
    assert sorted(rows.values(), key=str) == [None, chain.id]  # one holds chain's job
    dispatcher.hold = False
    run_all(scheduler)
    assert [r["problem"] for r in scheduler.worker_rows()] == [None, None]
