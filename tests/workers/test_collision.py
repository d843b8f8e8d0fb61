"""The collision checker against PyBullet's pairwise ground truth, and the cases it must catch."""

from __future__ import annotations

import itertools
import math
import random

import pybullet as p
import pytest

from common.concrete_state import HeldObject, Pose
from tests.workers.worlds import world_of
from workers.collision import PENETRATION_MARGIN, CollisionChecker
from workers.ik import solve_ik
from workers.world import BASE_LINK, attach, ee_pose, object_pose, set_config


def _checked_self_pairs(world) -> list[tuple[int, int]]:
    """Link pairs the checker must test: pairs with geometry, minus parent/child and disabled."""
    body, cid = world.robot.body, world.client
    n = p.getNumJoints(body, physicsClientId=cid)
    parent = {j: p.getJointInfo(body, j, physicsClientId=cid)[16] for j in range(n)}
    index = world.robot.link_index
    disabled = {frozenset((index[a], index[b])) for a, b in world.robot.spec.disabled_collisions}
    with_geometry = [
        link
        for link in range(BASE_LINK, n)
        if p.getCollisionShapeData(body, link, physicsClientId=cid)
    ]
    return [
        (a, b)
        for a, b in itertools.combinations(with_geometry, 2)
        if frozenset((a, b)) not in disabled and parent.get(b) != a and parent.get(a) != b
    ]


def _ground_truth(world, q, self_pairs, margin) -> bool:
    """Collision by pairwise getClosestPoints(distance=0), independent of the contact manifolds."""
    body, cid = world.robot.body, world.client
    set_config(world, q)
    for name, bid in world.bodies.items():
        for c in p.getClosestPoints(body, bid, 0.0, physicsClientId=cid):
            # The bolted base link is static, like the fixed bodies: that pair is never tested.
            if c[3] == BASE_LINK and not world.scene.body(name).movable:
                continue
            if c[8] < -margin:
                return True
    for a, b in self_pairs:
        for c in p.getClosestPoints(
            body, body, 0.0, linkIndexA=a, linkIndexB=b, physicsClientId=cid
        ):
            if c[8] < -margin:
                return True
    return False


def test_checker_agrees_with_pairwise_closest_points(table_world):
    """1,000 uniform random configurations plus 500 in short runs of small steps (the runs are
    where stale contact manifolds would show), same 1 mm margin on both sides: zero
    disagreements."""
    checker = CollisionChecker(table_world)
    self_pairs = _checked_self_pairs(table_world)
    assert len(self_pairs) > 30
    rng = random.Random(0)
    limits = table_world.robot.limits
    configs = [tuple(rng.uniform(lo, hi) for lo, hi in limits) for _ in range(1000)]
    for q in configs[:50]:
        configs += [tuple(v + 0.01 * k for v in q) for k in range(1, 11)]
    disagreements = []
    colliding = 0
    for q in configs:
        truth = _ground_truth(table_world, q, self_pairs, PENETRATION_MARGIN)
        colliding += truth
        if checker(q) != truth:
            disagreements.append(q)
    assert 100 < colliding < len(configs) - 100  # both answers well represented
    assert disagreements == []


def test_home_configuration_is_free(table_world):
    checker = CollisionChecker(table_world)
    assert not checker(table_world.scene.robot.home)
    assert checker.contacts(table_world.scene.robot.home) == []


def test_arm_folded_into_itself_is_detected(table_world):
    # Shoulder up, elbow fully bent, wrist folded back: the hand runs into link 5 / the forearm.
    folded = (0.0, 0.0, 0.0, -3.0, 0.0, 0.0, 0.0)
    checker = CollisionChecker(table_world)
    assert checker(folded)
    contacts = checker.contacts(folded)
    assert contacts and all(c.body_a == c.body_b == "robot" for c in contacts)


def test_reaching_into_the_table_is_detected(table_world):
    checker = CollisionChecker(table_world)
    down = (0.0, 1.8, 0.0, -0.1, 0.0, 1.8, 0.0)  # arm stretched forward and down
    assert checker(down)
    assert checker.colliding_bodies(down) == {"table", "divider"}


def _restore(world, name, pose):
    attach(world, None)
    p.resetBasePositionAndOrientation(
        world.bodies[name], pose.position, pose.orientation, physicsClientId=world.client
    )


