"""A mobile Panda drives between two tables, round a wall, with its arm tucked
(``workers.manip.drive``); ``stamp validate`` replays the drive. Also: a mobile Panda's base pose
is ``panda_link0``'s URDF frame in the refiners' and the validator's worlds, and the validator
checks a held object against the platform.

The scene (every number below is derived from it): the base at height :data:`BASE_Z` = 0.3 on
the default platform (half extents 0.3 x 0.25 x 0.15, centred under the arm, its top 1 mm below
the base); ``table_a`` and ``table_b`` (half extents 0.25 x 0.5 x 0.2) centred at x = -1.5 and
x = 1.5, their near faces at x = -1.25 and 1.25; between them a wall 1.5 m high across
y in [-0.7, 0.7], x in [-0.05, 0.05]. The robot starts at (-0.85, 0, yaw 3.0), its platform
(turned 0.14 rad from the x axis: it reaches 0.3 cos 0.14 + 0.25 sin 0.14 = 0.332 along x)
7 cm from ``table_a``, and drives to (0.85, 0, yaw -3.0) on the other side of the wall.
"""

from __future__ import annotations

import json
import math
import random
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pybullet as p
import pytest

from common.concrete_state import ConcreteState, HeldObject, Pose
from common.policy_file import (
    PolicyEdge,
    PolicyFile,
    PolicyNode,
    PolicyOutcome,
    write_policy,
)
from common.problem import Goal
from common.refinement import ActionRef, Effect, Segment
from common.scene import PANDA_TUCK, Body, Box, Scene, panda_robot, yaw_quaternion
from common.straight_motion import angle_delta, deltas, lerp
from tests.workers.worlds import world_of
from workers.collision import CollisionChecker
from workers.manip.arm import Arm
from workers.manip.drive import drive
from workers.refiner import RefineContext
from workers.replay import load_replay_world
from workers.validate import validate_policy
from workers.world import build_world, connect, ee_pose, grasp_from_poses, set_config

REPO = Path(__file__).resolve().parents[2]
BASE_Z = 0.3
PLATFORM_HALF = (0.3, 0.25, 0.15)
WALL_HALF = (0.05, 0.7)
START = (-0.85, 0.0, 3.0)
GOAL = (0.85, 0.0, -3.0)
SHORT_TURN = 2 * math.pi - 6.0
"""From yaw 3.0 to yaw -3.0 the shorter way, through pi: 0.283 rad (not 6)."""
SEEDS = range(6)
LINK0_INERTIAL_Z = 0.05
"""``panda_link0``'s ``<inertial><origin xyz="0 0 0.05"/>`` in pybullet_data's panda.urdf."""
JOINT1_Z = 0.333
"""``panda_joint1``'s origin above ``panda_link0`` (the URDF): where ``panda_link1``'s frame is,
whatever the joint angle."""


def _robot(start=START, base_limits=((-1.6, 1.6), (-1.6, 1.6), (-math.pi, math.pi))):
    x, y, yaw = start
    return panda_robot(Pose((x, y, BASE_Z), yaw_quaternion(yaw)), mobile=True,
                       base_limits=base_limits, platform_half_extents=PLATFORM_HALF)


def _tables_and_wall() -> tuple[Body, ...]:
    return (Body("table_a", Box((0.25, 0.5, 0.2)), Pose((-1.5, 0.0, 0.2))),
            Body("table_b", Box((0.25, 0.5, 0.2)), Pose((1.5, 0.0, 0.2))),
            Body("wall", Box((WALL_HALF[0], WALL_HALF[1], 0.75)), Pose((0.0, 0.0, 0.75))))


PLANK = Body("plank", Box((0.02, 0.6, 0.02)), Pose((0.0, -1.4, 0.02)), movable=True)
"""A 1.2 m plank lying out of the way, for a drive holding it across the gripper."""


def _scene() -> Scene:
    return Scene(_tables_and_wall() + (PLANK,), _robot())


@pytest.fixture(scope="module")
def world():
    yield from world_of(_scene())


def _context(motion_time: float = 2.0, total: float = 10.0) -> RefineContext:
    return RefineContext(time.perf_counter() + total, 0, motion_time)


