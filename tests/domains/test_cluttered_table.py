"""The cluttered-table domain: registry entry, layouts, abstract model, and real refinement.

The geometric tests use real PyBullet worlds and OMPL motions (no mocks); one walks the
coordinator's loop by hand on cluttered-15 seed 1: refine, add the failure facts, replan, until
the policy's ``ok`` path is refined, then refine the path of the crushed branch as well. The
clear task (``clear-delicate-K``) has its own section at the end, with an end-to-end solve and
validation of clear-delicate-4 with real workers.
"""

from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.outcome_match import match_outcomes
from common.pick_place import BIN_CENTER, BIN_INNER_HALF, CAN_RADIUS
from common.problem import DomainError, parse_overrides, problem_key
from common.refinement import ActionRef, Budget, PathStep, RefinementJob
from coordinator.ssp.lao import LAOStar
from domains.cluttered_table import DOMAIN, layout, layout_and_model, model
from domains.registry import get_domain
from tests.domains.support import acting_states
from tests.domains.support import action_ref as _ref
from tests.domains.support import task_of as _task

BUDGET = Budget(samples_per_action=8, max_time=20.0, motion_time=1.0)
"""The coordinator's default job budget."""
SOLVE_TIME = 60.0
"""The budget of every abstract solve here: they take well under a second, so this only turns a
runaway search into a ``SolverTimeout`` instead of a hang."""


def _policy_states(task, solver, state: int) -> list[int]:
    """Every non-goal state the policy from ``state`` reaches (all outcomes followed)."""
    return acting_states(task, solver.solve(state, max_time=SOLVE_TIME), state)


# -- registry, parameters, named problems ---------------------------------------------------------


def test_domain_is_found_through_the_registry():
    domain = get_domain("cluttered_table")
    assert domain.name == "cluttered_table"
    names = [p.name for p in domain.problems]
    assert names[0] == "cluttered-15"
    assert {"cluttered-15", "cluttered-20", "cluttered-25", "cluttered-15-p0.9"} <= set(names)
    assert {f"clear-delicate-{k}" for k in (4, 5, 6, 7, 8)} <= set(names)
    assert {f"clear-delicate-{k}-p0.5" for k in (4, 5, 6)} <= set(names)
    assert not {"clear-delicate-7-p0.5", "clear-delicate-8-p0.5"} & set(names)
    assert [p.name for p in domain.parameters] == ["n_cans", "crush_probability",
                                                  "delicate_fraction", "task", "n_clear"]


@pytest.mark.parametrize("problem, n, p", [("cluttered-15", 15, 0.5), ("cluttered-20", 20, 0.5),
                                           ("cluttered-25-p0.1", 25, 0.1)])
def test_named_problems_resolve_to_their_parameters(problem, n, p):
    name, params = DOMAIN.resolve_params(problem)
    assert name == problem and params["n_cans"] == n and params["crush_probability"] == p
    instance = DOMAIN.build(problem, seed=3)
    assert instance.name == problem and instance.domain == "cluttered_table"
    assert len(instance.scene.movable_names) == n
    assert instance.key == DOMAIN.build(problem, seed=3).key != DOMAIN.build(problem, seed=4).key
    assert instance.refiners == "cluttered_table" and instance.open_predicates == ("obstructs",)
    assert dict(instance.domain_sizes) == {"pick": 12, "place": 10}
    assert instance.goal.atoms == ("(holding target)",)
    assert instance.horizon is None


def test_set_overrides_change_the_instance():
    instance = DOMAIN.build("cluttered-15", parse_overrides(["n_cans=6",
                                                             "crush_probability=0.25"]))
    assert len(instance.scene.movable_names) == 6
    assert "(probabilistic 0.25 (crushed ?c))" in instance.domain_pddl
    assert instance.params["n_cans"] == 6


@pytest.mark.parametrize("setting, parameter", [
    ("n_cans=many", "n_cans"),
    ("n_cans=3", "n_cans"),
    ("n_cans=31", "n_cans"),
    ("crush_probability=1", "crush_probability"),
    ("crush_probability=0", "crush_probability"),
    ("crush_probability=high", "crush_probability"),
    ("delicate_fraction=1.5", "delicate_fraction"),
    ("colour=red", "colour"),
])
def test_bad_set_values_name_the_parameter(setting, parameter):
    with pytest.raises(DomainError, match=parameter):
        DOMAIN.build("cluttered-15", parse_overrides([setting]))


def test_abstract_side_imports_neither_simulator_nor_planner():
    code = "import sys, domains.cluttered_table; print('\\n'.join(sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    loaded = {m.split(".")[0] for m in out.stdout.split()}
    assert not loaded & {"pybullet", "ompl", "numpy", "workers"}


