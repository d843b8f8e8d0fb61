"""The free-space certificate against PyBullet, the oracle it must never contradict: a state it
proves free is one the collision checker finds free, for a bolted and a mobile Panda, empty or
holding a box, with bodies ignored; its forward kinematics against ``getLinkState``; its sphere
covers against the hulls PyBullet collides (found by ray casts); and motions and plans that
come out the same with and without it, for fewer PyBullet checks."""

from __future__ import annotations

import math
import random

import numpy as np
import pybullet as p
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.concrete_state import HeldObject, Pose
from workers import free_space
from workers.collision import CollisionChecker
from workers.motion import plan_motion
from workers.motion_edges import bisection_order, motion_is_valid, segment_count
from workers.robot_spheres import robot_spheres
from workers.self_pair_tables import FREE, UNKNOWN
from workers.sphere_cover import capsule_cover, link_cover
from workers.world import attach, ee_pose, grasp_from_poses, set_config

FINE = 0.01


@pytest.fixture(autouse=True)
def warm(monkeypatch):
    """The process has offered enough states: ``certify`` is the certificate's at once."""
    monkeypatch.setattr(free_space, "_offered", [free_space.WARM_UP])


def _random_configs(world, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    limits = np.array(world.robot.limits)
    return rng.uniform(limits[:, 0], limits[:, 1], size=(count, len(limits)))


def _near_contact(checker: CollisionChecker, count: int, seed: int) -> np.ndarray:
    """States within a few millimetres of a collision: on lines from a free configuration to a
    colliding one, around the first colliding state at the fine resolution."""
    world = checker.world
    configs = _random_configs(world, 4 * count, seed)
    colliding = np.array([checker(q) for q in configs])
    free, hit = configs[~colliding], configs[colliding]
    states = []
    for a, b in zip(free, hit):
        n = segment_count(a, b, (FINE,) * len(a))
        first = next(k for k in range(1, n + 1) if checker(a + (k / n) * (b - a)))
        for k in range(max(1, first - 3), first + 1):
            for t in (0.0, 0.25, 0.5, 0.75):
                states.append(a + ((k - t) / n) * (b - a))
        if len(states) >= count:
            break
    return np.array(states[:count])


def _pybullet_frame(body: int, link: int, cid: int) -> np.ndarray:
    """The 4x4 URDF frame PyBullet gives ``link`` now (its base frame for -1: the inertial pose
    ``getBasePositionAndOrientation`` reports, times the inverse inertial offset)."""
    if link == -1:
        pos, orn = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        inertial = p.getDynamicsInfo(body, -1, physicsClientId=cid)[3:5]
        pos, orn = p.multiplyTransforms(pos, orn, *p.invertTransform(*inertial))
    else:
        pos, orn = p.getLinkState(body, link, computeForwardKinematics=1,
                                  physicsClientId=cid)[4:6]
    frame = np.eye(4)
    frame[:3, :3] = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
    frame[:3, 3] = pos
    return frame


def _assert_frames_are_pybullets(body: int, cid: int, frames: np.ndarray, links) -> None:
    """Each of ``links`` at ``frames[link + 1]`` (one configuration, already set in PyBullet)."""
    for link in links:
        expected = _pybullet_frame(body, link, cid)
        assert np.abs(frames[link + 1, :3, 3] - expected[:3, 3]).max() < 1e-5, link
        assert np.abs(frames[link + 1, :3, :3] - expected[:3, :3]).max() < 1e-5, link


def _assert_sound(checker: CollisionChecker, states: np.ndarray, least: float) -> None:
    """No state the certificate proves free collides; and it proves at least ``least`` of the
    free ones (it is worth having)."""
    proved = checker.certificate(states)
    colliding = np.array([checker(q) for q in states])
    wrong = states[proved & colliding]
    assert len(wrong) == 0, f"{len(wrong)} colliding states proved free, e.g. {wrong[0].tolist()}"
    free = ~colliding
    assert free.any()
    assert proved[free].mean() >= least, proved[free].mean()


def test_a_bolted_panda_in_clutter(table_world):
    checker = CollisionChecker(table_world)
    _assert_sound(checker, _random_configs(table_world, 1500, 1), least=0.6)
    near = _near_contact(checker, 1500, 2)
    _assert_sound(checker, near, least=0.0)


def test_tables_judged_on_demand_are_sound_too(monkeypatch):
    """Without the tables judged beforehand, a fresh world judges its cells as states come."""
    import workers.self_pair_tables as tables
    from tests.workers.worlds import world_of
    from workers.scenes import cluttered_table

    monkeypatch.setattr(tables, "_shipped", [{}])
    for world in world_of(cluttered_table(0)):
        checker = CollisionChecker(world)
        _assert_sound(checker, _random_configs(world, 800, 15), least=0.6)
        _assert_sound(checker, _near_contact(checker, 800, 16), least=0.0)
        assert all((t.cells != UNKNOWN).any() for t in robot_spheres(world).tables)


def test_a_panda_on_its_mobile_base(mobile_world):
    """State by state, the platform resting on the floor (touching it) keeps every state
    unproved; along an arm motion from a valid state, the base still, it does not."""
    checker = CollisionChecker(mobile_world)
    _assert_sound(checker, _random_configs(mobile_world, 1000, 3), least=0.0)
    _assert_sound(checker, _near_contact(checker, 1000, 4), least=0.0)
    configs = _random_configs(mobile_world, 400, 5)
    starts = [q for q in configs if not checker(q)]
    proved = free = 0
    for a, b in zip(starts, configs[::-1]):
        b = np.concatenate([a[:3], b[3:]])  # the arm moves, the base stays
        n = segment_count(a, b, (FINE,) * len(a))
        steps = list(range(1, n + 1))
        mask = checker.certify(a, b, n, steps)
        states = a + (np.array(steps) / n)[:, None] * (b - a)
        colliding = np.array([checker(q) for q in states])
        assert not (mask & colliding).any()
        proved += int(mask.sum())
        free += int((~colliding).sum())
    assert proved >= 0.3 * free, (proved, free)


@pytest.fixture
def held_box(table_world):
    """A checker holding ``box05`` 6 cm below the fingertips (it hangs into things)."""
    set_config(table_world, table_world.scene.robot.home)
    grasp = grasp_from_poses(ee_pose(table_world), Pose((0.0, 0.0, 0.0)))
    grasp = Pose((0.0, 0.0, 0.06), grasp.orientation)
    checker = CollisionChecker(table_world, HeldObject("box05", grasp))
    yield checker
    attach(table_world, None)


def test_a_held_box_against_the_scene_and_the_arm(held_box):
    world = held_box.world
    _assert_sound(held_box, _random_configs(world, 1500, 5), least=0.4)
    _assert_sound(held_box, _near_contact(held_box, 1500, 6), least=0.0)


def test_a_held_box_carrying_another(held_box):
    """``box06`` rides 8 cm above the held ``box05`` (a glass on a tray): it meets the scene and
    every link, the gripper's too."""
    world = held_box.world
    carrier = CollisionChecker(world, held_box.held, carried=[("box06", Pose((0.0, 0.0, -0.08)))])
    try:
        _assert_sound(carrier, _random_configs(world, 1500, 17), least=0.3)
        _assert_sound(carrier, _near_contact(carrier, 1500, 18), least=0.0)
    finally:
        attach(world, None)


@pytest.fixture(scope="module")
def two_cubes():
    """The bolted Panda alone with two 2 cm cubes, far from everything."""
    from common.scene import Body, Box, Scene, panda_robot
    from tests.workers.worlds import world_of

    cubes = tuple(Body(name, Box((0.01, 0.01, 0.01)), Pose((x, 0.6, 0.01)), movable=True)
                  for name, x in (("held", 0.0), ("rider", 0.1)))
    yield from world_of(Scene(cubes, panda_robot()))


def test_a_carried_body_on_the_fingers_is_never_proved_free(two_cubes):
    """Unlike the held object, what rides on it meets the gripper's links: a cube held between
    the fingertips carries one pressed into the left finger; it touches the finger alone, so
    every state collides, and none is proved free."""
    world = two_cubes
    set_config(world, world.scene.robot.home)
    ee = ee_pose(world)
    grasp = grasp_from_poses(ee, ee)
    on_finger = Pose((0.0, 0.045, 0.0))  # in the held cube's frame: the ee's, 4.5 cm sideways
    carrier = CollisionChecker(world, HeldObject("held", grasp), carried=[("rider", on_finger)])
    try:
        home = world.scene.robot.home
        assert {(c.body_a, c.link_b) for c in carrier.contacts(home)} == {
            ("rider", "panda_leftfinger")}
        states = _random_configs(world, 300, 19)
        assert all(carrier(q) for q in states)
        assert not carrier.certificate(states).any()
    finally:
        attach(world, None)


def test_ignored_bodies_are_not_obstacles(table_world):
    """Blind to the divider, the checker (and so the certificate) lets the arm through it."""
    blind = CollisionChecker(table_world, ignore=["divider"])
    states = _near_contact(blind, 800, 7)
    _assert_sound(blind, states, least=0.0)
    strict = CollisionChecker(table_world)
    through = [q for q in _random_configs(table_world, 3000, 8)
               if strict.colliding_bodies(q) == {"divider"}]
    assert through, "some random states collide with the divider alone"
    assert blind.certificate(np.array(through)).any()
    assert not strict.certificate(np.array(through)).any()


def test_a_flying_box_has_no_certificate(uav_world):
    assert CollisionChecker(uav_world).certify is None


def test_link_frames_are_pybullets(table_world, mobile_world):
    for world in (table_world, mobile_world):
        robot = robot_spheres(world)
        configs = _random_configs(world, 25, 9)
        frames = robot.frames(configs)
        body, cid = world.robot.body, world.client
        for q, frame in zip(configs, frames):
            set_config(world, q)
            _assert_frames_are_pybullets(body, cid, frame,
                                         range(p.getNumJoints(body, physicsClientId=cid)))


def test_link_covers_hold_every_surface_point_pybullet_finds(table_world):
    """Rays cast at each link from all around hit its collision hull; every hit lies at least
    2 mm inside the link's sphere cover (moved by PyBullet's own link frame): PyBullet grows a
    hull by a 1 mm margin, which a ray may not see, and 1 mm is left for noise."""
    body, cid = table_world.robot.body, table_world.client
    rng = np.random.default_rng(10)
    for q in _random_configs(table_world, 3, 11):
        set_config(table_world, q)
        for link in range(-1, p.getNumJoints(body, physicsClientId=cid)):
            cover = link_cover(body, link, cid)
            if not len(cover):
                continue
            frame = _pybullet_frame(body, link, cid)
            centers = cover.centers @ frame[:3, :3].T + frame[:3, 3]
            middle = centers.mean(axis=0)
            directions = rng.normal(size=(200, 3))
            directions /= np.linalg.norm(directions, axis=1)[:, None]
            starts = middle + 0.6 * directions
            hits = 0
            for hit in p.rayTestBatch(starts.tolist(), [middle.tolist()] * 200,
                                      physicsClientId=cid):
                if hit[0] == body and hit[1] == link:
                    hits += 1
                    gap = np.linalg.norm(centers - np.asarray(hit[3]), axis=1) - cover.radii
                    assert gap.min() <= -0.002, (link, gap.min())
            assert hits > 20, (link, hits)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(*[st.floats(-0.3, 0.3)] * 3), min_size=1, max_size=30),
       st.integers(0, 2**31))