def test_held_object_moves_with_the_gripper(table_world):
    name = "box00"
    grasp = Pose((0.0, 0.0, 0.03))
    start_pose = object_pose(table_world, name)
    checker = CollisionChecker(table_world, HeldObject(name, grasp))
    try:
        for q in (table_world.scene.robot.home, (0.8, -0.3, 0.2, -2.0, 0.1, 1.9, 0.0)):
            checker(q)
            ee = ee_pose(table_world)
            expected, _ = p.multiplyTransforms(
                ee.position, ee.orientation, grasp.position, grasp.orientation
            )
            assert math.dist(object_pose(table_world, name).position, expected) < 1e-6
        assert math.dist(object_pose(table_world, name).position, start_pose.position) > 0.1
    finally:
        _restore(table_world, name, start_pose)


def _above_divider(world):
    """A configuration with the gripper pointing down 6 cm above the divider's top."""
    target = Pose((0.6, 0.0, 0.36), (1.0, 0.0, 0.0, 0.0))
    result = solve_ik(
        world, target, is_valid=CollisionChecker(world).is_valid, max_time=5.0, seed=0
    )
    assert result.solved
    return result.config


def test_held_object_collisions_are_detected(table_world):
    # The bare gripper above the divider is free; holding a box that hangs 10 cm below the
    # fingertips in the same configuration pushes the box into the divider.
    q = _above_divider(table_world)
    assert not CollisionChecker(table_world)(q)
    name = "box01"
    start_pose = object_pose(table_world, name)
    try:
        near = CollisionChecker(table_world, HeldObject(name, Pose((0.0, 0.0, 0.0))))
        assert not near(q)  # between the fingers, touching them: not a collision
        hanging = CollisionChecker(table_world, HeldObject(name, Pose((0.0, 0.0, 0.1))))
        assert hanging(q)
        assert "divider" in hanging.colliding_bodies(q)
        assert any(name in (c.body_a, c.body_b) for c in hanging.contacts(q))
    finally:
        _restore(table_world, name, start_pose)



def test_attaching_again_changes_only_the_bodies_whose_role_changed(table_world, monkeypatch):
    """A box held hanging into the divider collides; let go (an obstacle again, left in the
    divider) it does not (obstacles are not checked against each other); held again it collides
    again. Attaching what is already attached sets no collision filter."""
    import workers.world as world_module

    q = _above_divider(table_world)
    name = "box01"
    start_pose = object_pose(table_world, name)
    hang = HeldObject(name, Pose((0.0, 0.0, 0.1)))
    try:
        assert CollisionChecker(table_world, hang)(q)
        assert not CollisionChecker(table_world)(q)
        assert CollisionChecker(table_world, hang)(q)
        calls = []
        real = p.setCollisionFilterGroupMask
        monkeypatch.setattr(world_module.p, "setCollisionFilterGroupMask",
                            lambda *a, **k: calls.append(a) or real(*a, **k))
        CollisionChecker(table_world, hang)
        assert calls == []
        attach(table_world, None)
        assert [a[0] for a in calls] == [table_world.bodies[name]]  # the one body let go
    finally:
        _restore(table_world, name, start_pose)

def test_ignored_body_is_not_an_obstacle(table_world):
    # Put box05 where the gripper is at home: a collision, unless box05 is ignored.
    name = "box05"
    start_pose = object_pose(table_world, name)
    home = table_world.scene.robot.home
    try:
        set_config(table_world, home)
        ee = ee_pose(table_world)
        p.resetBasePositionAndOrientation(
            table_world.bodies[name], ee.position, (0, 0, 0, 1), physicsClientId=table_world.client
        )
        checker = CollisionChecker(table_world)
        assert checker(home) and checker.colliding_bodies(home) == {name}
        assert not CollisionChecker(table_world, ignore=(name,))(home)
    finally:
        _restore(table_world, name, start_pose)


def test_mobile_base_collides_with_the_table(mobile_world):
    checker = CollisionChecker(mobile_world)
    home = mobile_world.scene.robot.home
    assert not checker((-0.8, 0.0, 0.0) + home)
    inside = (0.6, 0.0, 0.0) + home  # the platform where the table is
    assert checker(inside)
    assert "table" in checker.colliding_bodies(inside)


