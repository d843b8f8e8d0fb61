"""Motion planning: success rate on the cluttered table, the resolution contract, budgets."""

from __future__ import annotations

import math
import random
import threading

import pytest

from common.concrete_state import HeldObject, Pose
from tests.workers.fake_clock import FakeClock
from workers import motion
from workers.collision import CollisionChecker
from workers.motion import (
    JOINT_RESOLUTION,
    default_resolution,
    interpolate,
    motion_is_valid,
    path_is_valid,
    plan_motion,
    segment_count,
)
from workers.world import attach

# -- the resolution contract, on injected geometry ----------------------------------------------


def test_segment_count_is_the_max_norm_step():
    assert segment_count((0.0, 0.0), (0.5, 0.1), (0.05, 0.05)) == 10
    assert segment_count((0.0, 0.0), (0.0, 0.1), (0.05, 0.01)) == 10
    assert segment_count((0.0,), (0.0,), (0.05,)) == 1


def test_motion_checks_every_grid_state_and_the_end():
    seen = []
    assert motion_is_valid((0.0,), (1.0,), lambda q: seen.append(q[0]) or True, (0.1,))
    assert sorted(round(v, 9) for v in seen) == [round(0.1 * k, 9) for k in range(1, 11)]
    assert seen[0] == 1.0  # the end first, then bisection


def test_thin_obstacle_wider_than_the_resolution_is_found():
    wall = lambda q: not (0.43 <= q[0] <= 0.48)  # 5 cm wall, 5 cm steps  # noqa: E731
    assert not motion_is_valid((0.0,), (1.0,), wall, (0.05,))


def test_interpolate_yields_the_checked_states():
    path = [(0.0, 0.0), (0.2, 0.0), (0.2, 0.1)]
    states = list(interpolate(path, (0.05, 0.05)))
    assert states[0] == (0.0, 0.0) and states[-1] == (0.2, 0.1)
    assert len(states) == 1 + 4 + 2


def _wall_2d(gap: bool):
    """Unit square with a wall at x in [0.45, 0.55], with or without a gap at y > 0.8."""
    return lambda q: not (0.45 <= q[0] <= 0.55 and (q[1] < 0.8 or not gap))


UNIT = ((0.0, 1.0), (0.0, 1.0))


def test_plan_around_a_wall_and_simplify():
    r = plan_motion(
        (0.1, 0.1), (0.9, 0.1), _wall_2d(True), UNIT, max_time=5.0, seed=1,
        resolution=(0.01, 0.01), via_tries=0,
    )
    assert r.solved and r.planner == "RRTConnect"
    assert r.path[0] == (0.1, 0.1) and r.path[-1] == (0.9, 0.1)
    assert path_is_valid(r.path, _wall_2d(True), (0.01, 0.01))
    assert len(r.path) <= 6  # simplified: up, through the gap, down


def test_direct_path_skips_the_planner():
    r = plan_motion((0.1, 0.1), (0.3, 0.9), _wall_2d(True), UNIT, max_time=1.0, seed=0)
    assert r.solved and r.planner == "direct" and r.path == ((0.1, 0.1), (0.3, 0.9))


@pytest.mark.parametrize("simplify", [False, True])
def test_same_seed_same_path_other_seed_other_path(simplify):
    kw = dict(max_time=5.0, resolution=(0.01, 0.01), simplify=simplify)
    a = plan_motion((0.1, 0.1), (0.9, 0.1), _wall_2d(True), UNIT, seed=7, **kw)
    # Other OMPL objects created in between must not change what seed 7 gives.
    plan_motion((0.1, 0.1), (0.9, 0.1), _wall_2d(True), UNIT, seed=99, **kw)
    b = plan_motion((0.1, 0.1), (0.9, 0.1), _wall_2d(True), UNIT, seed=7, **kw)
    c = plan_motion((0.1, 0.1), (0.9, 0.1), _wall_2d(True), UNIT, seed=8, **kw)
    assert a.solved and a.path == b.path and a.path != c.path