# -- layouts --------------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(n=st.integers(4, 30), fraction=st.floats(0.0, 1.0), seed=st.integers(0, 10**6))
def test_layouts_are_deterministic_and_cans_do_not_overlap(n, fraction, seed):
    lay = layout.generate_layout(n, fraction, seed)
    assert lay == layout.generate_layout(n, fraction, seed)
    assert len(lay.cans) == n and lay.cans[0][0] == "target"
    assert len(set(lay.names)) == n
    for (_, x, y), (_, u, v) in itertools.combinations(lay.cans, 2):
        assert math.dist((x, y), (u, v)) >= 2 * CAN_RADIUS + layout.CLUSTER_GAP[0] - 1e-3
    for _, x, y in lay.cans:
        assert 0.3 <= x <= 0.9 and -0.55 <= y <= 0.3  # on the table, off the side area
        assert not (abs(x - BIN_CENTER[0]) <= BIN_INNER_HALF + CAN_RADIUS
                    and abs(y - BIN_CENTER[1]) <= BIN_INNER_HALF + CAN_RADIUS)
    assert "target" not in lay.delicate
    assert len(lay.delicate) == round(fraction * (n - 1))
    tx, ty = lay.position("target")
    assert len(lay.neighbours) == layout.NEIGHBOURS
    for name in lay.neighbours:
        assert math.dist((tx, ty), lay.position(name)) <= 2 * CAN_RADIUS + 0.011


def test_layouts_differ_by_seed():
    assert layout.generate_layout(15, 0.3, 1) != layout.generate_layout(15, 0.3, 2)


def test_two_neighbours_are_delicate_when_two_cans_are():
    lay = layout.generate_layout(15, 0.3, 1)
    assert len(set(lay.neighbours) & set(lay.delicate)) == 2


# -- the abstract model ---------------------------------------------------------------------------


def test_ppddl_parses_and_grounds_with_obstructs_open():
    instance = DOMAIN.build("cluttered-15-p0.9", seed=1)
    assert "(probabilistic 0.9 (crushed ?c))" in instance.domain_pddl
    task = _task(instance)
    fact = "(obstructs traj_pick_target_0 can1)"
    state = task.with_facts(task.init, [fact])
    assert fact in task.atoms_of(state)
    assert task.is_goal(task.state_from_atoms(["(holding target)"]))
    assert task.uses_costs


def test_packaged_domain_file_is_valid_ppddl_on_its_own():
    text = model.domain_pddl(0.5)
    instance = DOMAIN.build("cluttered-15", seed=1)
    assert text == instance.domain_pddl
    assert len(_task(instance).actions) == 3 + 14 + 14 * 2  # target sectors, picks, places


def test_solver_picks_the_target_straight_away_before_any_obstruction_is_known():
    instance = DOMAIN.build("cluttered-15", seed=1)
    task = _task(instance)
    result = LAOStar(task).solve(task.init, max_time=SOLVE_TIME)
    assert result.goal_probability == 1.0 and result.expected_cost == 1.0
    assert task.actions[result.action_for(task.init)].args[0] == "target"


def _walk(task, result, state, outcome_of):
    """The actions along the policy from ``state``, following ``outcome_of(action_args)``."""
    actions = []
    while (a := result.action_for(state)) is not None:
        action = task.actions[a]
        actions.append(action)
        successors = [s for _, s in task.transition(a, state).successors]
        state = successors[0] if len(successors) == 1 else outcome_of(action, task, state,
                                                                      successors)
    return actions, state


def _crushed(action, task, state, successors):
    return next(s for s in successors if f"(crushed {action.args[0]})" in task.atoms_of(s))


def _intact(action, task, state, successors):
    return next(s for s in successors if f"(crushed {action.args[0]})" not in task.atoms_of(s))


def test_with_obstructions_the_policy_clears_the_sector_with_the_sturdy_neighbour():
    instance = DOMAIN.build("cluttered-15", seed=1)
    lay = layout.generate_layout(15, 0.3, 1)
    d1, d2 = [n for n in lay.neighbours if n in lay.delicate]
    (sturdy,) = [n for n in lay.neighbours if n not in lay.delicate]
    facts = [f"(obstructs traj_pick_target_0 {d1})", f"(obstructs traj_pick_target_0 {d2})",
             f"(obstructs traj_pick_target_60 {sturdy})", f"(obstructs traj_pick_target_60 {d2})",
             *(f"(obstructs traj_pick_target_120 {c})" for c in lay.neighbours)]
    task = _task(instance)
    result = LAOStar(task).solve(task.with_facts(task.init, facts), max_time=SOLVE_TIME)
    p = instance.params["crush_probability"]
    assert result.goal_probability == 1.0
    # Sector 60: the sturdy can (pick, place aside: 2), d2 (2 + 2p in expectation), the target.
    assert result.expected_cost == pytest.approx(2 + 2 + 2 * p + 1)
    root = task.with_facts(task.init, facts)
    for branch, expected_pose in ((_intact, "pose_side"), (_crushed, "pose_bin")):
        actions, leaf = _walk(task, result, root, branch)
        assert task.is_goal(leaf)
        names = [(a.schema, a.args[:2]) for a in actions]
        assert names[-1] == ("pick", ("target", "grasp_target_60"))
        assert ("place", (sturdy, "pose_side")) in names
        assert ("place", (d2, expected_pose)) in names
        assert all(d1 not in a.args for a in actions)  # the doubly delicate sector is avoided
        assert all(a.args[0] != "target" for a in actions[:-1])