def test_uav_collides_with_the_wall_not_in_the_window(uav_world):
    checker = CollisionChecker(uav_world)
    assert not checker((-2.0, -2.0, 1.0, 0.0))
    assert checker((-1.0, 0.0, 1.0, 0.0))  # inside the wall
    assert not checker((1.0, 0.0, 1.4, 0.0))  # in the window
    assert checker((1.0, 0.0, 0.95, 0.0))  # in the window, but low: hits its sill
    assert checker((-2.0, -2.0, 0.2, 0.0)) is False  # lowest allowed altitude clears the floor


def test_urdf_bodies_from_pybullet_data_are_obstacles():
    from common.scene import Body, Scene, Sphere, Urdf, panda_robot
    from workers.world import build_world, connect

    scene = Scene(
        (
            Body("table", Urdf("table/table.urdf"), Pose((1.2, 0.0, -0.65))),
            Body("cube", Urdf("cube_small.urdf"), Pose((0.0, -0.6, 0.5)), movable=True),
            Body("ball", Sphere(0.05), Pose((0.0, 0.6, 0.5)), movable=True),
        ),
        panda_robot(),
    )
    client = connect()
    try:
        world = build_world(scene, client)
        checker = CollisionChecker(world)
        home = scene.robot.home
        assert not checker(home)
        set_config(world, home)
        hand = p.getLinkState(
            world.robot.body,
            world.robot.link_index["panda_hand"],
            computeForwardKinematics=True,
            physicsClientId=client,
        )
        p.resetBasePositionAndOrientation(
            world.bodies["cube"], hand[4], (0, 0, 0, 1), physicsClientId=client
        )  # the cube into the hand
        assert checker(home) and checker.colliding_bodies(home) == {"cube"}
        assert not CollisionChecker(world, ignore=("cube",))(home)
    finally:
        p.disconnect(client)


def test_set_state_puts_every_movable_body_where_the_state_says(table_world):
    from common.concrete_state import ConcreteState, RobotConfig
    from workers.world import set_state

    home = RobotConfig(table_world.scene.robot.home)
    moved = Pose((0.5, 0.4, 0.3))
    try:
        set_state(
            table_world,
            ConcreteState.make(
                home, {"box03": moved}, held=HeldObject("box04", Pose((0, 0, 0.02)))
            ),
        )
        assert math.dist(object_pose(table_world, "box03").position, moved.position) < 1e-9
        ee = ee_pose(table_world)
        assert math.dist(object_pose(table_world, "box04").position, ee.position) < 0.03
        # A state that does not mention them puts them back at their scene poses.
        set_state(table_world, ConcreteState.make(home))
        for name in ("box03", "box04"):
            scene_pose = table_world.scene.body(name).pose
            assert math.dist(object_pose(table_world, name).position, scene_pose.position) < 1e-9
        assert not CollisionChecker(table_world)(table_world.scene.robot.home)
    finally:
        set_state(table_world, ConcreteState.make(home))


# -- the 1 mm margin, in literal distances ---------------------------------------------------------
#
# Two boxes face to face at a hand-chosen signed ``separation`` between their faces: positive is a
# gap, negative a penetration. The module's rule (its docstring): a contact is a collision when
# its signed distance is below -1 mm, so penetrations shallower than 1 mm are touching. Every
# gap is then free, and so are penetrations of 0.5 and 0.8 mm; 1.2, 2 and 5 mm penetrations are
# collisions. The numbers are literals, not PENETRATION_MARGIN, so a margin changed to 0 or to
# 10 cm fails here. Box-box distances are exact in Bullet (to ~1e-9 m), hence the tight pair
# 0.8 / 1.2 mm around the margin.

FREE_SEPARATIONS = [0.05, 0.002, 0.0005, 0.0, -0.0005, -0.0008]
COLLIDING_SEPARATIONS = [-0.0012, -0.002, -0.005]


@pytest.fixture(scope="module")
def cube_and_wall():
    """A flying 20 cm cube robot (half extent 0.1) and a wall whose near face is at x = 0.9 (a
    box of half extent 0.1 centred at x = 1.0): at configuration x the cube's front face is at
    x + 0.1, so the separation s is at x = 0.8 - s."""
    from common.scene import Body, Box, RobotSpec, Scene

    wall = Body("wall", Box((0.1, 0.5, 0.5)), Pose((1.0, 0.0, 1.0)))
    cube = RobotSpec(name="cube", kind="flying", base_pose=Pose((0.0, 0.0, 1.0)),
                     shape=Box((0.1, 0.1, 0.1)), self_collision=False,
                     base_limits=((-5.0, 5.0), (-5.0, 5.0), (0.1, 3.0), (-math.pi, math.pi)))
    yield from world_of(Scene((wall,), cube))