@pytest.mark.parametrize("planner", ["RRT", "BITstar", "KPIECE1", "RRTstar"])
def test_planner_by_name(planner):
    r = plan_motion(
        (0.1, 0.1),
        (0.9, 0.1),
        _wall_2d(True),
        UNIT,
        max_time=0.5,
        seed=3,
        planner=planner,
        resolution=(0.01, 0.01),
        via_tries=0,
    )
    assert r.solved and r.planner == planner
    assert path_is_valid(r.path, _wall_2d(True), (0.01, 0.01))


def test_threaded_planner_is_refused_not_deadlocked():
    with pytest.raises(ValueError, match="threads"):
        plan_motion(
            (0.1, 0.1), (0.9, 0.1), _wall_2d(True), UNIT, max_time=1.0, seed=0, planner="PRM"
        )


def test_unknown_planner_is_an_error():
    with pytest.raises(ValueError, match="unknown OMPL"):
        plan_motion(
            (0.1, 0.1),
            (0.9, 0.1),
            _wall_2d(True),
            UNIT,
            max_time=1.0,
            seed=0,
            planner="NoSuchPlanner",
        )


ITERATION_CHECKS = 50
"""Checks one RRTConnect iteration can make in the unit square after its termination condition
last said go on: a sample, one extension and one connection of a few motions of at most 6
states each (the default range is about 0.28, the resolution 0.05). Measured: at most 5
over 20 seeds."""


def test_an_impossible_query_times_out_once_its_budget_is_spent(monkeypatch):
    """A 0.3 s budget at 1 ms per check is 300 checks: the planner uses them, then stops within
    one iteration and reports ``timeout`` (a planner that ignored ``max_time`` would go on to
    the hang guard: at 30 s of check time ``cancel`` is set and the status is ``cancelled``)."""
    clock = FakeClock(0.001)
    monkeypatch.setattr(motion, "time", clock)
    wall, hang_guard = _wall_2d(False), threading.Event()

    def is_valid(q):
        clock.tick()
        if clock.now > 30.0:
            hang_guard.set()
        return wall(q)

    r = plan_motion((0.1, 0.1), (0.9, 0.1), is_valid, UNIT, max_time=0.3, seed=0,
                    cancel=hang_guard)
    assert r.status == "timeout" and r.path == ()
    assert 299 <= r.checks <= 300 + ITERATION_CHECKS


def test_a_cancel_from_another_thread_stops_planning_within_one_iteration():
    """Another thread sets ``cancel`` once the planner has made 200 checks (the planner waits for
    it at that check): the call returns ``cancelled`` within one more iteration's checks, not at
    the end of its 30 s budget."""
    cancel, reached = threading.Event(), threading.Event()
    wall, checks = _wall_2d(False), [0]

    def is_valid(q):
        checks[0] += 1
        if checks[0] == 200:
            reached.set()
            cancel.wait(10.0)
        return wall(q)

    canceller = threading.Thread(target=lambda: reached.wait(30.0) and cancel.set())
    canceller.start()
    r = plan_motion((0.1, 0.1), (0.9, 0.1), is_valid, UNIT, max_time=30.0, seed=0, cancel=cancel)
    canceller.join(30.0)
    assert r.status == "cancelled" and r.path == ()
    assert 200 <= r.checks <= 200 + ITERATION_CHECKS


def test_invalid_endpoints_are_reported():
    wall = _wall_2d(True)
    assert (
        plan_motion((0.5, 0.1), (0.9, 0.1), wall, UNIT, max_time=1, seed=0).status
        == "invalid_start"
    )
    assert (
        plan_motion((0.1, 0.1), (0.5, 0.1), wall, UNIT, max_time=1, seed=0).status == "invalid_goal"
    )
    assert (
        plan_motion((0.1, 0.1), (1.5, 0.1), wall, UNIT, max_time=1, seed=0).status
        == "out_of_bounds"
    )


# -- real robots in real PyBullet worlds -----------------------------------------------------------


