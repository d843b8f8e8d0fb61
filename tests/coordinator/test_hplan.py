"""The coordinator's loop on toy problems with scripted refiners: p/c order, leases under
concurrency, monotone coverage, DAG sharing, replanning after a failure, exploration (lazy
against eager replanning, and the order among several frontier nodes:
``test_frontier_order.py``)."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from common.policy_file import policy_from_plain, policy_to_plain
from common.refinement import RefinementFailure
from coordinator.events import JobDone
from coordinator.policy_export import policy_file
from tests.coordinator.toy import FakeDispatcher, instance, run, submit
from tests.coordinator.trees import SPLIT, Tree, tree_instance

ROUTES = instance(
    "routes", "g m - loc r1 r2 r3 - traj",
    ["(at s)", "(link s g r1)", "(link s m r2)", "(link m g r3)"], "(at g)", ["(at s)"])
"""s -r1-> g directly (the first plan), or s -r2-> m -r3-> g."""
TOSS = instance(
    "toss", "g - loc rh rt - traj",
    ["(at s)", "(link h g rh)", "(slow rh)", "(link t g rt)"], "(at g)", ["(at s)"])
"""A toss lands on h (0.8), whose way on is slow (c = 100), or t (0.2), whose way is fast."""
GATHER = instance(
    "gather", "m x y g - loc r1 r2 r3 r4 r5 - traj",
    ["(at s)", "(link h m r1)", "(link t m r2)", "(link m x r3)", "(link x y r4)",
     "(link y g r5)"], "(at g)", ["(at s)"])
"""Both toss outcomes meet again at m, then three more moves: the tail is refined once."""
COINS = instance(
    "coins", "c1 c2 c3 c4 - coin", [],
    "(and (flipped c1) (flipped c2) (flipped c3) (flipped c4))", [])
"""Four fair coins: 16 RTL paths, many frontier nodes at once."""


def tree_paths(solve):
    """(probability, leaf kind) of every RTL path of the refined DAG unfolded into a tree,
    computed by plain enumeration (not by the DAG's dynamic programme)."""
    out = []

    def walk(node, p):
        if node.edge is None:
            out.append((p, node.kind))
            return
        for outcome, child in node.edge.children:
            walk(child, p * outcome.probability)

    walk(solve.dag.root, 1.0)
    return out


def assert_monotone(snaps):
    coverage = [s.coverage for s in snaps]
    assert coverage == sorted(coverage), coverage


def test_replans_after_a_failure_with_facts():
    blocked = lambda a, n: ("(blocked r1)",) if a.args[-1:] == ("r1",) else None
    solve, snaps = run(ROUTES, FakeDispatcher(fail=blocked))
    assert solve.status == "solved"
    assert snaps[-1].coverage == pytest.approx(1.0)
    assert solve.stats.facts_learned == ["(blocked r1)"]
    assert len(solve.prg) == 2
    edge = solve.prg.nodes[1].edge
    assert edge.facts == ("(blocked r1)",) and edge.depth == 0 and edge.parent == 0
    actions = [n.edge.concretization.action.name for n in solve.dag.nodes if n.edge is not None]
    assert actions == ["(move s m r2)", "(move m g r3)"]


def test_exploration_reaches_a_solution_the_first_policy_cannot():
    # r1 never refines and its failures teach nothing: only trying another action helps.
    stuck = lambda a, n: () if a.args[-1:] == ("r1",) else None
    without, _ = run(ROUTES, FakeDispatcher(fail=stuck), explore=0.0, time_limit=1.0)
    assert without.status == "timeout" and without.totals().coverage == 0.0
    solve, snaps = run(ROUTES, FakeDispatcher(fail=stuck), explore=0.5, seed=3)
    assert solve.status == "solved", solve.summary()
    assert solve.stats.explorations >= 1
    assert snaps[-1].coverage == pytest.approx(1.0)


def test_pc_order_refines_the_cheap_likely_enough_branch_first():
    dispatcher = FakeDispatcher()
    solve, snaps = run(TOSS, dispatcher)
    first, second = dispatcher.submitted[:2]
    # heads: p/c = 0.8 / (2 * 100); tails: 0.2 / (2 * 1): tails first.
    assert [s.outcome for s in first.steps] == ["tails", "ok"]
    assert [s.action.schema for s in second.steps] == ["crawl"]
    covered = [s.coverage for s in snaps if s.jobs_done == 1]
    assert covered and covered[-1] == pytest.approx(0.2)
    assert solve.status == "solved" and snaps[-1].coverage == pytest.approx(1.0)


def test_random_order_also_solves():
    solve, snaps = run(TOSS, FakeDispatcher(), order="random", seed=5)
    assert solve.status == "solved"
    assert_monotone(snaps)


def test_equal_nodes_share_one_refined_subtree():
    solve, snaps = run(GATHER, FakeDispatcher())
    assert solve.status == "solved"
    assert solve.dag.merges == 1
    # toss, two moves to m, then m -> x -> y -> g once: 6 refined actions, not 9.
    assert solve.stats.refined_actions == 6 == solve.dag.refined_edges()
    assert snaps[-1].refined_paths == 2 == snaps[-1].total_paths
    paths = tree_paths(solve)
    assert math.fsum(p for p, k in paths if k == "goal") == pytest.approx(1.0)
    plain = policy_to_plain(policy_file(solve))
    again = policy_from_plain(plain)
    assert len(again.nodes) == len(solve.dag.nodes)
    children = [o.child for n in again.nodes if n.edge for o in n.edge.outcomes]
    assert len(children) > len(set(children))  # one node with two parents


def _guarded_refine(solve):
    """Make the DAG refuse to refine a node leased to another job than the one merging."""
    refine = solve.dag.refine

    def guarded(node, conc, outcomes, job_id, classify):
        assert node.lease in (None, job_id), f"node {node.id} leased to {node.lease}, {job_id} refines it"
        return refine(node, conc, outcomes, job_id, classify)

    guarded.guarded = True
    solve.dag.refine = guarded


def _run_checked(scheduler, problem):
    """Run, checking at every snapshot that leases are exclusive and that the coverage the DAG
    computes (not the snapshot's, which is clamped) never decreases."""
    solve = problem.state
    snaps, raw = [], []
    for snap in scheduler.follow(problem.id):
        if solve.dag is None:
            continue
        if not hasattr(solve.dag.refine, "guarded"):
            _guarded_refine(solve)
        leased = [lease.node.id for lease in solve.leases.values()]
        assert len(leased) == len(set(leased)), "two jobs refine from one node"
        assert all(solve.dag.nodes[i].kind == "frontier" for i in leased)
        raw.append(solve.totals().coverage)
        snaps.append(snap)
    assert all(b >= a - 1e-12 for a, b in zip(raw, raw[1:])), raw
    return snaps


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), workers=st.integers(2, 8),
       max_steps=st.one_of(st.none(), st.integers(1, 3)),
       lose=st.sampled_from([0.0, 0.2]), order=st.sampled_from(["pc", "random"]))
