"""The scheduler's choices among several frontier nodes, on a toy whose every order is derived
by hand: p/c with both p and c mattering, the failure penalty, lazy against eager replanning, a
replan that finds no plan, an exploration step that leads nowhere, and facts the abstraction
refuses.

The toy (FAN): ``spin`` from ``s`` lands on ``r`` (0.4), ``a`` (0.3), ``b`` (0.2) or ``c`` (0.1);
from each a road leads to the goal ``g`` through an action whose generator domain size, the
refinement cost ``c`` of the p/c order, is its number: ``go1`` from ``r``, ``go7`` from ``a``,
``go3`` from ``b``, ``go2`` from ``c``. With one worker the jobs go one at a time.

The root job follows ``r`` (p/c of the whole path 0.4 / (1 + 1) = 0.2 beats 0.3 / 8, 0.2 / 4 and
0.1 / 3). Then three frontier nodes are left, with priority ``reach / c``:

    a: 0.3 / 7 = 0.0429     b: 0.2 / 3 = 0.0667     c: 0.1 / 2 = 0.05

so p/c refines b, c, a; by p alone it would be a, b, c and by 1/c alone c, b, a.
"""

from __future__ import annotations

import logging

import pytest

from common.refinement import ActionRef, Effect, GroundOutcome
from tests.coordinator.toy import FakeDispatcher, instance, run, submit

FAN_DOMAIN = """
(define (domain toy)
  (:requirements :typing :negative-preconditions :probabilistic-effects)
  (:types loc traj)
  (:constants s r a b c g - loc)
  (:predicates (at ?l - loc) (spun) (blocked ?t - traj)
               (road1 ?x - loc ?y - loc ?t - traj) (road2 ?x - loc ?y - loc ?t - traj)
               (road3 ?x - loc ?y - loc ?t - traj) (road7 ?x - loc ?y - loc ?t - traj))
  (:action spin
    :parameters ()
    :precondition (and (at s) (not (spun)))
    :effect (and (spun) (not (at s))
                 (probabilistic 0.4 (at r) 0.3 (at a) 0.2 (at b) 0.1 (at c))))
  (:action go1
    :parameters (?x - loc ?y - loc ?t - traj)
    :precondition (and (at ?x) (road1 ?x ?y ?t) (not (blocked ?t)))
    :effect (and (not (at ?x)) (at ?y)))
  (:action go2
    :parameters (?x - loc ?y - loc ?t - traj)
    :precondition (and (at ?x) (road2 ?x ?y ?t) (not (blocked ?t)))
    :effect (and (not (at ?x)) (at ?y)))
  (:action go3
    :parameters (?x - loc ?y - loc ?t - traj)
    :precondition (and (at ?x) (road3 ?x ?y ?t) (not (blocked ?t)))
    :effect (and (not (at ?x)) (at ?y)))
  (:action go7
    :parameters (?x - loc ?y - loc ?t - traj)
    :precondition (and (at ?x) (road7 ?x ?y ?t) (not (blocked ?t)))
    :effect (and (not (at ?x)) (at ?y))))
"""

SIZES = {"spin": 1, "go1": 1, "go2": 2, "go3": 3, "go7": 7}
SPIN = {"r": 0.4, "a": 0.3, "b": 0.2, "c": 0.1}
ROADS = ["(road1 r g t1)", "(road7 a g t2)", "(road3 b g t3)", "(road2 c g t4)"]


def fan_outcomes(action: ActionRef) -> tuple[GroundOutcome, ...]:
    """The refiners' named outcomes, as FAN_DOMAIN has them."""
    if action.schema == "spin":
        return tuple(GroundOutcome(f"to-{loc}", p, Effect(add=("(spun)", f"(at {loc})"),
                                                          delete=("(at s)",)))
                     for loc, p in SPIN.items())
    x, y, _ = action.args
    return (GroundOutcome("ok", 1.0, Effect(add=(f"(at {y})",), delete=(f"(at {x})",))),)


def fan(*extra_roads: str, objects: str = "t1 t2 t3 t4 - traj"):
    return instance("fan", objects, ["(at s)", *ROADS, *extra_roads], "(at g)", ["(at s)"],
                    domain=FAN_DOMAIN, named_outcomes=fan_outcomes, sizes=SIZES)


def origins(dispatcher: FakeDispatcher) -> list[str]:
    """Where each job sent started from, in order (the location its first step leaves)."""
    out = []
    for job in dispatcher.submitted:
        first = job.steps[0].action
        out.append("s" if first.schema == "spin" else first.args[0])
    return out