def test_panda_cluttered_table_success_rate(table_world, sample_free):
    """50 seeded queries between random collision-free configurations; a success is a path found
    within the 10 s budget whose every state at the stated resolution is collision-free."""
    checker = CollisionChecker(table_world)
    rng = random.Random(2024)
    resolution = (JOINT_RESOLUTION,) * 7
    n, successes, failures = 50, 0, []
    for i in range(n):
        start, goal = sample_free(checker, rng), sample_free(checker, rng)
        r = plan_motion(
            start,
            goal,
            checker.is_valid,
            table_world.robot.limits,
            max_time=10.0,
            seed=i,
            resolution=resolution,
        )
        if r.solved and path_is_valid(r.path, checker.is_valid, resolution):
            successes += 1
        else:
            failures.append((i, r.status))
    assert successes >= math.ceil(0.99 * n), failures


def test_panda_paths_stay_free_at_a_five_times_finer_resolution(table_world, sample_free):
    """What a validator re-checking at finer resolution will see: measured 200 of 200 paths free
    even at 0.0025 rad; required here, 49 of 50 at 0.01 rad."""
    checker = CollisionChecker(table_world)
    rng = random.Random(99)
    fine = (JOINT_RESOLUTION / 5,) * 7
    free = 0
    for i in range(50):
        start, goal = sample_free(checker, rng), sample_free(checker, rng)
        r = plan_motion(
            start, goal, checker.is_valid, table_world.robot.limits, max_time=10.0, seed=i
        )
        free += r.solved and path_is_valid(r.path, checker.is_valid, fine)
    assert free >= 49


def test_panda_plan_with_a_held_object(table_world, sample_free):
    name = "box02"
    held = HeldObject(name, Pose((0.0, 0.0, 0.04)))
    start_pose = table_world.scene.body(name).pose
    try:
        checker = CollisionChecker(table_world, held)
        rng = random.Random(5)
        resolution = (JOINT_RESOLUTION,) * 7
        for i in range(5):
            start, goal = sample_free(checker, rng), sample_free(checker, rng)
            r = plan_motion(
                start, goal, checker.is_valid, table_world.robot.limits, max_time=10.0, seed=i
            )
            assert r.solved and path_is_valid(r.path, checker.is_valid, resolution)
    finally:
        attach(table_world, None)
        import pybullet as p

        p.resetBasePositionAndOrientation(
            table_world.bodies[name],
            start_pose.position,
            start_pose.orientation,
            physicsClientId=table_world.client,
        )


def test_uav_plans_through_the_window(uav_world, sample_free):
    checker = CollisionChecker(uav_world)
    resolution = default_resolution(4, 0)
    limits = uav_world.robot.limits
    start, goal = (-2.0, -2.0, 1.0, 0.0), (-2.0, 2.0, 1.0, 0.5)  # either side of the wall
    assert not checker(start) and not checker(goal)
    r = plan_motion(
        start, goal, checker.is_valid, limits, max_time=10.0, seed=0, resolution=resolution
    )
    assert r.solved and r.planner in ("via", "RRTConnect")
    assert path_is_valid(r.path, checker.is_valid, resolution)
    crossing = [q for q in interpolate(r.path, resolution) if abs(q[1]) < 0.05]
    assert crossing and all(0.6 < q[0] < 1.4 and 1.0 < q[2] < 1.8 for q in crossing)
    rng = random.Random(3)
    for i in range(10):
        a, b = sample_free(checker, rng), sample_free(checker, rng)
        r = plan_motion(
            a, b, checker.is_valid, limits, max_time=10.0, seed=i, resolution=resolution
        )
        assert r.solved and path_is_valid(r.path, checker.is_valid, resolution)


def test_mobile_panda_plans_base_and_arm(mobile_world, sample_free):
    checker = CollisionChecker(mobile_world)
    resolution = default_resolution(3, 7)
    limits = mobile_world.robot.limits
    rng = random.Random(4)
    for i in range(5):
        a, b = sample_free(checker, rng), sample_free(checker, rng)
        r = plan_motion(
            a, b, checker.is_valid, limits, max_time=10.0, seed=i, resolution=resolution
        )
        assert r.solved and path_is_valid(r.path, checker.is_valid, resolution)