def test_leases_are_exclusive_and_coverage_monotone_under_concurrency(seed, workers, max_steps,
                                                                      lose, order):
    dispatcher = FakeDispatcher(workers_count=workers, seed=seed, lose_probability=lose,
                                max_steps=max_steps)
    scheduler, problem = submit(COINS, dispatcher, seed=seed, order=order)
    snaps = _run_checked(scheduler, problem)
    solve = problem.state
    assert solve.status == "solved"
    assert_monotone(snaps)
    paths = tree_paths(solve)
    assert len(paths) == 16 == snaps[-1].refined_paths == snaps[-1].total_paths
    assert math.fsum(p for p, _ in paths) == pytest.approx(1.0)
    # Each of the 15 internal nodes of the coin tree was refined exactly once.
    assert solve.dag.refined_edges() == 15 == solve.stats.refined_actions
    if workers > 1:
        assert dispatcher.max_in_flight > 1


def test_coverage_is_what_the_tree_enumeration_says_at_every_step():
    dispatcher = FakeDispatcher(workers_count=3, seed=1, max_steps=1)
    scheduler, problem = submit(COINS, dispatcher)
    solve = problem.state
    for snap in scheduler.follow(problem.id):
        if solve.dag is None:
            continue
        expected = math.fsum(p for p, kind in tree_paths(solve) if kind == "goal")
        assert snap.coverage == pytest.approx(expected, abs=1e-12)
        assert snap.goal_probability == pytest.approx(1.0)


def test_unreachable_goal_is_infeasible_at_once():
    dead = instance("dead", "g - loc", ["(at s)"], "(at g)", ["(at s)"])
    solve, snaps = run(dead, FakeDispatcher())
    assert solve.status == "infeasible" and snaps[-1].goal_probability == 0.0
    assert solve.stats.jobs_submitted == 0


def test_target_coverage_stops_early_as_partial():
    solve, snaps = run(TOSS, FakeDispatcher(), target_coverage=0.15)
    assert solve.status == "partial"
    assert snaps[-1].coverage == pytest.approx(0.2)


