"""The find-the-can domain: registry entry, abstract model, outcome matching, real refinement.

The geometric tests use real PyBullet worlds and OMPL motions (no mocks): every RTL path of the
policy is refined by ``refine_path`` jobs, written as a policy file and replayed by
``workers.validate``. Finding the can moves it from its hidden placeholder onto a drawer without
the robot touching it; the validator accepts that for *revealed* objects (flag
``hidden:<name>``, see ``domains.find_the_can.scene`` and ``workers.validate``), when the
revealed object penetrates nothing.
"""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import msgpack
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.outcome_match import match_outcomes
from common.policy_file import (
    PolicyEdge,
    PolicyFile,
    PolicyNode,
    PolicyOutcome,
    policy_from_path,
    read_policy,
    write_policy,
)
from common.problem import DomainError
from common.refinement import ActionRef, Budget, PathStep, RefinementJob
from coordinator.ssp.lao import LAOStar
from domains.find_the_can import DOMAIN, scene
from domains.registry import get_domain
from tests.domains.support import action_ref as _ref
from tests.domains.support import task_of as _task

BUDGET = Budget(samples_per_action=10, max_time=10.0, motion_time=0.5)
"""A job budget well above what a find-the-can job needs (~0.1-0.3 s, one or two candidates an
action)."""
SOLVE_TIME = 60.0
"""The budget of every abstract solve here (each takes milliseconds): a runaway search becomes a
``SolverTimeout``, not a hang."""


def _policy_paths(instance) -> list[tuple[float, tuple[PathStep, ...]]]:
    """The RTL paths of the optimal policy from the start: (probability, steps)."""
    task = _task(instance)
    result = LAOStar(task).solve(task.init, max_time=SOLVE_TIME)
    paths = []

    def walk(state: int, probability: float, steps: tuple[PathStep, ...]) -> None:
        action = result.action_for(state)
        if action is None:
            assert task.is_goal(state)
            paths.append((probability, steps))
            return
        ref = _ref(task, action)
        for m in match_outcomes(task, state, action, instance.outcomes(ref)):
            step = PathStep(ref, m.name, instance.outcomes(ref))
            walk(m.successor, probability * m.probability, steps + (step,))

    walk(task.init, 1.0, ())
    return paths


# -- registry, parameters, named problems ---------------------------------------------------------


def test_domain_is_found_through_the_registry():
    domain = get_domain("find_the_can")
    assert domain is DOMAIN
    assert [p.name for p in domain.problems] == ["find-the-can", "find-the-can-lower-likely"]
    assert {p.name: p.default for p in domain.parameters} == {"p_upper": 0.6, "jitter": 0.02}
    assert domain.to_plain()["problems"][1]["params"] == {"p_upper": 0.3}