def test_a_capsule_cover_holds_the_hull_of_its_points(points, seed):
    """Points anywhere in the convex hull (random convex combinations) are inside the cover."""
    cloud = np.array(points)
    cover = capsule_cover(cloud, pad=0.0)
    rng = np.random.default_rng(seed)
    weights = rng.dirichlet(np.ones(len(cloud)), size=50)
    inside = np.vstack([cloud, weights @ cloud])
    gap = np.linalg.norm(inside[:, None] - cover.centers[None], axis=-1) - cover.radii
    assert (gap.min(axis=1) <= 1e-9).all()


def test_the_wrist_pairs_are_judged_by_a_table_and_a_folded_wrist_is_not_proved(table_world):
    """``panda_link5`` and ``panda_link7`` are a table's pair; with joint 6 at its lower limit
    they penetrate (PyBullet says so), and the certificate proves no such state."""
    robot = robot_spheres(table_world)
    pairs = {pair for table in robot.tables for pair in table.pairs}
    assert (4, 6) in pairs
    checker = CollisionChecker(table_world)
    states = _random_configs(table_world, 400, 12)
    states[:, 5] = table_world.robot.limits[5][0]
    colliding = np.array([checker(q) for q in states])
    assert colliding.mean() > 0.9
    assert not checker.certificate(states)[colliding].any()