def test_the_loop_keeps_merging_and_publishing_while_the_solver_replans():
    import time

    from coordinator.abstract_model import AbstractModel

    class SlowReplans(AbstractModel):
        def solve(self, state, steps_left, max_time=math.inf):
            if state != self.init:
                time.sleep(1.0)
            return super().solve(state, steps_left, max_time)

    # tails (refined first) finds its way blocked; the replan takes a second, during which the
    # heads branch is refined and published.
    blocked = lambda a, n: ("(blocked rt)",) if a.args[-1:] == ("rt",) else None
    scheduler, problem = submit(TOSS, FakeDispatcher(fail=blocked, workers_count=2),
                                model=SlowReplans(TOSS))
    solve = problem.state
    during_replan = []
    for snap in scheduler.follow(problem.id):
        if solve.stats.replans and solve.planner.pending:
            during_replan.append(snap.coverage)
            # Until the new plan comes, the node keeps the value it had before the facts.
            assert snap.goal_probability == pytest.approx(1.0)
    assert max(during_replan) == pytest.approx(0.8)
    assert solve.status == "solved"
    assert solve.totals().goal_probability == pytest.approx(0.8)  # tails is a dead end now


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 10_000), workers=st.integers(2, 6),
       fails=st.integers(1, 3), order=st.sampled_from(["pc", "random"]))
def test_merged_nodes_are_never_refined_by_two_jobs(seed, workers, fails, order):
    # Both toss branches meet at m; m's move fails a few times without facts, so jobs keep
    # arriving at the shared node while another job may hold it.
    flaky = lambda a, n: () if a.args[:2] == ("m", "x") and n <= fails else None
    dispatcher = FakeDispatcher(fail=flaky, workers_count=workers, seed=seed)
    scheduler, problem = submit(GATHER, dispatcher, seed=seed, order=order)
    _run_checked(scheduler, problem)
    solve = problem.state
    assert solve.status == "solved"
    assert solve.dag.merges >= 1
    assert solve.totals().coverage == pytest.approx(1.0)


def _replace(result, **changes):
    from dataclasses import replace

    return replace(result, **changes)


def _drop_an_outcome(result):
    conc = result.concretizations[0]
    return _replace(result, concretizations=(
        _replace(conc, outcomes=conc.outcomes[:1]),) + result.concretizations[1:])


def _another_action(result):
    from common.refinement import ActionRef

    conc = result.concretizations[0]
    return _replace(result, concretizations=(
        _replace(conc, action=ActionRef("crawl", conc.action.args)),) + result.concretizations[1:])


@pytest.mark.parametrize("corrupt", [
    lambda r: _replace(r, attempt=r.attempt + 1),
    _drop_an_outcome,
    _another_action,
    lambda r: _replace(r, concretizations=r.concretizations[:-1]),
    lambda r: _replace(r, status="failed", concretizations=()),
    lambda r: _replace(r, status="failed", concretizations=r.concretizations[:1],
                       failure=RefinementFailure(0, (), "the depth of no prefix")),
    lambda r: _replace(r, concretizations=r.concretizations + r.concretizations[-1:]),
], ids=["another-attempt", "missing-outcome", "another-action", "refined-but-short",
        "failed-without-reason", "failure-depth-off", "too-many"])
def test_an_unusable_worker_answer_costs_one_try_not_the_solve(corrupt, request, caplog):
    dispatcher = FakeDispatcher(corrupt=corrupt)
    with caplog.at_level(logging.WARNING, logger="coordinator.solve_state"):
        solve, snaps = run(TOSS, dispatcher)
    assert dispatcher.corrupt is None  # the bad answer was sent
    assert solve.status == "solved" and snaps[-1].coverage == pytest.approx(1.0)
    assert not solve.leases
    unusable = [r for r in caplog.records if "unusable answer" in r.getMessage()]
    case = request.node.callspec.id
    if case == "another-attempt":
        assert solve.stats.stale_results == 1 and not unusable
    elif case == "failed-without-reason":  # a well-formed failure that teaches nothing
        assert not unusable and solve.stats.jobs_failed == 1
    else:
        # Refused whole: nothing of it merged, one failed try counted.
        assert len(unusable) == 1 and solve.stats.stale_results == 0
        assert solve.stats.jobs_failed == 1
    # toss, then crawl from h and move from t: each refined once, by answers that were usable.
    assert solve.stats.refined_actions == solve.dag.refined_edges() == 3