def test_pc_order_weighs_reach_and_cost_together():
    dispatcher = FakeDispatcher()
    solve, snaps = run(fan(), dispatcher, time_limit=20.0)
    assert solve.status == "solved" and snaps[-1].coverage == pytest.approx(1.0)
    # Neither the likeliest node (a) nor the cheapest (c) goes first: b's 0.2 / 3 is largest.
    assert origins(dispatcher) == ["s", "b", "c", "a"]
    assert [s.outcome for s in dispatcher.submitted[0].steps] == ["to-r", "ok"]
    covered = [round(s.coverage, 9) for s in snaps if s.jobs_done >= 1]
    assert sorted(set(covered)) == [0.4, 0.6, 0.7, 1.0]


def test_a_failed_try_halves_a_nodes_priority():
    # b fails once, teaching nothing: 0.2 / 3 / (1 + 1) = 0.0333 falls behind c (0.05) and
    # a (0.0429), so b is tried again last.
    fail_once = lambda action, n: () if action.schema == "go3" and n == 1 else None
    dispatcher = FakeDispatcher(fail=fail_once)
    solve, snaps = run(fan(), dispatcher, explore=0.0, time_limit=20.0)
    assert solve.status == "solved" and snaps[-1].coverage == pytest.approx(1.0)
    assert origins(dispatcher) == ["s", "b", "c", "a", "b"]
    assert solve.stats.jobs_failed == 1 and solve.stats.replans == 0


@pytest.mark.parametrize("abstraction", ["eager", "lazy"])
def test_lazy_holds_a_replan_until_no_job_can_be_handed_out(abstraction):
    # b's road t3 turns out blocked; a detour b -go1-> c -go2-> g is then the plan from b.
    blocked = lambda action, n: ("(blocked t3)",) if action.args[-1:] == ("t3",) else None
    dispatcher = FakeDispatcher(fail=blocked)
    problem = fan("(road1 b c t5)", objects="t1 t2 t3 t4 t5 - traj")
    replans_seen: list[int] = []
    solve_box: list = []

    def on_submit(job):
        if job.steps:  # not a warm-up
            replans_seen.append(solve_box[0].stats.replans)

    dispatcher.on_submit = on_submit
    scheduler, submitted = submit(problem, dispatcher, abstraction=abstraction, explore=0.0,
                                  time_limit=20.0)
    solve_box.append(submitted.state)
    snaps = list(scheduler.follow(submitted.id))
    solve = submitted.state
    assert solve.status == "solved" and snaps[-1].coverage == pytest.approx(1.0)
    assert solve.stats.replans == 1 and solve.stats.facts_learned == ["(blocked t3)"]
    jobs = origins(dispatcher)
    assert jobs[:2] == ["s", "b"]
    # A worker whose answer just came gets its next job before that answer is merged: c's job
    # goes out before b's failure is known, under either abstraction.
    assert jobs[2] == "c" and replans_seen[:3] == [0, 0, 0]
    if abstraction == "eager":
        # The replan is asked for as b's failure is merged: every later job sees it.
        assert replans_seen[3:] == [1] * (len(jobs) - 3)
    else:
        # a is refined first, with no replan asked for; the replan waits until nothing can be
        # handed out, then the detour from b goes out last.
        assert jobs[3] == "a" and replans_seen[3] == 0
        assert replans_seen[4:] == [1] * (len(jobs) - 4)
        assert jobs[4:] == ["b"]


def test_a_replan_that_finds_no_plan_leaves_a_dead_end_and_the_rest_solved():
    blocked = lambda action, n: ("(blocked t3)",) if action.args[-1:] == ("t3",) else None
    solve, snaps = run(fan(), FakeDispatcher(fail=blocked), explore=0.0, time_limit=20.0)
    # Without b's road the goal is reached with 0.4 + 0.3 + 0.1, and all of it is covered.
    assert solve.stats.replans == 1
    assert solve.status == "solved"
    assert snaps[-1].goal_probability == pytest.approx(0.8)
    assert snaps[-1].coverage == pytest.approx(0.8)
    kinds = {n.kind for n in solve.dag.nodes if "(at b)" in str(n.concrete.flag("atoms", ""))}
    assert kinds == {"dead_end"}


def test_an_exploration_step_that_leads_nowhere_keeps_the_nodes_plan():
    # From b, go1 leads into the pit d, from which nothing reaches g. go3 teaches nothing when
    # it fails, so b is explored: the only other action is the pit, and b keeps go3.
    state: dict[str, int] = {}

    def stuck_until_explored(action, n):
        if action.schema == "go3" and state.get("explorations", 0) == 0 and n < 50:
            return ()
        return None

    dispatcher = FakeDispatcher(fail=stuck_until_explored)
    problem = instance("fan", "d - loc t1 t2 t3 t4 t5 - traj",
                       ["(at s)", *ROADS, "(road1 b d t5)"], "(at g)", ["(at s)"],
                       domain=FAN_DOMAIN, named_outcomes=fan_outcomes, sizes=SIZES)
    dispatcher.on_submit = lambda job: state.update(
        explorations=solve_box[0].stats.explorations if solve_box else 0)
    solve_box: list = []
    scheduler, submitted = submit(problem, dispatcher, explore=0.5, seed=1, time_limit=20.0)
    solve_box.append(submitted.state)
    snaps = list(scheduler.follow(submitted.id))
    solve = submitted.state
    assert solve.stats.explorations >= 1, solve.summary()
    assert solve.status == "solved" and snaps[-1].coverage == pytest.approx(1.0)
    b_actions = {n.edge.concretization.action.name for n in solve.dag.nodes
                 if n.edge is not None and "(at b)" in str(n.concrete.flag("atoms", ""))}
    assert b_actions == {"(go3 b g t3)"}
    assert not any("(go1 b d t5)" in job.steps[0].action.name for job in dispatcher.submitted)