@settings(max_examples=30, deadline=None)
@given(n=st.integers(4, 25), p=st.sampled_from([0.1, 0.5, 0.9, 0.37]),
       fraction=st.floats(0.0, 1.0), seed=st.integers(0, 10**6), data=st.data())
def test_named_outcomes_match_the_ppddl_in_every_state_the_policy_reaches(n, p, fraction, seed,
                                                                          data):
    instance = DOMAIN.build_instance(
        {"n_cans": n, "crush_probability": p, "delicate_fraction": fraction}, seed)
    task = _task(instance)
    _, m = layout_and_model(instance.params, seed)
    neighbours = layout.generate_layout(n, fraction, seed).neighbours
    # Failure facts as refinement reports them (each sector of the target obstructed by some of
    # its neighbours), then a few more at random.
    real = [f"(obstructs {t} {c})" for t, _, _ in m.sectors
            for c in data.draw(st.sets(st.sampled_from(neighbours), min_size=1))]
    # Never the can a trajectory moves: refinement does not report a can in its own way (and
    # the solver spends minutes on such a state: (obstructs traj_pick_can4 can4), n=12, seed
    # 8693, with four other extra facts).
    pairs = [(t, c) for t in m.trajectories for c in m.cans
             if c != m.target and not t.endswith(f"_{c}")]
    extra = [f"(obstructs {t} {c})"
             for t, c in data.draw(st.lists(st.sampled_from(pairs), max_size=5, unique=True))]
    solver = LAOStar(task)
    root = task.with_facts(task.init, real)
    assert solver.solve(root, max_time=SOLVE_TIME).goal_probability == 1.0
    for start in (task.init, root, task.with_facts(root, extra)):
        for state in _policy_states(task, solver, start):
            for action in task.applicable(state):
                match_outcomes(task, state, action, instance.outcomes(_ref(task, action)))


def test_outcomes_are_the_refiners_names_and_probabilities():
    instance = DOMAIN.build("cluttered-15-p0.1", seed=1)
    delicate = instance.refiner_params["delicate"][0]
    pick = instance.outcomes(ActionRef("pick", (delicate, f"grasp_{delicate}",
                                                f"traj_pick_{delicate}")))
    assert [(o.name, o.probability) for o in pick] == [("ok", 0.9), ("crushed", 0.1)]
    place = instance.outcomes(ActionRef("place", (delicate, "pose_bin", f"traj_bin_{delicate}")))
    assert [o.name for o in place] == ["ok"]
    assert f"(in-bin {delicate})" in place[0].effect.add
    assert f"(obstructs traj_pick_target_0 {delicate})" in place[0].effect.delete


# -- the geometric side ---------------------------------------------------------------------------


def test_sector_grasps_close_the_fingers_along_a_heading_in_the_sector():
    import random

    import pybullet as p

    from common.concrete_state import Pose
    from common.scene import Cylinder
    from domains.cluttered_table.refiners import sector_grasps

    grasps = sector_grasps(Pose((0.5, 0.1, 0.06)), Cylinder(CAN_RADIUS, 0.12), (60.0, 120.0),
                           random.Random(0))
    for grasp in itertools.islice(grasps, 40):
        m = p.getMatrixFromQuaternion(grasp.ee.orientation)
        finger_axis = (m[1], m[4], m[7])  # the gripper's y axis, along which the fingers close
        heading = math.degrees(math.atan2(finger_axis[1], finger_axis[0])) % 180
        assert 60.0 - 1e-6 <= heading <= 120.0 + 1e-6
        assert grasp.family == "top" and grasp.approach == (0.0, 0.0, -1.0)


@pytest.fixture(scope="module")
def cache():
    from workers.world_cache import WorldCache

    with WorldCache() as c:
        yield c


def _job(instance, start, steps, job_id, seed=0):
    return RefinementJob(job_id, instance.key, instance.refiners, instance.scene, start,
                         tuple(steps), seed=seed, budget=BUDGET,
                         params=dict(instance.refiner_params))