def test_motions_and_plans_are_the_same_with_the_certificate_for_fewer_checks(table_world):
    checker = CollisionChecker(table_world)
    limits = table_world.robot.limits
    rng = random.Random(13)

    def free() -> tuple[float, ...]:
        while True:
            q = tuple(rng.uniform(lo, hi) for lo, hi in limits)
            if not checker(q):
                return q

    calls = [0]

    def counted(q):
        calls[0] += 1
        return checker.is_valid(q)

    fine = (FINE,) * len(limits)
    plain_checks = proved_checks = 0
    for _ in range(25):
        a, b = free(), free()
        calls[0] = 0
        expected = motion_is_valid(a, b, counted, fine)
        plain_checks += calls[0]
        calls[0] = 0
        assert motion_is_valid(a, b, counted, fine, certify=checker.certify) == expected
        proved_checks += calls[0]
    assert proved_checks < 0.5 * plain_checks
    for seed in range(8):
        a, b = free(), free()
        plain = plan_motion(a, b, checker.is_valid, limits, max_time=5.0, seed=seed)
        proved = plan_motion(a, b, checker.is_valid, limits, max_time=5.0, seed=seed,
                             certify=checker.certify)
        assert plain.solved and proved.path == plain.path and proved.planner == plain.planner
        assert proved.checks <= plain.checks