@pytest.fixture(scope="module")
def platform_and_block():
    """A mobile Panda whose box platform (half extents 0.3 x 0.25 x 0.15) rides under the arm's
    base at z = 0.3, and a 10 cm high block whose near face is at x = 0.9 (half extent 0.1
    centred at x = 1.0). At base x the platform's front face is at x + 0.3, so the separation s is
    at x = 0.6 - s. The arm at home is 20 cm above the block."""
    from common.scene import Body, Box, Scene, panda_robot

    block = Body("block", Box((0.1, 0.1, 0.05)), Pose((1.0, 0.0, 0.05)))
    yield from world_of(Scene((block,), panda_robot(Pose((0.0, 0.0, 0.3)), mobile=True)))


@pytest.fixture(scope="module")
def held_cube_and_block():
    """The fixed Panda at home, a 4 cm movable cube (half extent 0.02) and a block whose top face
    is at z = 0.25 (half extent 0.05 centred at (0.6, 0.4, 0.2)), away from the arm."""
    from common.scene import Body, Box, Scene, panda_robot

    block = Body("block", Box((0.05, 0.05, 0.05)), Pose((0.6, 0.4, 0.2)))
    cube = Body("cube", Box((0.02, 0.02, 0.02)), Pose((0.0, 0.6, 0.02)), movable=True)
    yield from world_of(Scene((block, cube), panda_robot()))


def _cube_check(world, separation):
    checker = CollisionChecker(world)
    q = (0.8 - separation, 0.0, 1.0, 0.0)
    return checker(q), checker.contacts(q)


def _platform_check(world, separation):
    checker = CollisionChecker(world)
    q = (0.6 - separation, 0.0, 0.0) + world.scene.robot.home
    return checker(q), checker.contacts(q)


def _held_check(world, separation):
    """The cube held with the grasp that puts it at (0.6, 0.4, 0.27 + separation): its bottom
    face 0.25 + separation, right above the block's top face."""
    from workers.world import grasp_from_poses

    home = world.scene.robot.home
    set_config(world, home)
    grasp = grasp_from_poses(ee_pose(world), Pose((0.6, 0.4, 0.27 + separation)))
    checker = CollisionChecker(world, HeldObject("cube", grasp))
    try:
        return checker(home), checker.contacts(home)
    finally:
        attach(world, None)


LITERAL_CASES = {
    "robot": ("cube_and_wall", _cube_check, ("robot", "wall")),
    "platform": ("platform_and_block", _platform_check, ("robot", "block")),
    "held-object": ("held_cube_and_block", _held_check, ("cube", "block")),
}


@pytest.mark.parametrize("case", list(LITERAL_CASES))
@pytest.mark.parametrize("separation", FREE_SEPARATIONS)
def test_gaps_and_penetrations_up_to_one_millimetre_are_free(case, separation, request):
    """A gap of 5 cm, 2 mm or 0.5 mm, touching, or a penetration of 0.5 or 0.8 mm: no collision,
    for the robot's body, a mobile base's platform and a held object alike."""
    fixture, check, _ = LITERAL_CASES[case]
    colliding, contacts = check(request.getfixturevalue(fixture), separation)
    assert not colliding and contacts == []


@pytest.mark.parametrize("case", list(LITERAL_CASES))
@pytest.mark.parametrize("separation", COLLIDING_SEPARATIONS)
def test_penetrations_deeper_than_one_millimetre_are_collisions(case, separation, request):
    """A penetration of 1.2, 2 or 5 mm is a collision, reported between the right two bodies
    with the penetration as its (negative) distance."""
    fixture, check, bodies = LITERAL_CASES[case]
    colliding, contacts = check(request.getfixturevalue(fixture), separation)
    assert colliding
    (contact,) = contacts
    assert {contact.body_a, contact.body_b} == set(bodies)
    assert contact.distance == pytest.approx(separation, abs=1e-5)