def _start(world, joints=None, held=None) -> ConcreteState:
    spec = world.scene.robot
    q = START + tuple(spec.home if joints is None else joints)
    objects = {} if held is not None else {PLANK.name: PLANK.pose}
    return ConcreteState.make(spec.config_from_vector(q), objects, held)


@pytest.fixture(scope="module")
def drives(world):
    """One drive START -> GOAL from home per seed."""
    arm = Arm.of(world)
    out = {}
    for seed in SEEDS:
        path = drive(arm, _start(world), GOAL, random.Random(seed), _context())
        assert not isinstance(path, str), (seed, path)
        out[seed] = path
    return out


def _states(path, step=(0.005, 0.005, 0.01)):
    """The base states of ``path`` at the validator's steps, worked out here (the yaw the
    shorter way)."""
    for a, b in zip(path, path[1:]):
        d = deltas(a[:3], b[:3], (2,))
        n = max(1, math.ceil(max(abs(v) / s for v, s in zip(d, step))))
        for k in range(n + 1):
            yield tuple(lerp(a[:3], d, k / n, (2,)))


def _rectangle_gap(base, box_centre, box_half) -> float:
    """Separating-axis lower bound on the distance in the plane between the platform at
    ``base`` (x, y, yaw) and an axis-aligned rectangle; negative when they overlap."""
    x, y, yaw = base
    c, s = math.cos(yaw), math.sin(yaw)
    hx, hy = PLATFORM_HALF[:2]
    corners = [(x + c * u - s * v, y + s * u + c * v) for u in (-hx, hx) for v in (-hy, hy)]
    bx, by = box_centre
    ex, ey = box_half
    box = [(bx + u, by + v) for u in (-ex, ex) for v in (-ey, ey)]
    gap = -math.inf
    for axis in ((1.0, 0.0), (0.0, 1.0), (c, s), (-s, c)):
        a = [px * axis[0] + py * axis[1] for px, py in corners]
        b = [px * axis[0] + py * axis[1] for px, py in box]
        gap = max(gap, min(b) - max(a), min(a) - max(b))
    return gap


def _turn(path) -> float:
    """Yaw travelled along ``path``: the sum of each motion's shorter turn."""
    return sum(abs(angle_delta(a[2], b[2])) for a, b in zip(path, path[1:]))


def _policy(scene: Scene, path, held: HeldObject | None = None) -> PolicyFile:
    """n0 --drive--> n1 (a goal leaf): one segment through ``path``."""
    spec = scene.robot
    objects = {b.name: b.pose for b in scene.bodies
               if b.movable and (held is None or b.name != held.name)}

    def state(q):
        return ConcreteState.make(spec.config_from_vector(tuple(q)), objects, held)

    edge = PolicyEdge(ActionRef("drive", ("table_a", "table_b")), True, (),
                      (Segment(tuple(tuple(q) for q in path), held),),
                      (PolicyOutcome("ok", 1.0, Effect(), 1),))
    nodes = (PolicyNode(0, state(path[0]), None, None, edge),
             PolicyNode(1, state(path[-1]), None, "goal"))
    return PolicyFile(scene, Goal(), 0, nodes)


# -- the drive --------------------------------------------------------------------------------


def test_the_tucked_arm_stays_over_the_platform():
    """At the tuck every arm link's box, in the validator's world at yaw 0, lies within the
    platform's footprint: the robot's footprint is the platform's (what the wall checks below
    rely on)."""
    world = load_replay_world(Scene((), _robot((0.0, 0.0, 0.0))))
    try:
        world.set_config((0.0, 0.0, 0.0) + PANDA_TUCK)
        for link in range(-1, p.getNumJoints(world.robot, physicsClientId=world.client)):
            low, high = p.getAABB(world.robot, link, physicsClientId=world.client)
            assert -PLATFORM_HALF[0] <= low[0] and high[0] <= PLATFORM_HALF[0], link
            assert -PLATFORM_HALF[1] <= low[1] and high[1] <= PLATFORM_HALF[1], link
            assert low[2] >= BASE_Z - 0.005, link  # nothing below the platform's top
    finally:
        world.close()


