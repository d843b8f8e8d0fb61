"""``validate`` replays a policy written from a real refinement, and rejects tampered copies."""

from __future__ import annotations

import copy
import random

import pytest

from common.pick_place import example_problem
from common.policy_file import policy_from_path, policy_from_plain, policy_to_plain
from common.refinement import Budget, RefinementJob
from workers.collision import CollisionChecker
from workers.refine_path import refine_path
from workers.validate import validate_policy
from workers.world import set_state
from workers.world_cache import WorldCache


@pytest.fixture(scope="module")
def refined():
    """(policy JSON data, the world it was refined in) for can1 into the bin (delicate can)."""
    example = example_problem("can1", delicate=True)
    job = RefinementJob("validate", "validate", "pick_place", example.problem.scene,
                        example.start, example.steps, seed=0,
                        budget=Budget(samples_per_action=5, max_time=20.0),
                        params=example.problem.params.to_plain())
    with WorldCache() as cache:
        result = refine_path(job, cache)
        assert result.refined, result.failure
        policy = policy_from_path(job, result, goal=example.goal, root_atoms=example.root_atoms)
        yield policy_to_plain(policy), cache.get(job).world, example


def _node(data, node_id):
    return next(n for n in data["nodes"] if n["id"] == node_id)


def _validate(data):
    return validate_policy(policy_from_plain(copy.deepcopy(data)))


def test_refined_policy_is_valid_and_covers_the_ok_branch(refined):
    data, _, _ = refined
    report = _validate(data)
    assert report.valid, report.errors
    assert report.covered_probability == pytest.approx(0.8)  # the crushed branch is open
    assert report.paths_checked == 2 and report.errors == ()


def _colliding_config(world, state, near, rng):
    """A configuration close to ``near`` where the arm penetrates an obstacle of the scene."""
    set_state(world, state)
    checker = CollisionChecker(world)
    for scale in (0.2, 0.4, 0.8, 1.2):
        for _ in range(200):
            q = tuple(v + rng.uniform(-scale, scale) for v in near)
            if checker(q) and checker.colliding_bodies(q):
                return q
    raise AssertionError("no colliding configuration found")


def test_waypoint_moved_into_an_obstacle_is_a_collision(refined):
    data, world, example = refined
    tampered = copy.deepcopy(data)
    path = _node(tampered, 0)["edge"]["segments"][0]["path"]
    k = len(path) - 2  # the pre-grasp, just before the approach
    path[k] = list(_colliding_config(world, example.start, path[k], random.Random(0)))
    report = _validate(tampered)
    assert not report.valid and report.covered_probability == 0.0
    (error,) = report.errors
    assert error.startswith("path n0: node n0, edge (pick can1 grasp_can1 traj_pick_can1):")
    assert "segment 0" in error and "collision" in error and "penetrates" in error


def test_gap_between_consecutive_trajectories(refined):
    data, _, _ = refined
    tampered = copy.deepcopy(data)
    _node(tampered, 1)["edge"]["segments"][0]["path"][0][2] += 0.05
    report = _validate(tampered)
    assert not report.valid
    (error,) = report.errors
    assert error.startswith("path n0 -ok-> n1: node n1, edge (place can1 pose_bin")
    assert "gap" in error and "0.05" in error


def test_gap_between_segments_of_one_trajectory(refined):
    data, _, _ = refined
    tampered = copy.deepcopy(data)
    _node(tampered, 0)["edge"]["segments"][1]["path"][0][6] -= 0.02
    (error,) = _validate(tampered).errors
    assert "node n0" in error and "segment 1 starts 0.02 away from the end of segment 0" in error


def test_outcome_probabilities_not_summing_to_one(refined):
    data, _, _ = refined
    tampered = copy.deepcopy(data)
    _node(tampered, 0)["edge"]["outcomes"][1]["probability"] = 0.3
    report = _validate(tampered)
    assert not report.valid and report.covered_probability == 0.0
    (error,) = report.errors
    assert error.startswith("path n0: node n0, edge (pick can1")
    assert "sum to 1.1, not 1" in error


def test_child_state_that_does_not_follow_the_trajectory(refined):
    data, _, _ = refined
    tampered = copy.deepcopy(data)
    _node(tampered, 2)["state"]["joints"][0] += 0.1  # the crushed child
    (error,) = _validate(tampered).errors
    # The error is the edge's: it names the (first) path through the edge's node.
    assert error.startswith("path n0: node n0") and "outcome crushed: child n2" in error


def test_a_grasp_that_does_not_meet_the_object(refined):
    data, _, _ = refined
    tampered = copy.deepcopy(data)
    held = _node(tampered, 0)["edge"]["segments"][1]["held"]
    held[1][2] += 0.05  # the can 5 cm further along the gripper than it is
    report = _validate(tampered)
    assert not report.valid
    assert any("grasps can1 50.0 mm" in e for e in report.errors)


def test_goal_leaf_that_lacks_a_goal_atom_covers_nothing(refined):
    """The goal atoms alone are wrong (the condition still holds): the leaf is refused, and
    with it the probability it would cover."""
    data, _, _ = refined
    tampered = copy.deepcopy(data)
    tampered["goal"]["atoms"].append("(at can2 pose_bin)")
    report = _validate(tampered)
    assert not report.valid and report.covered_probability == 0.0
    assert [e.split(": ", 2)[2] for e in report.errors] == [
        "goal leaf lacks the goal atoms ['(at can2 pose_bin)']"]