@pytest.mark.parametrize("refined", [0, 1])
def test_an_answer_that_ran_out_of_time_blames_its_start_node_unless_it_made_progress(refined):
    """The first job (SPLIT's likely branch, five steps) comes back ``timeout`` with no failure
    depth and ``refined`` steps done: with none, the node it started from (the root) counts a
    failed try; with one, that step is merged and no node's count rises (the next job goes on
    from where it stopped)."""
    def ran_out(result):
        if len(result.concretizations) < 5:
            return None
        return _replace(result, status="timeout",
                        concretizations=result.concretizations[:refined],
                        failure=RefinementFailure(None, (), "the time ran out"))

    dispatcher = FakeDispatcher(corrupt=ran_out)
    solve, snaps = run(tree_instance(SPLIT), dispatcher)
    assert dispatcher.corrupt is None  # the timeout was sent
    assert solve.status == "solved" and snaps[-1].coverage == pytest.approx(1.0)
    assert solve.stats.jobs_failed == 1
    blamed = [n.id for n in solve.dag.nodes if n.failures]
    assert blamed == ([solve.dag.root.id] if refined == 0 else [])


def test_a_solve_whose_every_route_fails_ends_infeasible():
    """ROUTES: r1 fails with (blocked r1), then r2 with (blocked r2); with both learned no plan
    is left from s, so the solve ends ``infeasible`` with nothing covered (not ``solved`` at
    a goal probability of 0)."""
    dispatcher = FakeDispatcher(fail=lambda action, n: (f"(blocked {action.args[-1]})",))
    solve, snaps = run(ROUTES, dispatcher, time_limit=20.0)
    assert solve.status == "infeasible" and snaps[-1].coverage == 0.0
    assert solve.stats.jobs_failed >= 2
    assert solve.dag.root.kind == "dead_end"  # the last replan's plan reaches nothing


@dataclass
class Crashing(FakeDispatcher):
    """Every answer to a job that moves along ``along`` (every job when ``None``) comes back as
    a crashed executor's."""

    along: str | None = "rh"

    def events(self, timeout):
        crashed = RefinementFailure(None, (), "worker error: killed by SIGSEGV")
        return [JobDone(e.worker_id, _replace(e.result, status="crashed", concretizations=(),
                                              failure=crashed))
                if isinstance(e, JobDone) and self._crashes(e.result) else e
                for e in super().events(timeout)]

    def _crashes(self, result) -> bool:
        return self.along is None or self.along in {
            a for s in result.concretizations for a in s.action.args}


def test_a_node_whose_job_crashes_workers_three_times_is_given_up_and_the_rest_solves():
    """TOSS: the h branch (0.8) moves along rh, and each try crashes its worker's executor.
    After the third crash node h is ``failed`` with the reason kept; the t branch (0.2) is
    refined, and the solve ends there."""
    solve, snaps = run(TOSS, Crashing(workers_count=2), time_limit=20.0)
    (h,) = [n for n in solve.dag.nodes if n.crashed_on]
    assert len(h.crashed_on) == 3 and h.kind == "failed"
    assert "crashed workers 3 times" in h.reason and "SIGSEGV" in h.reason
    assert solve.status == "partial" and snaps[-1].coverage == pytest.approx(0.2)
    assert solve.stats.crashes == 3


def test_jobs_hands_out_at_most_the_capacity_asked_for():
    """COINS has many frontier nodes at once: one job when one is asked for, however many
    could go out."""
    dispatcher = FakeDispatcher(workers_count=1, hold=True)
    scheduler, problem = submit(COINS, dispatcher)
    for _ in range(2000):
        scheduler.advance()
        if problem.state.refining:
            break
        scheduler.wait(0.005)
    dispatcher.hold = False
    for _ in range(2000):  # until the first answers are in: their outcomes are frontier nodes
        if problem.state.demand(8) >= 2:
            break
        scheduler.wait(0.005)
        scheduler.advance()
    assert problem.state.demand(8) >= 2
    before = problem.state.demand(100)
    jobs = problem.state.jobs(1)
    assert len(jobs) == 1 and problem.state.demand(100) == before - 1
    problem.state.release(jobs[0])  # never sent: its node can be handed out again
    assert problem.state.demand(100) == before and jobs[0].job_id not in problem.state.leases


def test_a_root_solve_of_thousands_of_states_gets_the_solves_time_limit():
    """A chain of 13 coin flips has 2**13 leaves: the root solve expands more states than the
    solver's clock check interval, so it runs on the budget the time limit leaves it (20 s,
    far more than it needs). A target of 1e-4 ends the solve after its first job: 12 flips
    followed, and the last flip refined with both its outcomes at the goal, 2 * 2**-13."""
    from bench.scale import chain_instance

    solve, snaps = run(chain_instance(13), FakeDispatcher(), time_limit=20.0,
                       target_coverage=1e-4)
    assert solve.status == "partial" and snaps[-1].coverage == pytest.approx(2.0 ** -12)