def _rtl_path(task, instance, solver, state, follow):
    """The policy's path from ``state`` as steps, following outcome ``follow`` where it exists
    (else ``ok``), with the abstract state after each step."""
    steps, states = [], []
    result = solver.solve(state, max_time=SOLVE_TIME)
    while (a := result.action_for(state)) is not None:
        matched = {m.name: m for m in match_outcomes(task, state, a,
                                                     instance.outcomes(_ref(task, a)))}
        name = follow if follow in matched else "ok"
        ref = _ref(task, a)
        steps.append(PathStep(ref, name, instance.outcomes(ref)))
        state = matched[name].successor
        states.append(state)
    return steps, states


def test_cluttered_15_is_refined_after_the_obstructions_are_discovered(cache, record_property):
    from workers.refine_path import refine_path

    instance = DOMAIN.build("cluttered-15", seed=1)
    lay = layout.generate_layout(15, 0.3, 1)
    task = _task(instance)
    solver = LAOStar(task)
    state, concrete = task.init, instance.start
    timings, discovered = [], []
    for round_ in range(6):
        steps, states = _rtl_path(task, instance, solver, state, "ok")
        t0 = time.perf_counter()
        result = refine_path(_job(instance, concrete, steps, f"round-{round_}", round_), cache)
        timings.append((len(steps), result.status, round(time.perf_counter() - t0, 3)))
        for conc, step, after in zip(result.concretizations, steps, states):
            assert {o.name: o.effect for o in conc.outcomes} == {
                o.name: o.effect for o in instance.outcomes(step.action)}
            state, concrete = after, conc.outcome(step.outcome).state
        if result.refined:
            break
        facts = result.failure.facts
        # The target's pick is obstructed, by one to three of its neighbours.
        assert steps[result.failure.depth].action.args[0] == "target"
        assert facts and all(f.startswith("(obstructs traj_pick_target_") for f in facts)
        assert 1 <= len(facts) <= 3 and {f.split()[-1][:-1] for f in facts} <= set(lay.neighbours)
        discovered += facts
        state = task.with_facts(state, facts)
    record_property("timings", timings)
    assert result.refined, timings
    assert timings[0][1] == "failed"  # the first pick of the target from the start fails
    assert task.is_goal(state) and instance.goal.conditions[0].holds(concrete)
    # Every action before the final pick moved an obstructing neighbour out of the way.
    assert all(s.action.args[0] in lay.neighbours for s in steps[:-1]) and len(steps) >= 3
    # Every failure was at the root, so the root's model is the start plus the facts learned.
    # Each sector's obstructers include a delicate neighbour (two of the three are), so the
    # policy picks one at least: refine the branch where every delicate can is crushed (and goes
    # to the bin), from the start state.
    root = task.with_facts(task.init, discovered)
    assert solver.solve(root, max_time=SOLVE_TIME).goal_probability == 1.0
    steps, _ = _rtl_path(task, instance, solver, root, "crushed")
    crushed = [s.action.args[0] for s in steps if s.outcome == "crushed"]
    assert crushed and set(crushed) <= set(lay.delicate) and steps[-1].action.args[0] == "target"
    for can in crushed:
        place = ActionRef("place", (can, "pose_bin", f"traj_bin_{can}"))
        assert PathStep(place, "ok", instance.outcomes(place)) in steps
    t0 = time.perf_counter()
    branch = refine_path(_job(instance, instance.start, steps, "crushed", 99), cache)
    timings.append((len(steps), branch.status, round(time.perf_counter() - t0, 3)))
    assert branch.refined, branch.failure
    leaf = branch.concretizations[-1].outcome("ok").state
    assert leaf.held.name == "target"
    for can in crushed:
        x, y, _ = leaf.object_pose(can).position
        assert abs(x - BIN_CENTER[0]) <= BIN_INNER_HALF and abs(y - BIN_CENTER[1]) <= BIN_INNER_HALF
        assert leaf.flag(f"crushed:{can}") is True


# -- the clear task -------------------------------------------------------------------------------


def _clear_path(m, follow):
    """The policy's RTL path from the root of ``m`` (an ``AbstractModel``) as steps, following
    ``follow(action, named outcomes)`` at each step, with the leaf state."""
    plan = m.solve(m.init, None, max_time=SOLVE_TIME)
    state, steps = m.init, []
    while (a := plan.action_for(state, None)) is not None:
        outcomes = {o.name: o for o in m.outcomes(state, a)}
        ref = m.action_ref(a)
        name = follow(ref, outcomes)
        steps.append(PathStep(ref, name, m.instance.outcomes(ref)))
        state = outcomes[name].successor
    return steps, state