@pytest.mark.parametrize("fact", ["(nonsense t3)", "(road3 b g t3)"],
                         ids=["unknown-predicate", "static-atom"])
def test_facts_the_abstraction_refuses_count_a_failed_try_and_nothing_else(fact, caplog):
    refused_once = lambda action, n: (fact,) if action.schema == "go3" and n == 1 else None
    dispatcher = FakeDispatcher(fail=refused_once)
    with caplog.at_level(logging.WARNING, logger="coordinator.solve_state"):
        solve, snaps = run(fan(), dispatcher, explore=0.0, time_limit=20.0)
    assert solve.status == "solved" and snaps[-1].coverage == pytest.approx(1.0)
    assert solve.stats.replans == 0 and solve.stats.facts_learned == []
    assert len(solve.prg) == 1
    assert dispatcher.tries["(go3 b g t3)"] == 2
    # The failed try lowered b's priority, as a failure without facts does.
    assert origins(dispatcher) == ["s", "b", "c", "a", "b"]
    assert any("cannot hold" in r.getMessage() and fact in r.getMessage()
               for r in caplog.records)


def _until_planned(solve, timeout=20.0):
    import time

    deadline = time.monotonic() + timeout
    while solve.dag is None and time.monotonic() < deadline:
        solve.step()
        time.sleep(0.005)
    assert solve.dag is not None


def _answer(solve, jobs):
    from coordinator.events import JobDone
    from tests.coordinator.toy import fake_refine

    solve.step([JobDone("w0", fake_refine(job, lambda action, n: None, {})) for job in jobs])


def test_a_focus_gives_jobs_only_below_it_and_holds_the_rest_back_without_ending():
    """After the root job (s -> r -> g), the frontier is a, b and c. With the focus on c (a
    robot there), the only job is c's, though p/c would pick b first; once c is refined there
    is no job to give, and the solve does not end (a and b are only held back); without the
    focus a and b get theirs, in p/c order (b, then a), and the solve ends solved."""
    from coordinator.solve_state import SolveState
    from coordinator.solve_types import SolveOptions
    from tests.coordinator.toy import atoms_of

    solve = SolveState(fan(), SolveOptions(time_limit=20.0, explore=0.0))
    solve.start()
    _until_planned(solve)
    root_jobs = solve.jobs(1)
    assert [j.steps[0].action.schema for j in root_jobs] == ["spin"]
    _answer(solve, root_jobs)
    at = {next(a for a in atoms_of(n.concrete) if a.startswith("(at ")): n.id
          for n in solve.dag.nodes if n.kind == "frontier"}
    assert set(at) == {"(at a)", "(at b)", "(at c)"}
    solve.focus = frozenset({at["(at c)"]})
    focused = solve.jobs(4)
    assert [j.steps[0].action.args[0] for j in focused] == ["c"]
    _answer(solve, focused)
    assert solve.jobs(4) == [] and solve.demand() == 0
    solve.step()
    assert solve.status == "running"
    solve.focus = None
    rest = solve.jobs(4)
    assert [j.steps[0].action.args[0] for j in rest] == ["b", "a"]
    _answer(solve, rest)
    solve.step()
    assert solve.status == "solved"


def test_a_focus_lapses_when_it_expires():
    """The same frontier with the focus on c, but expired (a robot that went away): every
    frontier node is a candidate again, b first by p/c."""
    import time

    from coordinator.solve_state import SolveState
    from coordinator.solve_types import SolveOptions
    from tests.coordinator.toy import atoms_of

    solve = SolveState(fan(), SolveOptions(time_limit=20.0, explore=0.0))
    solve.start()
    _until_planned(solve)
    _answer(solve, solve.jobs(1))
    c = next(n.id for n in solve.dag.nodes
             if n.kind == "frontier" and "(at c)" in atoms_of(n.concrete))
    solve.focus, solve.focus_expires = frozenset({c}), time.monotonic() - 1.0
    assert [j.steps[0].action.args[0] for j in solve.jobs(4)] == ["b", "c", "a"]