def test_an_ended_solve_leaves_no_planner_thread_behind():
    """Each solve plans in a thread of its own; once the solve has ended, the thread is gone (a
    service runs thousands of solves)."""
    import threading
    import time

    def planners() -> set[threading.Thread]:
        return {t for t in threading.enumerate() if t.name == "stamp-planner"}

    before = planners()
    for tree in (SPLIT, Tree(1, ((1, "dead"),))):
        run(tree_instance(tree), FakeDispatcher(), time_limit=20.0)
    deadline = time.monotonic() + 5.0
    while planners() - before and time.monotonic() < deadline:
        time.sleep(0.01)
    assert not planners() - before


def test_a_focus_keeps_the_jobs_below_its_nodes():
    """COINS after its first answer: every frontier node is below the root, so a focus on the
    root leaves the demand as it is; a focus on one frontier node leaves that node alone."""
    import math

    dispatcher = FakeDispatcher(workers_count=1, hold=lambda job: bool(job.steps))
    scheduler, problem = submit(COINS, dispatcher)
    state = problem.state
    for _ in range(2000):
        scheduler.advance()
        if state.refining and state.leases:
            break
        scheduler.wait(0.005)
    dispatcher.hold = False
    for _ in range(2000):  # the first answer merged: its outcomes are frontier nodes
        scheduler.wait(0.005)
        scheduler.advance()
        if state.demand(100) >= 2:
            break
    dispatcher.hold = True
    everything = state.demand(100)
    assert everything >= 2
    state.focus, state.focus_expires = frozenset({state.dag.root.id}), math.inf
    assert state.demand(100) == everything
    one = min(n.id for n in state.dag.frontier() if n.lease is None)
    state.focus = frozenset({one})
    assert state.demand(100) == 1


def test_a_crash_counts_one_failed_try_and_a_given_up_node_is_in_the_summary():
    """TOSS with every try of h's move crashing: each crash is one failed try of h (three in
    all), and the summary lists h among the failed nodes with the reason it was given up."""
    solve, _ = run(TOSS, Crashing(workers_count=2), time_limit=20.0)
    (h,) = [n for n in solve.dag.nodes if n.crashed_on]
    assert h.failures == 3
    assert solve.summary()["failed_nodes"] == [{"node": h.id, "reason": h.reason}]


def test_a_solve_whose_every_refinement_is_given_up_ends_partial_not_infeasible():
    """ROUTES with every job crashing its worker: the first plan's node is given up after three
    crashes and nothing is left to refine. The goal stays reachable in the abstract model
    (nothing was learned against it), so the solve is partial with nothing covered, not
    infeasible."""
    solve, snaps = run(ROUTES, Crashing(workers_count=2, along=None), time_limit=20.0,
                       explore=0.0)
    assert snaps[-1].coverage == 0.0 and solve.totals().goal_probability == pytest.approx(1.0)
    assert solve.status == "partial"


class Timed(FakeDispatcher):
    """Every answer says its job took 0.25 s of a worker's time."""

    def events(self, timeout):
        return [JobDone(e.worker_id, _replace(e.result, time_s=0.25))
                if isinstance(e, JobDone) else e for e in super().events(timeout)]


def test_the_summary_adds_up_the_worker_time_of_every_answer():
    solve, _ = run(GATHER, Timed(workers_count=2))
    summary = solve.summary()
    assert summary["jobs"]["done"] >= 2
    assert summary["worker_time_s"] == pytest.approx(0.25 * summary["jobs"]["done"])


def test_a_node_sent_to_explore_gets_no_job_until_its_replan_lands():
    """An exploration step turns the node into a replanning one: no job may be leased from
    it in the same turn (its plan is about to change)."""
    stuck = lambda a, n: () if a.args[-1:] == ("r1",) else None
    sent_from = []
    dispatcher = FakeDispatcher(fail=stuck)
    scheduler, problem = submit(ROUTES, dispatcher, explore=0.5, seed=3)
    dispatcher.on_submit = lambda job: job.steps and sent_from.append(
        problem.state.leases[job.job_id].node.kind)
    list(scheduler.follow(problem.id))
    assert problem.state.stats.explorations >= 1
    assert sent_from and "replanning" not in sent_from