def test_the_drive_tucks_the_arm_then_moves_only_the_base(world, drives):
    home = START + world.scene.robot.home
    for seed, path in drives.items():
        assert path[0] == pytest.approx(home, abs=1e-9)
        assert path[1] == pytest.approx(START + PANDA_TUCK, abs=1e-9)  # the base still
        assert all(tuple(q[3:]) == PANDA_TUCK for q in path[1:]), seed
        assert path[-1] == pytest.approx(GOAL + PANDA_TUCK, abs=1e-9)
        assert all(-math.pi <= q[2] <= math.pi for q in path)


def test_the_drive_goes_round_the_wall_clear_of_it_and_of_the_tables(drives):
    """Checked by hand: the platform's rectangle at every state (at the validator's steps)
    against the wall's and the tables' rectangles (all taller than the platform, the wall
    taller than the tucked arm)."""
    for seed, path in drives.items():
        states = list(_states(path))
        assert min(_rectangle_gap(b, (0.0, 0.0), WALL_HALF) for b in states) > -1e-3, seed
        for x in (-1.5, 1.5):
            assert min(_rectangle_gap(b, (x, 0.0), (0.25, 0.5)) for b in states) > -1e-3
        # It crossed x = 0 beyond the wall's end, more than the platform's half width out.
        crossing = [b for b in states if abs(b[0]) < 0.01]
        assert crossing and all(abs(b[1]) > WALL_HALF[1] + PLATFORM_HALF[1] for b in crossing)


def test_every_drive_is_valid_for_the_validator(drives):
    scene = _scene()
    for seed, path in drives.items():
        report = validate_policy(_policy(scene, path))
        assert report.valid and report.covered_probability == 1.0, (seed, report.errors)


def test_the_yaw_turns_the_short_way_through_pi(world, drives):
    """From 3.0 to -3.0 the base turns 0.283 rad through pi, never 6 rad through 0: in a
    straight drive exactly; round the wall (the planner's random tree vertices, their yaws
    spread evenly where that stays clear) exactly in half the drives at least, and in the
    others with a few tenths of a radian more where a motion passes close to a corner (measured:
    0.72 to 1.08 rad), the yaw always within 0.65 rad of pi."""
    straight = drive(Arm.of(world), _start(world), (-0.85, 0.3, -3.0), random.Random(0),
                     _context())
    assert not isinstance(straight, str), straight
    assert len(straight) == 3 and _turn(straight) == pytest.approx(SHORT_TURN)
    turns = [_turn(path) for path in drives.values()]
    assert all(t < 1.5 for t in turns), turns
    assert sum(t == pytest.approx(SHORT_TURN, abs=1e-6) for t in turns) >= len(turns) / 2, turns
    for path in drives.values():
        assert all(abs(b[2]) > 2.5 for b in _states(path))


def test_a_goal_inside_a_table_or_the_wall_is_refused_with_its_name(world):
    arm = Arm.of(world)
    for goal, body in (((1.5, 0.0, 0.0), "table_b"), ((0.0, 0.3, 1.0), "wall")):
        why = drive(arm, _start(world), goal, random.Random(0), _context())
        assert isinstance(why, str) and "is in collision with" in why and body in why, why


def test_a_goal_outside_the_base_limits_is_refused(world):
    why = drive(Arm.of(world), _start(world), (2.0, 0.0, 0.0), random.Random(0), _context())
    assert why == ("the base goal (2.000, 0.000, 0.000) is outside the base limits "
                   "(x in [-1.6, 1.6])")


def test_a_yaw_beyond_pi_is_taken_modulo_a_turn(world):
    path = drive(Arm.of(world), _start(world), (-0.85, 0.3, -3.0 + 2 * math.pi),
                 random.Random(0), _context())
    assert not isinstance(path, str) and path[-1][2] == pytest.approx(-3.0)