def test_motion_checks_use_a_certificate_only_after_their_probe():
    """A short motion never asks; a long one asks about the states after its first three, and
    checks only those the certificate leaves, in bisection order."""
    asked, checked = [], []

    def certify(a, b, n, steps):
        asked.append(list(steps))
        return np.array([k % 2 == 0 for k in steps])

    def is_valid(q):
        checked.append(round(q[0] * 100))
        return True

    assert motion_is_valid((0.0,), (0.2,), is_valid, (0.01,), certify=certify)
    assert asked == [] and len(checked) == 20
    checked.clear()
    assert motion_is_valid((0.0,), (1.0,), is_valid, (0.01,), certify=certify)
    order = bisection_order(100)
    assert asked == [order[3:]]
    assert checked == order[:3] + [k for k in order[3:] if k % 2]


def test_the_shipped_wrist_tables_are_the_panda_s_and_agree_with_pybullet(table_world):
    """The tables judged beforehand load for the Panda (nothing left to judge), and cells they
    call free are free when judged again now, on this PyBullet; a table whose key does not match
    starts empty and judges on demand."""
    import dataclasses

    robot = robot_spheres(table_world)
    rng = np.random.default_rng(14)
    for table in robot.tables:
        grid = table._grid()
        assert (grid != UNKNOWN).all(), table.columns
        free = np.argwhere(grid == FREE)
        for cell in free[rng.choice(len(free), size=min(len(free), 150), replace=False)]:
            assert table._judge(tuple(int(c) for c in cell)) == FREE, (table.columns, cell)
    first = robot.tables[0]
    widened = dataclasses.replace(first, reach=tuple(2 * r for r in first.reach), cells=None)
    assert (widened._grid() == UNKNOWN).all()


def test_the_switch_leaves_every_state_to_pybullet(table_world, monkeypatch):
    monkeypatch.setenv("STAMP_CERTIFICATE", "off")
    assert CollisionChecker(table_world).certify is None
    monkeypatch.setenv("STAMP_CERTIFICATE", "on")
    assert CollisionChecker(table_world).certify is not None


def test_a_process_warms_up_before_building_a_certificate(table_world, monkeypatch):
    """Until the process has offered WARM_UP states, certify proves none (PyBullet checks them
    all, as without it), then it is the certificate's."""
    import weakref

    monkeypatch.setattr(free_space, "_offered", [0])
    monkeypatch.setattr(free_space, "_cache", weakref.WeakKeyDictionary())
    checker = CollisionChecker(table_world)
    a, b = (0.0,) * 7, (0.0, 0.0, 0.0, -1.0, 0.0, 1.0, 0.0)
    steps = list(range(1, 101))
    offered = 0
    while offered < free_space.WARM_UP:
        assert not checker.certify(a, b, 100, steps).any()
        offered += len(steps)
    assert not free_space._cache
    assert checker.certify(a, b, 100, steps).any()
    assert free_space._cache