def _all(name):
    return lambda action, outcomes: name if name in outcomes else "ok"


@pytest.mark.parametrize("problem, k, p", [("clear-delicate-4", 4, 0.9),
                                           ("clear-delicate-5", 5, 0.9),
                                           ("clear-delicate-6-p0.5", 6, 0.5),
                                           ("clear-delicate-7", 7, 0.9),
                                           ("clear-delicate-8", 8, 0.9)])
def test_clear_problems_resolve_to_their_parameters(problem, k, p):
    name, params = DOMAIN.resolve_params(problem)
    assert name == problem and params["task"] == "clear" and params["n_clear"] == k
    assert params["crush_probability"] == p and params["n_cans"] == k + 2
    instance = DOMAIN.build(problem, seed=3)
    assert instance.name == problem
    assert instance.key == DOMAIN.build(problem, seed=3).key != DOMAIN.build(problem, seed=4).key
    cans = [f"delicate{i}" for i in range(1, k + 1)]
    assert list(instance.scene.movable_names) == cans + ["can1", "can2"]
    assert instance.refiner_params["delicate"] == cans
    assert dict(instance.domain_sizes) == {"pick": 12, "place": 10}
    assert instance.goal.atoms == ("(handempty)",) + tuple(f"(cleared {c})" for c in cans)
    (empty, *boxes) = instance.goal.conditions
    assert empty.type == "hand_empty"
    assert [(b.type, b.object, b.low, b.high) for b in boxes] == [
        ("in_region", c, layout.DROP_LOW, layout.DROP_HIGH) for c in cans]
    assert set(instance.refiner_params["slots"]) == {"pose_side", "pose_bin"}


def test_pick_instances_keep_their_keys():
    """The clear task's parameters are not part of a pick instance's key."""
    instance = DOMAIN.build("cluttered-15", seed=1)
    old = {"n_cans": 15, "crush_probability": 0.5, "delicate_fraction": 0.3}
    assert instance.key == problem_key("cluttered_table", "cluttered-15", old, 1)


@pytest.mark.parametrize("problem, setting, parameter", [
    ("clear-delicate-5", "n_clear=9", "n_clear"),
    ("clear-delicate-5", "n_clear=0", "n_clear"),
    ("clear-delicate-5", "n_cans=4", "n_cans"),
    ("clear-delicate-5", "task=sort", "task"),
])
def test_bad_clear_values_name_the_parameter(problem, setting, parameter):
    with pytest.raises(DomainError, match=parameter):
        DOMAIN.build(problem, parse_overrides([setting]))


def test_n_clear_above_eight_names_the_parameter_and_the_limit():
    """Eight is what the bin's slots take (corners and edges, see ``layout.BIN_SLOTS``)."""
    assert layout.MAX_CLEAR == 8
    with pytest.raises(DomainError, match=r"^parameter 'n_clear': 9 is not in 1\.\.8$"):
        DOMAIN.build("clear-delicate-8", parse_overrides(["n_clear=9"]))
    with pytest.raises(layout.LayoutError, match="1 to 8 delicate cans, not 9"):
        layout.generate_clear_layout(9, 11, 1)
    (n_clear,) = [pp for pp in DOMAIN.parameters if pp.name == "n_clear"]
    assert "1-8" in n_clear.description


def _assert_clear_layout_rules(lay, k, extra):
    """The clear layout's rules (``layout`` module docstring) hold for ``lay``."""
    assert lay.target is None and lay.neighbours == ()
    assert lay.delicate == tuple(f"delicate{i}" for i in range(1, k + 1))
    assert lay.names == lay.delicate + tuple(f"can{i}" for i in range(1, extra + 1))
    # No can within another's reach of a grasp, far beyond the pick layouts' cluster gaps.
    for (_, x, y), (_, u, v) in itertools.combinations(lay.cans, 2):
        assert math.dist((x, y), (u, v)) >= layout.CLEAR_SPACING - 1e-3
        assert math.dist((x, y), (u, v)) > 2 * CAN_RADIUS + layout.CLUSTER_GAP[1]
    low, high = layout.DROP_LOW, layout.DROP_HIGH
    for name, x, y in lay.cans:
        assert 0.3 <= x <= 0.9 and -0.55 <= y <= 0.55  # on the table
        gap = math.hypot(max(low[0] - x, 0, x - high[0]), max(low[1] - y, 0, y - high[1]))
        assert gap >= layout.DROP_CLEARANCE - 1e-3  # clear of the side area and the bin
        if name in lay.delicate:
            assert layout.CLEAR_REACH[0] - 1e-3 <= math.hypot(x, y) <= layout.CLEAR_REACH[1] + 1e-3