def test_a_goal_behind_a_wall_across_the_room_has_no_path_in_time():
    barrier = Body("barrier", Box((0.05, 2.5, 0.75)), Pose((0.0, 0.0, 0.75)))
    for w in world_of(Scene((barrier,), _robot())):
        start = ConcreteState.make(w.scene.robot.home_config())
        t0 = time.perf_counter()
        why = drive(Arm.of(w), start, GOAL, random.Random(0), _context(motion_time=0.3))
        assert isinstance(why, str) and why.startswith("no base path to (0.850, 0.000, -3.000)")
        assert "within 0.3 s (timeout)" in why and time.perf_counter() - t0 < 2.0


def test_a_held_plank_is_carried_and_checked(world):
    """The robot holds the 1.2 m plank across the gripper at the tuck, along the base's y
    axis. Beside the wall's end (base at y = 1.15, the platform clear of the wall from
    y = 0.86) the plank reaches down to y = 0.55, 15 cm into the wall: refused, though the
    robot alone stands there. A short drive holding it is valid for the validator, which also
    checks the plank against the platform."""
    arm = Arm.of(world)
    spec = world.scene.robot
    q = START + PANDA_TUCK
    set_config(world, q)
    ee = ee_pose(world)
    below = Pose((ee.position[0], ee.position[1], ee.position[2] - 0.05), yaw_quaternion(START[2]))
    held = HeldObject(PLANK.name, grasp_from_poses(ee, below))
    state = ConcreteState.make(spec.config_from_vector(q), {}, held)
    # Where the gripper is over x = 0: 0.17 m ahead of the base, which faces -x.
    beside = (0.17, 1.15, -3.0)
    alone = drive(arm, _start(world, PANDA_TUCK), beside, random.Random(0), _context())
    assert not isinstance(alone, str), alone
    why = drive(arm, state, beside, random.Random(0), _context())
    assert isinstance(why, str) and why.endswith("is in collision with wall"), why
    path = drive(arm, state, (-0.85, 0.3, -3.0), random.Random(0), _context())
    assert not isinstance(path, str), path
    assert len(path) == 2  # already tucked: the drive alone
    report = validate_policy(_policy(_scene(), path, held))
    assert report.valid, report.errors


# -- stamp validate on a drive ------------------------------------------------------------------


def _validate_cli(path: Path) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cli", "validate", str(path)], cwd=REPO,
                          capture_output=True, text=True, timeout=120)


def test_stamp_validate_accepts_a_drive_and_refuses_it_through_the_wall(drives, tmp_path):
    path = drives[0]
    good = tmp_path / "drive.json"
    write_policy(_policy(_scene(), path), good)
    run = _validate_cli(good)
    assert run.returncode == 0, run.stdout + run.stderr
    assert "valid                true" in run.stdout
    data = json.loads(good.read_text())
    waypoints = data["nodes"][0]["edge"]["segments"][0]["path"]
    k = 2  # the first waypoint after the tuck that the planner placed (not the start, not the goal)
    assert 2 <= k < len(waypoints) - 1
    waypoints[k][0], waypoints[k][1] = 0.0, 0.0  # the wall's centre
    bad = tmp_path / "through_the_wall.json"
    bad.write_text(json.dumps(data))
    run = _validate_cli(bad)
    assert run.returncode == 1, run.stdout + run.stderr
    assert "valid                false" in run.stdout and "penetrates wall" in run.stdout


# -- the base frame -----------------------------------------------------------------------------


@contextmanager
def _both_worlds(scene: Scene):
    """[(name, client, robot body, platform body, set_config)] of the refiners' world and of
    the validator's world of ``scene``."""
    client = connect()
    replay = load_replay_world(scene)
    try:
        refiners = build_world(scene, client)
        yield [("refiners", client, refiners.robot.body, refiners.robot.platform,
                lambda q: set_config(refiners, q)),
               ("validator", replay.client, replay.robot, replay.platform, replay.set_config)]
    finally:
        p.disconnect(client)
        replay.close()