@pytest.mark.parametrize("urdf", ["r2d2.urdf", "husky/husky.urdf"])
def test_frames_of_robots_with_other_axes_are_pybullets(urdf):
    """R2-D2 and Husky (pybullet_data): joints about x, y and -z, a prismatic one, fixed ones,
    joint frames turned about y and z, links whose inertial frames are turned: every link frame
    against getLinkState."""
    from workers.batch_fk import ChainFK
    from workers.world import connect

    cid = connect()
    try:
        body = p.loadURDF(urdf, useFixedBase=True, physicsClientId=cid)
        moving = [j for j in range(p.getNumJoints(body, physicsClientId=cid))
                  if p.getJointInfo(body, j, physicsClientId=cid)[2] != p.JOINT_FIXED]
        fk = ChainFK(body, cid, moving)
        rng = np.random.default_rng(20)
        q = rng.uniform(-1.5, 1.5, size=(10, len(moving)))
        for row, frame in zip(q, fk.frames(q, _pybullet_frame(body, -1, cid))):
            for j, v in zip(moving, row):
                p.resetJointState(body, j, v, physicsClientId=cid)
            _assert_frames_are_pybullets(body, cid, frame,
                                         range(p.getNumJoints(body, physicsClientId=cid)))
    finally:
        p.disconnect(cid)


def test_frames_of_a_slide_along_z_and_a_turn_are_pybullets(tmp_path):
    """A lift (prismatic along its z) carrying a wrist (revolute about z), the joint frames and
    the wrist's inertial frame turned: a slide is not a turn, whatever its axis."""
    from workers.batch_fk import ChainFK
    from workers.world import connect

    box = '<collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision>'
    inertia = '<inertia ixx="1" ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/>'
    urdf = f"""<robot name="lift">
      <link name="base"><inertial><mass value="1"/>{inertia}</inertial>{box}</link>
      <link name="carriage"><inertial><mass value="1"/>{inertia}</inertial>{box}</link>
      <link name="wrist"><inertial><origin xyz="0.02 0 0.01" rpy="0.3 0.2 0.1"/>
        <mass value="1"/>{inertia}</inertial>{box}</link>
      <joint name="lift" type="prismatic"><parent link="base"/><child link="carriage"/>
        <origin xyz="0 0 0.2" rpy="0.5 0 0"/><axis xyz="0 0 1"/>
        <limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
      <joint name="turn" type="revolute"><parent link="carriage"/><child link="wrist"/>
        <origin xyz="0.1 0 0.1" rpy="0 0.4 0"/><axis xyz="0 0 1"/>
        <limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
    </robot>"""
    path = tmp_path / "lift.urdf"
    path.write_text(urdf)
    cid = connect()
    try:
        body = p.loadURDF(str(path), useFixedBase=True, physicsClientId=cid)
        fk = ChainFK(body, cid, [0, 1])
        q = np.random.default_rng(22).uniform(-0.8, 0.8, size=(6, 2))
        for row, frame in zip(q, fk.frames(q, _pybullet_frame(body, -1, cid))):
            for j, v in enumerate(row):
                p.resetJointState(body, j, v, physicsClientId=cid)
            _assert_frames_are_pybullets(body, cid, frame, (0, 1))
    finally:
        p.disconnect(cid)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.2, 0.2), st.floats(-0.2, 0.2), st.floats(-0.2, 0.2),
                          st.floats(0.001, 0.1)), min_size=1, max_size=12))
def test_a_ball_holds_every_sphere_it_is_around(spheres):
    from workers.robot_spheres import ball_around
    from workers.sphere_cover import Spheres

    data = np.array(spheres)
    center, radius = ball_around(Spheres(data[:, :3], data[:, 3]))
    assert (np.linalg.norm(data[:, :3] - center, axis=1) + data[:, 3] <= radius + 1e-12).all()


@pytest.mark.parametrize("aspect", [1.0, 1.5, 2.0, 3.0, 7.0, 40.0])
def test_a_box_of_any_aspect_is_covered_whole_and_a_rod_thinly(aspect):
    """A box's hull (random points inside it) lies in its cover, whatever its proportions and
    direction; and the cover of a rod is about as thin as the rod."""
    rng = np.random.default_rng(int(aspect * 10))
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    side = np.cross(axis, (0.0, 0.0, 1.0) if abs(axis[2]) < 0.9 else (1.0, 0.0, 0.0))
    side /= np.linalg.norm(side)
    third = np.cross(axis, side)
    half = np.array([0.05 * aspect, 0.05, 0.05])
    corners = np.array([[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)]) * half
    basis = np.stack([axis, side, third])
    cover = capsule_cover(corners @ basis, pad=0.0)
    inside = rng.uniform(-1, 1, size=(400, 3)) * half @ basis
    gap = np.linalg.norm(inside[:, None] - cover.centers[None], axis=-1) - cover.radii
    assert (gap.min(axis=1) <= 1e-9).all()
    if 3.0 <= aspect <= 10.0:  # a rod, along its axis: spheres not much wider than the rod
        assert cover.radii.max() <= 1.2 * np.linalg.norm(half[1:]), cover.radii.max()