@settings(max_examples=60, deadline=None)
@given(k=st.integers(1, layout.MAX_CLEAR), extra=st.integers(0, 4), seed=st.integers(0, 10**6))
def test_clear_layouts_are_deterministic_and_leave_every_can_free(k, extra, seed):
    lay = layout.generate_clear_layout(k, k + extra, seed)
    assert lay == layout.generate_clear_layout(k, k + extra, seed)
    _assert_clear_layout_rules(lay, k, extra)


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_eight_cans_to_clear_fit_at_the_usual_spacing(seed):
    """clear-delicate-8's layouts (seeds 1-5, the ones solved end to end): eight cans 12 cm apart
    within reach, clear of the drop zone, and the two clutter cans as well."""
    instance = DOMAIN.build("clear-delicate-8", seed=seed)
    lay = layout.generate_clear_layout(8, 8 + 2, seed)
    assert instance.scene.movable_names == lay.names
    _assert_clear_layout_rules(lay, 8, 2)


def test_clear_layouts_differ_by_seed_and_reject_too_many_cans():
    assert layout.generate_clear_layout(5, 7, 1) != layout.generate_clear_layout(5, 7, 2)
    with pytest.raises(layout.LayoutError):
        layout.generate_clear_layout(layout.MAX_CLEAR + 1, 9, 1)
    with pytest.raises(layout.LayoutError):
        layout.generate_clear_layout(5, 30, 1)


def test_slots_hold_cans_apart_inside_the_drop_zone():
    bin_low = (BIN_CENTER[0] - BIN_INNER_HALF, BIN_CENTER[1] - BIN_INNER_HALF)
    assert len(layout.BIN_SLOTS) == layout.MAX_CLEAR == 8 and len(layout.CLEAR_SIDE_SLOTS) == 9
    for slots in (layout.BIN_SLOTS, layout.CLEAR_SIDE_SLOTS):
        for a, b in itertools.combinations(slots, 2):
            assert math.dist(a, b) >= 2 * CAN_RADIUS + 0.004
        for x, y in slots:
            assert layout.DROP_LOW[0] <= x <= layout.DROP_HIGH[0]
            assert layout.DROP_LOW[1] <= y <= layout.DROP_HIGH[1]
    for x, y in layout.BIN_SLOTS:  # inside the bin's walls
        assert bin_low[0] + CAN_RADIUS < x < bin_low[0] + 2 * BIN_INNER_HALF - CAN_RADIUS
        assert bin_low[1] + CAN_RADIUS < y < bin_low[1] + 2 * BIN_INNER_HALF - CAN_RADIUS
    for x, y in layout.CLEAR_SIDE_SLOTS:  # in the side area, clear of the bin's outer wall
        assert layout.CLEAR_SIDE_LOW[0] + CAN_RADIUS < x < layout.CLEAR_SIDE_HIGH[0] - CAN_RADIUS
        assert layout.CLEAR_SIDE_LOW[1] + CAN_RADIUS < y < layout.CLEAR_SIDE_HIGH[1] - CAN_RADIUS
        assert y - CAN_RADIUS > BIN_CENTER[1] + BIN_INNER_HALF + 0.01


def test_every_bin_slot_leaves_the_fingers_a_way_in():
    """Slots are too close for a finger between two cans, so a can goes in with its fingers on an
    axis whose two neighbouring spots are empty (a wall or the middle). In the order the slots
    are tried, each slot has such an axis when its turn comes. Every edge keeps its axis through
    the middle however full the bin is, because the middle is no slot."""
    slots, step = layout.BIN_SLOTS, layout.SLOT_SPACING

    def way_in(slot, full):
        return [(ux, uy) for ux, uy in ((1, 0), (0, 1))
                if all(math.dist((slot[0] + s * step * ux, slot[1] + s * step * uy), f) > 0.01
                       for s in (1, -1) for f in full)]

    assert all(math.dist(BIN_CENTER, slot) > step / 2 for slot in slots)  # no middle slot
    for i, slot in enumerate(slots):
        assert way_in(slot, slots[:i]), slot
    edges = [slot for slot in slots if min(abs(slot[0] - BIN_CENTER[0]),
                                           abs(slot[1] - BIN_CENTER[1])) < 1e-6]
    assert len(edges) == 4 and set(slots[:4]).isdisjoint(edges)  # the corners first
    for edge in edges:
        assert way_in(edge, [slot for slot in slots if slot != edge])


def test_clear_ppddl_grounds_with_a_positive_goal_and_a_fixed_order():
    instance = DOMAIN.build("clear-delicate-5", seed=1)
    assert "(probabilistic 0.9 (crushed ?c))" in instance.domain_pddl
    task = _task(instance)
    goal = task.state_from_atoms(list(instance.goal.atoms))
    assert task.is_goal(goal) and not task.is_goal(task.init)
    assert task.uses_costs
    picks = {task.actions[a].args[0] for a in task.applicable(task.init)}
    assert picks == {"delicate1"}  # the order; the bystanders obstruct nothing
    fact = "(obstructs traj_pick_delicate1 can2)"
    picks = {task.actions[a].args[0] for a in task.applicable(task.with_facts(task.init, [fact]))}
    assert picks == {"can2"}