def test_goal_leaf_that_does_not_satisfy_the_goal(refined):
    data, _, _ = refined
    tampered = copy.deepcopy(data)
    tampered["goal"]["conditions"][0]["low"][0] = 0.9  # a region the can is not in
    tampered["goal"]["atoms"].append("(at can2 pose_bin)")
    report = _validate(tampered)
    assert not report.valid and report.covered_probability == 0.0
    assert len(report.errors) == 2
    assert all(e.startswith("path n0 -ok-> n1 -ok-> n3: node n3:") for e in report.errors)
    assert "lacks the goal atoms ['(at can2 pose_bin)']" in report.errors[0]
    assert "does not satisfy the goal condition: can1 in box" in report.errors[1]


def test_unrefined_edges_are_valid_but_not_covered(refined):
    data, _, _ = refined
    tampered = copy.deepcopy(data)
    edge = _node(tampered, 1)["edge"]
    edge.update(refined=False, segments=[], values=[])
    _node(tampered, 3)["state"] = None
    report = _validate(tampered)
    assert report.valid, report.errors
    assert report.covered_probability == 0.0 and report.paths_checked == 1


# -- other robots: the replay world handles mobile and flying bases -------------------------------


def _one_move(scene, goal_vector):
    """A policy of one refined ``move`` straight from the scene's start to ``goal_vector``."""
    from common.concrete_state import ConcreteState
    from common.policy_file import (
        Goal,
        PolicyEdge,
        PolicyFile,
        PolicyNode,
        PolicyOutcome,
    )
    from common.refinement import ActionRef, Effect, Segment

    spec = scene.robot
    objects = {b.name: b.pose for b in scene.bodies if b.movable}
    start = ConcreteState.make(spec.home_config(), objects)
    end = ConcreteState.make(spec.config_from_vector(goal_vector), objects)
    path = (spec.vector_from_config(start.robot), tuple(goal_vector))
    edge = PolicyEdge(ActionRef("move", ("a", "b")), True, (), (Segment(path),),
                      (PolicyOutcome("ok", 1.0, Effect(), 1),))
    nodes = (PolicyNode(0, start, None, None, edge), PolicyNode(1, end, None, "goal"))
    return PolicyFile(scene, Goal(), 0, nodes)


def test_mobile_base_motion_is_replayed():
    from workers.scenes import mobile_table

    scene = mobile_table(0)
    home = scene.robot.home
    report = validate_policy(_one_move(scene, (-0.7, 0.2, 0.3) + home))
    assert report.valid and report.covered_probability == 1.0, report.errors
    (error,) = validate_policy(_one_move(scene, (0.5, 0.0, 0.0) + home)).errors
    assert "collision: robot/" in error and "table" in error


def test_flying_robot_through_a_wall_is_a_collision():
    from workers.scenes import box_world

    scene = box_world(0)
    assert validate_policy(_one_move(scene, (-1.7, -2.0, 1.0, 0.5))).valid
    (error,) = validate_policy(_one_move(scene, (-2.0, 2.0, 1.0, 0.0))).errors
    assert "collision: robot/" in error and "wall_left" in error


# -- edges replayed in several processes -----------------------------------------------------------


@pytest.fixture
def every_edge_in_parallel(monkeypatch):
    """Spread edges over processes however few states they have."""
    from workers import replay_pool

    monkeypatch.setattr(replay_pool, "PARALLEL_MIN_STATES", 0)


@pytest.mark.parametrize("start", ["fork", "spawn"])
def test_processes_give_the_report_of_one_process(refined, every_edge_in_parallel, start):
    """Three faults on three edges: the same errors, in the same order, from 1 or 3 processes.
    A thread alive in the caller makes the pool spawn its processes instead of forking them."""
    import threading

    data, world, example = refined
    tampered = copy.deepcopy(data)
    path = _node(tampered, 0)["edge"]["segments"][0]["path"]
    path[-2] = list(_colliding_config(world, example.start, path[-2], random.Random(1)))
    _node(tampered, 1)["edge"]["segments"][0]["path"][0][2] += 0.05
    _node(tampered, 2)["state"]["joints"][0] += 0.1
    policy = policy_from_plain(tampered)
    one = validate_policy(policy, jobs=1)
    assert len(one.errors) == 2 and "collision" in one.errors[0] and "gap" in one.errors[1]
    release = threading.Event()
    other = threading.Thread(target=release.wait, daemon=True)
    if start == "spawn":
        other.start()
    try:
        assert validate_policy(policy, jobs=3) == one
        assert validate_policy(policy_from_plain(data), jobs=2) == _validate(data)
    finally:
        release.set()


def test_a_scene_that_does_not_load_fails_alike_in_processes(refined, every_edge_in_parallel):
    from workers.replay import SceneLoadError

    data, _, _ = refined
    broken = copy.deepcopy(data)
    broken["scene"]["robot"]["urdf"]["path"] = "no_such_robot/robot.urdf"
    with pytest.raises(SceneLoadError, match="no_such_robot"):
        validate_policy(policy_from_plain(broken), jobs=2)


def test_time_limit_holds_in_processes(refined, every_edge_in_parallel):
    data, _, _ = refined
    report = validate_policy(policy_from_plain(data), jobs=2, max_time=0.0)
    assert not report.valid and report.covered_probability == 0.0
    assert report.errors and all("ran out of time" in e for e in report.errors)