@pytest.mark.parametrize("base", [(0.4, -0.2, 2.5), (-1.0, 0.7, -3.1), (0.0, 0.0, 0.0)])
def test_the_base_pose_is_link0s_urdf_frame_with_the_platform_under_it(base):
    """At base (x, y, yaw): PyBullet's base (link0's inertial frame) is 5 cm above the URDF
    frame, (x, y, 0.35); link1's frame is joint1's origin, 0.333 above link0's frame, at
    (x, y, 0.633); the platform's centre is 0.151 below (its top at 0.299, 1 mm below link0's
    frame) and link0's collision mesh reaches 3.2e-5 below its frame (the lowest vertex of
    link0.obj): they are 0.97 mm apart, which Bullet, with the mesh's 1 mm collision margin,
    reports as touching (|distance| < 1 mm). Before the fix link0 sat 5 cm lower, 4.9 cm into
    the platform (Bullet: -50.0 mm) and link1 at 0.583."""
    x, y, yaw = base
    scene = Scene((), _robot())
    q = base + PANDA_TUCK
    with _both_worlds(scene) as worlds:
        for name, cid, robot, platform, set_q in worlds:
            set_q(q)
            pos, orn = p.getBasePositionAndOrientation(robot, physicsClientId=cid)
            assert pos == pytest.approx((x, y, BASE_Z + LINK0_INERTIAL_Z), abs=1e-6), name
            assert orn == pytest.approx(yaw_quaternion(yaw), abs=1e-6) or orn == pytest.approx(
                tuple(-v for v in yaw_quaternion(yaw)), abs=1e-6), name
            link1 = p.getLinkState(robot, 0, computeForwardKinematics=True,
                                   physicsClientId=cid)[4]
            assert link1 == pytest.approx((x, y, BASE_Z + JOINT1_Z), abs=1e-6), name
            centre = p.getBasePositionAndOrientation(platform, physicsClientId=cid)[0]
            assert centre == pytest.approx((x, y, BASE_Z - 0.001 - PLATFORM_HALF[2]), abs=1e-6)
            points = p.getClosestPoints(platform, robot, 0.01, linkIndexA=-1, linkIndexB=-1,
                                        physicsClientId=cid)
            assert points and abs(min(c[8] for c in points)) < 1e-3, name


# -- a held object against the platform --------------------------------------------------------

CUBE = Body("cube", Box((0.03, 0.03, 0.03)), Pose((1.0, 1.0, 0.03)), movable=True)


def _held_over_the_platform(height: float) -> PolicyFile:
    """The mobile Panda at base (0, 0, 0), its arm at home, holds a 6 cm cube whose grasp puts
    it 0.22 m ahead of the base, its centre ``height`` above the platform's top (z = 0.299);
    the first joint turns from -0.4 to 0.4 rad, sweeping the cube round the base's axis over
    the platform (0.2 to 0.22 m ahead, up to 0.09 m aside: inside its 0.3 x 0.25 half
    extents, clear of link0, which reaches 0.07 m ahead and 0.1 m aside)."""
    scene = Scene((CUBE,), _robot((0.0, 0.0, 0.0)))
    spec = scene.robot
    home = (0.0, 0.0, 0.0) + spec.home
    for w in world_of(scene):
        set_config(w, home)
        grasp = grasp_from_poses(ee_pose(w), Pose((0.22, 0.0, BASE_Z - 0.001 + height)))
    held = HeldObject(CUBE.name, grasp)
    start, end = list(home), list(home)
    start[3], end[3] = -0.4, 0.4
    return _policy(scene, [tuple(start), tuple(end)], held)


def test_the_validator_refuses_a_held_object_through_the_platform():
    inside = validate_policy(_held_over_the_platform(-0.05))  # the cube's bottom 8 cm inside
    assert not inside.valid
    (error,) = inside.errors
    assert "collision: cube penetrates robot/platform by" in error, error
    above = validate_policy(_held_over_the_platform(0.04))  # its bottom 1 cm above the top
    assert above.valid, above.errors


def test_the_refiners_checker_refuses_it_too():
    policy = _held_over_the_platform(-0.05)
    root = policy.nodes[0]
    for w in world_of(policy.scene):
        q = policy.scene.robot.vector_from_config(root.state.robot)
        checker = CollisionChecker(w, root.state.held)
        assert checker(q)
        assert any("robot" in (c.body_a, c.body_b) and "cube" in (c.body_a, c.body_b)
                   for c in checker.contacts(q))