def test_pick_instances_have_no_clear_fluents():
    task = _task(DOMAIN.build("cluttered-15", seed=1))
    assert not [a for a in task.atom_index if a[0] == "cleared"]


@pytest.mark.parametrize("problem, k, p", [("clear-delicate-4", 4, 0.9),
                                           ("clear-delicate-5", 5, 0.9),
                                           ("clear-delicate-6", 6, 0.9),
                                           ("clear-delicate-5-p0.5", 5, 0.5),
                                           ("clear-delicate-7", 7, 0.9),
                                           ("clear-delicate-8", 8, 0.9),
                                           ("clear-delicate-6-p0.5", 6, 0.5)])
def test_clear_policy_has_goal_probability_one_and_two_to_the_k_paths(problem, k, p):
    from coordinator.abstract_model import AbstractModel
    from coordinator.plan_eval import PlanEvaluator

    instance = DOMAIN.build(problem, seed=1)
    m = AbstractModel(instance)
    plan = m.solve(m.init, None, max_time=SOLVE_TIME)
    evaluation = PlanEvaluator(m, plan).evaluate(m.init, None, 64)
    assert evaluation.goal_probability == pytest.approx(1.0)
    assert evaluation.paths == 2 ** k
    result = LAOStar(m.task).solve(m.init, max_time=SOLVE_TIME)
    # No search over the orders of the cans: 436 states at K = 6, 2495 at K = 8; 31244 at K = 6
    # without the order.
    assert result.states_expanded < 12 * 2 ** k
    assert result.expected_cost == pytest.approx(k * (2 + 2 * p))  # pick, then side 1 or bin 3
    assert len(plan.policy) == 3 * (2 ** k - 1)  # a pick and two places per branching
    for follow, pose in ((_all("crushed"), "pose_bin"), (_all("ok"), "pose_side")):
        steps, leaf = _clear_path(m, follow)
        assert m.task.is_goal(leaf) and len(steps) == 2 * k
        assert [s.action.args[0] for s in steps[::2]] == [f"delicate{i}" for i in range(1, k + 1)]
        assert {s.action.args[1] for s in steps[1::2]} == {pose}


@settings(max_examples=25, deadline=None)
@given(k=st.integers(1, layout.MAX_CLEAR), extra=st.integers(0, 3),
       p=st.sampled_from([0.1, 0.5, 0.9, 0.37]), seed=st.integers(0, 10**6), data=st.data())
def test_clear_outcomes_match_the_ppddl_in_every_state_the_policy_reaches(k, extra, p, seed,
                                                                          data):
    instance = DOMAIN.build_instance({"task": "clear", "n_clear": k, "n_cans": k + extra,
                                      "crush_probability": p}, seed)
    task = _task(instance)
    _, m = layout_and_model(instance.params, seed)
    solver = LAOStar(task)
    assert solver.solve(task.init, max_time=SOLVE_TIME).goal_probability == pytest.approx(1.0)
    # Failure facts a refinement could report: a bystander in a can's way (it becomes movable),
    # then a few more at random.
    starts = [task.init]
    if extra:
        bystander = data.draw(st.sampled_from(m.bystanders))
        traj = data.draw(st.sampled_from([t for _, t in m.picks(data.draw(
            st.sampled_from(m.clear)))]))
        starts.append(task.with_facts(task.init, [f"(obstructs {traj} {bystander})"]))
        assert solver.solve(starts[-1], max_time=SOLVE_TIME).goal_probability == pytest.approx(1.0)
    pairs = [(t, c) for t in m.trajectories for c in m.cans]
    extra_facts = [f"(obstructs {t} {c})"
                   for t, c in data.draw(st.lists(st.sampled_from(pairs), max_size=4,
                                                  unique=True))]
    starts.append(task.with_facts(starts[-1], extra_facts))
    for start in starts:
        for state in _policy_states(task, solver, start):
            for action in task.applicable(state):
                match_outcomes(task, state, action, instance.outcomes(_ref(task, action)))


def test_free_slots_skip_occupied_ones():
    from common.concrete_state import ConcreteState, Pose
    from domains.cluttered_table.refiners import free_slots

    slots = layout.BIN_SLOTS
    near = (slots[1][0] - 0.03, slots[1][1])  # overlaps slot 1 (a corner), no other slot
    state = ConcreteState.make(DOMAIN.build("clear-delicate-4").start.robot,
                               {"a": Pose((*slots[0], 0.07)), "b": Pose((*near, 0.07))})
    assert free_slots(state, slots) == [i for i in range(len(slots)) if i not in (0, 1)]