def test_importing_the_abstract_side_loads_neither_pybullet_nor_ompl():
    code = ("import sys, domains.find_the_can as d; d.DOMAIN.build(); "
            "print('\\n'.join(sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert not {m for m in out.stdout.split() if m.split(".")[0] in ("pybullet", "ompl")}


def test_instances_are_plain_data_with_stable_keys():
    instance = DOMAIN.build(seed=3)
    assert instance.name == "find-the-can" and instance.domain == "find_the_can"
    assert instance.refiners == "find_the_can" and instance.horizon is None
    assert instance.open_predicates == ()
    assert dict(instance.domain_sizes) == {"open": 4, "close": 4, "pick": 12}
    assert instance.goal.atoms == ("(holding can)",)
    assert [c.type for c in instance.goal.conditions] == ["held"]
    packed = msgpack.unpackb(msgpack.packb(dict(instance.refiner_params)), raw=False)
    assert set(packed) == {"layout"}  # the prior reaches workers in each step's outcomes
    assert [o.probability for o in instance.outcomes(ActionRef("open", ("upper", "can", "prior")))
            ] == [0.6, 0.4]
    assert instance.key == DOMAIN.build(seed=3).key
    assert instance.key != DOMAIN.build(seed=4).key
    assert DOMAIN.build("find-the-can-lower-likely").key != DOMAIN.build().key
    custom = DOMAIN.build(overrides={"p_upper": "0.45"})
    assert custom.key != instance.key and "/custom/" in custom.key
    assert instance.start.flag("hidden:can") is True
    assert instance.start.object_pose("can") == scene.HIDDEN_POSE


@pytest.mark.parametrize("overrides", [{"p_upper": "1.0"}, {"p_upper": "0"}, {"jitter": "0.2"},
                                       {"p_upper": "likely"}])
def test_bad_parameters_are_refused(overrides):
    with pytest.raises(DomainError):
        DOMAIN.build(overrides=overrides)


def test_the_seed_moves_the_cabinet_within_the_jitter():
    fronts = set()
    for seed in range(10):
        layout = scene.jittered_layout(seed, 0.02)
        assert abs(layout.front_x - scene.Layout().front_x) <= 0.02
        assert abs(layout.center_y) <= 0.02
        fronts.add(round(layout.front_x, 6))
    assert len(fronts) == 10
    assert scene.jittered_layout(5, 0.0) == scene.Layout()


def test_drawers_ride_in_their_slots_and_the_found_can_stands_in_front_of_the_cabinet():
    layout = scene.Layout()
    half = layout.drawer_half_extents()
    bodies = {b.name: b for b in scene.find_the_can_scene(layout).bodies}
    for drawer in scene.DRAWERS:
        x, _, z = layout.closed_drawer_pose(drawer).position
        shelf = layout.shelf_top(drawer)
        assert math.isclose(z - half[2] - shelf, layout.drawer_gap)
        assert math.isclose(x - half[0], layout.front_x - layout.lip)
        assert half[1] + layout.side_gap == pytest.approx(layout.inner_half_width)
        assert z + half[2] < shelf + layout.slot_height  # under the shelf or panel above
        assert bodies[scene.drawer_body(drawer)].movable
        can = scene.revealed_can_pose(layout, layout.open_drawer_pose(drawer))
        assert can.position[0] + layout.can_radius < layout.front_x - 0.05
        assert can.position[2] - layout.can_height / 2 == pytest.approx(
            z + half[2] + layout.can_clearance)
    assert bodies["can"].pose == scene.HIDDEN_POSE and bodies["can"].movable


# -- the abstract model ---------------------------------------------------------------------------


def test_the_ppddl_parses_and_grounds_every_action():
    task = _task(DOMAIN.build())
    names = {a.name for a in task.actions}
    assert names == {
        "(open upper can prior)", "(open lower can prior)", "(open upper can known)",
        "(open lower can known)", "(close upper)", "(close lower)", "(pick can upper)",
        "(pick can lower)",
    }


@pytest.mark.parametrize("problem, cost, first", [
    ("find-the-can", 2 * 0.6 + 4 * 0.4, "(open upper can prior)"),
    ("find-the-can-lower-likely", 2 * 0.7 + 4 * 0.3, "(open lower can prior)"),
])
def test_the_optimal_policy_opens_the_likelier_drawer_first(problem, cost, first):
    task = _task(DOMAIN.build(problem))
    result = LAOStar(task).solve(task.init, max_time=SOLVE_TIME)
    assert result.goal_probability == pytest.approx(1.0)
    assert result.expected_cost == pytest.approx(cost)
    assert task.actions[result.action_for(task.init)].name == first


@pytest.mark.parametrize("problem", ["find-the-can", "find-the-can-lower-likely"])
def test_named_outcomes_match_the_ppddl_in_every_reachable_state(problem):
    instance = DOMAIN.build(problem)
    task = _task(instance)
    seen, stack, checked = {task.init}, [task.init], 0
    while stack:
        state = stack.pop()
        for action in task.applicable(state):
            for m in match_outcomes(task, state, action, instance.outcomes(_ref(task, action))):
                checked += 1
                if m.successor not in seen:
                    seen.add(m.successor)
                    stack.append(m.successor)
    assert checked >= 10 and len(seen) >= 8


def test_the_policy_has_a_found_path_and_an_empty_path():
    paths = _policy_paths(DOMAIN.build())
    assert [(p, [(s.action.name, s.outcome) for s in steps]) for p, steps in paths] == [
        (pytest.approx(0.6), [("(open upper can prior)", "found"), ("(pick can upper)", "ok")]),
        (pytest.approx(0.4), [("(open upper can prior)", "empty"), ("(close upper)", "ok"),
                              ("(open lower can known)", "found"), ("(pick can lower)", "ok")]),
    ]


@settings(max_examples=25, deadline=None)
@given(st.floats(min_value=0.01, max_value=0.99))
def test_any_prior_gives_goal_probability_one_at_the_cheaper_order(p):
    instance = DOMAIN.build(overrides={"p_upper": repr(p)})
    task = _task(instance)
    result = LAOStar(task).solve(task.init, max_time=SOLVE_TIME)
    assert result.goal_probability == pytest.approx(1.0)
    assert result.expected_cost == pytest.approx(min(2 * p + 4 * (1 - p), 2 * (1 - p) + 4 * p))
    paths = _policy_paths(instance)
    assert math.fsum(prob for prob, _ in paths) == pytest.approx(1.0)


# -- refinement and validation, for real ----------------------------------------------------------


def _check_replays(reports) -> None:
    """Each ``(report, covered)``: the report is valid with ``covered`` probability."""
    for report, covered in reports:
        assert report.valid, report.errors
        assert report.covered_probability == pytest.approx(covered)


@pytest.fixture(scope="module")
def cache():
    from workers.world_cache import WorldCache

    with WorldCache(capacity=2) as c:
        yield c


def _job(instance, steps, seed=0, start=None, name="job") -> RefinementJob:
    return RefinementJob(f"{name}-{seed}", instance.key, instance.refiners, instance.scene,
                         start or instance.start, tuple(steps), seed=seed, budget=BUDGET,
                         params=instance.refiner_params)


@pytest.mark.slow
@pytest.mark.parametrize("problem", ["find-the-can", "find-the-can-lower-likely"])
def test_each_policy_path_refines_and_its_policy_file_validates(problem, cache, tmp_path):
    from workers.refine_path import refine_path
    from workers.validate import validate_policy

    instance = DOMAIN.build(problem)
    task = _task(instance)
    root_atoms = task.atoms_of(task.init)
    reports = []
    for k, (probability, steps) in enumerate(_policy_paths(instance)):
        job = _job(instance, steps, name=f"path{k}")
        result = refine_path(job, cache)
        assert result.refined, result.failure
        # Few candidates an action (measured: 1 to 1.5), far from the budget's 10.
        assert sum(result.samples_per_depth) <= 2 * len(steps), result.samples_per_depth
        path = tmp_path / f"path{k}.json"
        write_policy(policy_from_path(job, result, goal=instance.goal, root_atoms=root_atoms),
                     path)
        reports.append((validate_policy(read_policy(path)), probability))
    assert [probability for _, probability in reports] == pytest.approx([0.6, 0.4] if problem ==
                                                                       "find-the-can" else [0.7, 0.3])
    _check_replays(reports)


def _policy_tree(instance, concretizations) -> PolicyFile:
    """The policy file of refined actions keyed by the outcome names leading to them."""
    nodes: dict[int, PolicyNode] = {}
    task = _task(instance)

    def visit(prefix, state, atoms) -> int:
        node_id = len(nodes)
        nodes[node_id] = None  # reserve the id
        conc = concretizations.get(prefix)
        if conc is None:
            leaf = "goal" if set(instance.goal.atoms) <= set(atoms) else "open"
            nodes[node_id] = PolicyNode(node_id, state, tuple(atoms), leaf)
            return node_id
        outcomes = tuple(
            PolicyOutcome(o.name, o.probability, o.effect,
                          visit(prefix + (o.name,), o.state, o.effect.apply(atoms)))
            for o in conc.outcomes
        )
        edge = PolicyEdge(conc.action, True, conc.values, conc.segments, outcomes)
        nodes[node_id] = PolicyNode(node_id, state, tuple(atoms), None, edge)
        return node_id

    visit((), instance.start, tuple(sorted(task.atoms_of(task.init))))
    return PolicyFile(instance.scene, instance.goal, 0, tuple(nodes[i] for i in sorted(nodes)),
                      (("key", instance.key), ("domain", instance.domain)))


@pytest.mark.slow
def test_chained_jobs_refine_the_whole_policy_with_full_coverage(cache, tmp_path):
    """The coordinator's way: refine the found path, then the empty branch from the state the
    first job left there (the refined prefix is shared, never refined again)."""
    from workers.refine_path import refine_path
    from workers.validate import validate_policy

    instance = DOMAIN.build()
    (_, found), (_, empty) = _policy_paths(instance)
    first = refine_path(_job(instance, found, seed=1), cache)
    assert first.refined, first.failure
    open_upper, pick_upper = first.concretizations
    branch = open_upper.outcome("empty").state
    rest = refine_path(_job(instance, empty[1:], seed=2, start=branch), cache)
    assert rest.refined, rest.failure
    close_upper, open_lower, pick_lower = rest.concretizations
    tree = _policy_tree(instance, {
        (): open_upper, ("found",): pick_upper, ("empty",): close_upper,
        ("empty", "ok"): open_lower, ("empty", "ok", "found"): pick_lower,
    })
    path = tmp_path / "policy.json"
    write_policy(tree, path)
    _check_replays([(validate_policy(read_policy(path)), 1.0)])


@pytest.mark.slow
def test_the_replay_refuses_a_can_revealed_sunk_into_its_drawer(cache):
    """The reveal rule is no loophole: a found can must stand where it touches nothing."""
    from workers.refine_path import refine_path
    from workers.validate import validate_policy

    instance = DOMAIN.build()
    (_, found), _ = _policy_paths(instance)
    job = _job(instance, found)
    result = refine_path(job, cache)
    assert result.refined, result.failure
    open_upper, _ = result.concretizations
    outcome = open_upper.outcome("found")
    can = outcome.state.object_pose("can")
    x, y, z = can.position
    inside = replace(can, position=(x, y, z - 0.03))
    moved = replace(outcome, state=replace(
        outcome.state, objects=tuple((n, inside if n == "can" else pose)
                                     for n, pose in outcome.state.objects)))
    bad = replace(open_upper, outcomes=tuple(moved if o.name == "found" else o
                                             for o in open_upper.outcomes))
    policy = _policy_tree(instance, {(): bad})
    report = validate_policy(policy)
    assert not report.valid
    assert any("can is revealed in collision" in e for e in report.errors), report.errors


@pytest.mark.slow
def test_open_and_close_move_the_drawer_and_reveal_the_can_only_when_found(cache):
    from workers.refine_path import refine_path

    instance = DOMAIN.build(overrides={"jitter": "0"})
    layout = scene.Layout()
    (_, _), (_, empty) = _policy_paths(instance)
    result = refine_path(_job(instance, empty[:3]), cache)
    assert result.refined, result.failure
    open_upper, close_upper, open_lower = result.concretizations
    approach, pull, retreat = open_upper.segments
    assert approach.held is None and retreat.held is None
    assert pull.held.name == "upper_drawer"
    found, nothing = open_upper.outcome("found").state, open_upper.outcome("empty").state
    for state in (found, nothing):
        assert state.robot.joints == retreat.path[-1] and state.held is None
        drawer = state.object_pose("upper_drawer").position
        assert math.dist(drawer, layout.open_drawer_pose("upper").position) < 1e-3
    assert found.flag("hidden:can") is False and nothing.flag("hidden:can") is True
    assert nothing.object_pose("can") == scene.HIDDEN_POSE
    can = found.object_pose("can").position
    expected = scene.revealed_can_pose(layout, found.object_pose("upper_drawer")).position
    assert math.dist(can, expected) < 1e-9
    closed = close_upper.outcome("ok").state.object_pose("upper_drawer").position
    assert math.dist(closed, layout.closed_drawer_pose("upper").position) < 1e-3
    assert [o.name for o in open_lower.outcomes] == ["found"]
    lower = open_lower.outcome("found").state
    assert lower.flag("hidden:can") is False
    assert lower.object_pose("can").position[2] < found.object_pose("can").position[2] - 0.1


@pytest.mark.slow
def test_a_hidden_can_cannot_be_picked(cache):
    from workers.refine_path import refine_path

    instance = DOMAIN.build()
    pick = ActionRef("pick", ("can", "upper"))
    result = refine_path(_job(instance, [PathStep(pick, "ok", instance.outcomes(pick))]), cache)
    assert result.status == "failed" and result.failure.depth == 0
    assert "has not been found" in result.failure.reason


@pytest.mark.slow
@pytest.mark.parametrize("problem", ["find-the-can", "find-the-can-lower-likely"])
def test_jobs_succeed_on_the_first_try_across_seeds(problem, cache):
    """OMPL-style statistics: every path of the policy, 8 job seeds on a jittered layout each.
    Nearly every job is refined, and an action rarely needs more than its first candidate: a
    sampler or IK regression shows as candidates drawn. (Its speed is measured by
    ``bench/solve.py``'s find-the-can solve and ``bench/service.py``'s warm section.)"""
    from workers.refine_path import refine_path

    instance = DOMAIN.build(problem, seed=7)
    jobs, actions, candidates, failures = 0, 0, 0, []
    for probability, steps in _policy_paths(instance):
        for seed in range(8):
            result = refine_path(_job(instance, steps, seed=seed), cache)
            jobs += 1
            actions += len(steps)
            candidates += sum(result.samples_per_depth)
            if not result.refined:
                failures.append((seed, result.failure))
    assert len(failures) <= 0.05 * jobs, failures
    assert candidates <= 1.5 * actions, (candidates, actions)  # measured: 55 for 48 actions
