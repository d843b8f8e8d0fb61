"""Inverse kinematics: reachable poses to 1 mm, clear failures otherwise."""

from __future__ import annotations

import math
import random

from common.concrete_state import Pose
from workers.collision import CollisionChecker
from workers.ik import iter_ik, pose_error, solve_ik
from workers.world import ee_pose, set_config


def test_reachable_poses_within_a_millimetre(table_world, sample_free):
    checker = CollisionChecker(table_world)
    rng = random.Random(11)
    home = table_world.scene.robot.home
    for i in range(10):
        set_config(table_world, sample_free(checker, rng))
        target = ee_pose(table_world)
        result = solve_ik(
            table_world, target, is_valid=checker.is_valid, max_time=5.0, seed=i, start=home
        )
        assert result.solved, result
        set_config(table_world, result.config)
        dp, da = pose_error(ee_pose(table_world), target)
        assert dp <= 1e-3 and da <= 1e-2
        assert result.position_error == dp or math.isclose(result.position_error, dp, abs_tol=1e-9)
        assert not checker(result.config)


def test_unreachable_pose_is_reported(table_world):
    checker = CollisionChecker(table_world)
    result = solve_ik(
        table_world, Pose((2.0, 0.0, 0.5)), is_valid=checker.is_valid, max_time=5.0, seed=0
    )
    assert result.status == "unreachable" and result.config is None
    assert result.position_error > 0.5


def test_pose_inside_an_obstacle_is_in_collision(table_world):
    checker = CollisionChecker(table_world)
    inside_divider = Pose((0.6, 0.0, 0.12), (1.0, 0.0, 0.0, 0.0))  # gripper down, in the wall
    result = solve_ik(table_world, inside_divider, is_valid=checker.is_valid, max_time=5.0, seed=0)
    assert result.status == "in_collision"


def test_iter_ik_yields_distinct_solutions(table_world):
    checker = CollisionChecker(table_world)
    target = Pose((0.45, 0.35, 0.3), (1.0, 0.0, 0.0, 0.0))
    solutions = list(
        iter_ik(
            table_world, target, is_valid=checker.is_valid, max_time=5.0, seed=1, max_attempts=10
        )
    )
    assert len(solutions) >= 2
    assert all(
        max(abs(a - b) for a, b in zip(s, t)) >= 1e-3
        for i, s in enumerate(solutions)
        for t in solutions[:i]
    )


def test_mobile_ik_keeps_the_base(mobile_world):
    checker = CollisionChecker(mobile_world)
    base = (-0.2, 0.0, 0.0)
    target = Pose((0.45, -0.35, 0.25), (1.0, 0.0, 0.0, 0.0))
    result = solve_ik(
        mobile_world, target, is_valid=checker.is_valid, max_time=5.0, seed=0, base=base
    )
    assert result.solved, result
    assert result.config[:3] == base
    set_config(mobile_world, result.config)
    assert pose_error(ee_pose(mobile_world), target)[0] <= 1e-3


def test_mobile_ik_reaches_the_same_target_whichever_way_the_base_faces(mobile_world):
    """The target 0.45 m ahead of the base and 0.1 m to its left, gripper down, with the base
    turned to 0, 90, 180 and -135 degrees and moved: the same reach relative to the base, so
    every one is solved from the home joints within a few attempts (with the Jacobian in the
    base's frame instead of the world's, every yaw but 0 diverged)."""
    from common.scene import PANDA_HOME

    checker = CollisionChecker(mobile_world, ignore=[b.name for b in mobile_world.scene.bodies])
    for yaw in (0.0, math.pi / 2, math.pi, -3 * math.pi / 4):
        c, s = math.cos(yaw), math.sin(yaw)
        base = (-1.0, 1.0, yaw)
        ahead = (base[0] + 0.45 * c - 0.1 * s, base[1] + 0.45 * s + 0.1 * c, 0.2)
        # Gripper pointing down, its x axis along the base's heading: a yaw turn of (1, 0, 0, 0).
        target = Pose(ahead, (math.cos(yaw / 2), math.sin(yaw / 2), 0.0, 0.0))
        result = solve_ik(mobile_world, target, is_valid=checker.is_valid, max_time=5.0, seed=0,
                          base=base, start=base + PANDA_HOME, max_attempts=2)
        assert result.solved, (yaw, result)
        set_config(mobile_world, result.config)
        assert pose_error(ee_pose(mobile_world), target)[0] <= 1e-3