@pytest.mark.parametrize("follow, pose", [("crushed", "pose_bin"), ("ok", "pose_side")])
@pytest.mark.parametrize("problem", ["clear-delicate-6", "clear-delicate-8"])
def test_every_can_is_refined_into_the_bin_or_the_side_area(cache, problem, follow, pose):
    """The paths where every grasp crushes its can (all into the bin, eight of them at K = 8) or
    none does, refined from the root."""
    from coordinator.abstract_model import AbstractModel
    from workers.refine_path import refine_path

    instance = DOMAIN.build(problem, seed=1)
    steps, _ = _clear_path(AbstractModel(instance), _all(follow))
    result = refine_path(_job(instance, instance.start, steps, f"clear-{follow}", 1), cache)
    assert result.refined, result.failure
    leaf = result.concretizations[-1].outcome("ok").state
    assert all(c.holds(leaf) for c in instance.goal.conditions)
    slots = layout.BIN_SLOTS if pose == "pose_bin" else layout.CLEAR_SIDE_SLOTS
    for can in instance.refiner_params["delicate"]:
        xy = leaf.object_pose(can).position[:2]
        assert min(math.dist(xy, slot) for slot in slots) < 0.005
        assert leaf.flag(f"crushed:{can}") is (True if follow == "crushed" else None)


FRANKA_LIMITS = ((-2.8973, 2.8973), (-1.7628, 1.7628), (-2.8973, 2.8973), (-3.0718, -0.0698),
                 (-2.8973, 2.8973), (-0.0175, 3.7525), (-2.8973, 2.8973))
"""The Franka Panda's joint ranges (rad) from Franka's datasheet."""


@pytest.mark.slow
def test_clear_delicate_4_is_solved_and_validated_end_to_end(tmp_path):
    from common.policy_file import read_policy, write_policy
    from coordinator.embedded import run_solve
    from coordinator.policy_export import policy_file
    from coordinator.solve_types import SolveOptions
    from workers.replay_pool import PARALLEL_MIN_STATES, estimated_states
    from workers.validate import validate_policy

    instance = DOMAIN.build("clear-delicate-4", seed=1)
    summary, solve = run_solve(instance, SolveOptions(seed=1, time_limit=60), workers=2)
    assert summary["status"] == "solved", summary
    assert summary["coverage"] == pytest.approx(1.0)
    assert summary["refined_paths"] == summary["total_paths"] == 16
    # The work it took, from the tree's shape (4 cans, each pick crushing it or not): 15 pick
    # edges and 30 place edges, each refined once; 61 nodes (the root, then two children per
    # pick and one per place); one successful job per leaf, so no path was refined twice.
    assert summary["refined_actions"] == (2**4 - 1) + 2 * (2**4 - 1)
    assert summary["dag_nodes"] == 1 + 2 * (2**4 - 1) + 2 * (2**4 - 1)
    assert summary["jobs"]["done"] - summary["jobs"]["failed"] == 16, summary["jobs"]
    assert (summary["jobs"]["lost"], summary["jobs"]["stale"]) == (0, 0), summary["jobs"]
    path = tmp_path / "clear-delicate-4.json"
    write_policy(policy_file(solve), path)
    report = validate_policy(read_policy(path))
    assert report.valid, report.errors
    assert report.covered_probability == pytest.approx(1.0) and report.paths_checked == 16
    # The file records the real arm's joint ranges (Franka's datasheet, not the URDF's looser
    # ones), and every waypoint of the policy lies inside them.
    data = json.loads(path.read_text())
    assert data["scene"]["robot"]["joint_limits"] == [list(lim) for lim in FRANKA_LIMITS]
    waypoints = [q for n in data["nodes"] if n.get("edge") for seg in n["edge"]["segments"]
                 for q in seg["path"]]
    assert len(waypoints) > 100
    for q in waypoints:
        assert all(lo <= v <= hi for v, (lo, hi) in zip(q, FRANKA_LIMITS, strict=True)), q
    # ``stamp validate --jobs 2``: the edges replayed in two processes, the same report.
    policy = read_policy(path)
    edges = [n.id for n in policy.nodes if n.edge is not None and n.edge.refined]
    assert sum(estimated_states(policy, edges).values()) >= PARALLEL_MIN_STATES
    run = subprocess.run([sys.executable, "-m", "cli", "validate", "--json", "--jobs", "2",
                          str(path)], cwd=Path(__file__).resolve().parents[2],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert json.loads(run.stdout) == report.to_plain()