@pytest.mark.parametrize("shape", ["sphere", "box", "cylinder", "capsule"])
def test_primitive_covers_hold_what_rays_hit(shape):
    """A primitive body's cover (in its frame) holds every point a ray hits on it, 2 mm in."""
    from workers.sphere_cover import body_cover
    from workers.world import connect

    cid = connect()
    try:
        kinds = {"sphere": dict(shapeType=p.GEOM_SPHERE, radius=0.07),
                 "box": dict(shapeType=p.GEOM_BOX, halfExtents=[0.12, 0.04, 0.02]),
                 "cylinder": dict(shapeType=p.GEOM_CYLINDER, radius=0.03, height=0.2),
                 "capsule": dict(shapeType=p.GEOM_CAPSULE, radius=0.03, height=0.2)}
        collision = p.createCollisionShape(physicsClientId=cid, **kinds[shape])
        pos, orn = (0.3, -0.2, 0.5), p.getQuaternionFromEuler((0.4, -0.7, 1.1))
        body = p.createMultiBody(0.0, collision, -1, pos, orn, physicsClientId=cid)
        cover = body_cover(body, cid)
        rotation = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
        centers = cover.centers @ rotation.T + np.asarray(pos)
        directions = np.random.default_rng(21).normal(size=(300, 3))
        directions /= np.linalg.norm(directions, axis=1)[:, None]
        hits = [h[3] for h in p.rayTestBatch((np.asarray(pos) + 0.5 * directions).tolist(),
                                             [list(pos)] * 300, physicsClientId=cid)
                if h[0] == body]
        assert len(hits) > 250
        gap = np.linalg.norm(np.asarray(hits)[:, None] - centers[None], axis=-1) - cover.radii
        assert (gap.min(axis=1) <= -0.002).all()
    finally:
        p.disconnect(cid)


def test_a_table_finds_the_cell_of_a_state_at_its_edges(table_world):
    """Cells are CELL_WIDTH wide from the lower limit; the upper limit falls in the last cell;
    beyond the limits there is no cell (PyBullet judges)."""
    import dataclasses

    from workers.self_pair_tables import BLOCKED, CELL_WIDTH

    table = next(t for t in robot_spheres(table_world).tables if len(t.columns) == 1)
    column, (lo, hi) = table.columns[0], table.limits[0]
    grid = np.full(math.ceil((hi - lo) / CELL_WIDTH), BLOCKED, dtype=np.int8)
    grid[0] = grid[-1] = grid[3] = FREE
    mine = dataclasses.replace(table, cells=grid)
    values = [lo, lo + 0.999 * CELL_WIDTH, lo + 3.5 * CELL_WIDTH, lo + 4.01 * CELL_WIDTH, hi,
              hi - 1e-9, lo - 1e-6, hi + 1e-6]
    q = np.zeros((len(values), 7))
    q[:, column] = values
    assert mine.free(q).tolist() == [True, True, True, False, True, True, False, False]


def test_the_shipped_tables_are_what_judging_them_now_gives(tmp_path, monkeypatch):
    """``python -m workers.self_pair_tables`` run now writes what the repository holds."""
    import workers.self_pair_tables as tables
    from common.scene import panda_robot

    shipped = dict(np.load(tables.SHIPPED))
    monkeypatch.setattr(tables, "SHIPPED", tmp_path / "tables.npz")
    monkeypatch.setattr(tables, "_shipped", [{}])
    written = tables.write_shipped([panda_robot(), panda_robot(mobile=True)])
    fresh = dict(np.load(tmp_path / "tables.npz"))
    assert set(fresh) == set(shipped) == set(written)
    for key in fresh:
        assert (fresh[key] == shipped[key]).all(), key


def test_only_urdf_arms_bolted_or_mobile_have_spheres():
    from common.scene import Box, RobotSpec, Urdf, panda_robot, uav_robot
    from workers.robot_spheres import supported

    assert supported(panda_robot()) and supported(panda_robot(mobile=True))
    assert not supported(uav_robot())
    assert not supported(RobotSpec(name="box", kind="fixed", shape=Box((0.1, 0.1, 0.1))))
    flying_urdf = RobotSpec(name="drone", kind="flying", urdf=Urdf("r2d2.urdf"),
                            base_limits=((-1, 1), (-1, 1), (0, 1), (-3, 3)))
    assert not supported(flying_urdf)
