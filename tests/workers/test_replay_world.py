"""The replay world's box pre-filter skips queries, never collisions: with and without it,
:meth:`ReplayWorld.penetrations` reports the same penetrations at random configurations."""

from __future__ import annotations

import random
from dataclasses import replace

import pybullet as p
import pytest

from common.concrete_state import HeldObject, Pose
from common.pick_place import pick_place_scene
from workers import replay
from workers.replay import load_replay_world
from workers.scenes import box_world, mobile_table


def _unfiltered(monkeypatch) -> None:
    """Every box meets every box: each pair is queried."""
    monkeypatch.setattr(replay, "_meets", lambda a, b: True)
    monkeypatch.setattr(replay, "_meets_any", lambda box, others: True)


@pytest.mark.parametrize("make, held_name", [
    (lambda: pick_place_scene().scene, "can1"),
    (lambda: mobile_table(0), None),
    (lambda: box_world(0), None),
], ids=["fixed-arm", "mobile-base", "flying"])
def test_the_box_filter_finds_every_penetration(make, held_name, monkeypatch):
    scene = make()
    world = load_replay_world(scene)
    rng = random.Random(7)
    try:
        held = None if held_name is None else HeldObject(held_name, Pose((0.0, 0.0, 0.1)))
        states = []
        for k in range(150):
            q = [rng.uniform(lo, hi) for lo, hi in world.joint_limits]
            states.append((q, held if k % 2 else None))

        def found(q, carried):
            world.set_config(q)
            if carried is not None:
                world.carry(carried)
            elif held is not None:
                world.place(held.name, scene.body(held.name).pose)
            return sorted((h.a, h.b, round(h.depth, 9)) for h in world.penetrations(carried))

        filtered = [found(q, h) for q, h in states]
        _unfiltered(monkeypatch)
        everything = [found(q, h) for q, h in states]
    finally:
        world.close()
    assert filtered == everything
    colliding = sum(1 for hits in everything if hits)
    assert 10 <= colliding <= 140, colliding  # both kinds of state were tried


def test_a_bolted_arm_base_may_rest_in_its_mount_but_no_other_link_may():
    """The pick-and-place pedestal sits 6 mm under the Panda's base link, whose hull dips 4 mm
    below its frame. Raised by 10 mm it holds the base link 4 mm deep (past the 1 mm margin):
    the bolted root link resting in a fixed body is no collision. Every other link still is: at
    random configurations some link reaches into the pedestal or the table, and none of those
    hits is the root link."""
    scene = pick_place_scene().scene
    bodies = tuple(replace(b, pose=Pose((b.pose.position[0], b.pose.position[1],
                                         b.pose.position[2] + 0.010)))
                   if b.name == "pedestal" else b for b in scene.bodies)
    world = load_replay_world(replace(scene, bodies=bodies))
    rng = random.Random(3)
    try:
        world.set_config(scene.robot.vector_from_config(scene.robot.home_config()))
        assert world.penetrations(None) == []
        hits = []
        for _ in range(300):
            world.set_config([rng.uniform(lo, hi) for lo, hi in world.joint_limits])
            hits += [h for h in world.penetrations(None) if {h.a, h.b} & {"pedestal", "table"}]
    finally:
        world.close()
    assert hits, "no random configuration reached a fixed body"
    assert not [h for h in hits if "robot/panda_link0" in (h.a, h.b)], hits


@pytest.mark.parametrize("make, held_name", [
    (lambda: pick_place_scene().scene, "can1"),
    (lambda: mobile_table(0), "box00"),
], ids=["fixed-arm", "mobile-base"])
def test_each_penetration_names_the_parts_that_meet_and_how_deep(make, held_name):
    """Every penetration reported at random configurations (holding an object at every other
    one, where the scene has one), asked of PyBullet again for just the two parts it names:
    their deepest point is as deep as reported. A hit that named the wrong link, or took its
    depth from another field of the contact, would not match."""
    scene = make()
    world = load_replay_world(scene)
    rng = random.Random(11)
    held = None if held_name is None else HeldObject(held_name, Pose((0.0, 0.0, 0.1)))

    def part(label: str) -> tuple[int, int]:
        """(body id, link index) of a label: ``robot/<link>``, ``robot/platform``, a body."""
        if label == "robot/platform":
            return world.platform, -1
        if label.startswith("robot/"):
            return world.robot, link_of[label]
        return world.bodies[label], -1

    def kind(label: str) -> str:
        if label == held_name:
            return "held"
        if label == "robot/platform":
            return "platform"
        return "robot" if label.startswith("robot/") else "body"

    link_of = {f"robot/{name}": index for index, name in world.link_names.items()}
    kinds = set()
    try:
        for k in range(300):
            world.set_config([rng.uniform(lo, hi) for lo, hi in world.joint_limits])
            carried = held if k % 2 else None
            if carried is not None:
                world.carry(carried)
            elif held is not None:
                world.place(held.name, scene.body(held.name).pose)
            for hit in world.penetrations(carried):
                (a, la), (b, lb) = part(hit.a), part(hit.b)
                kinds.add((kind(hit.a), kind(hit.b)))
                pair = dict(bodyA=a, bodyB=b)
                if a == world.robot or a == b:
                    pair["linkIndexA"] = la
                if b == world.robot:
                    pair["linkIndexB"] = lb
                points = p.getClosestPoints(distance=0.0, physicsClientId=world.client, **pair)
                assert -min(c[8] for c in points) == pytest.approx(hit.depth, abs=1e-9), hit
                assert hit.depth > world.margin
                if a == world.robot and kind(hit.b) == "body" and b != world.robot:
                    # and the link named is the deepest of the robot's in that body (a bolted
                    # arm's root may rest in a fixed body: not counted)
                    bolted = scene.robot.kind == "fixed" and not scene.body(hit.b).movable
                    every = p.getClosestPoints(a, b, 0.0, physicsClientId=world.client)
                    deepest = min(c[8] for c in every if not (bolted and c[3] == -1))
                    assert -deepest == pytest.approx(hit.depth, abs=1e-9), hit
    finally:
        world.close()
    expected = {("robot", "body"), ("robot", "robot")}
    expected |= {("held", "robot")} if held is not None else set()
    expected |= {("platform", "robot")} if world.platform is not None else set()
    assert expected <= kinds, kinds


def test_a_flying_robot_holds_in_its_own_frame():
    """A robot without an end-effector link (the UAV of ``box_world``) grasps in its base frame:
    at (x, y, z, yaw) its end-effector pose is that point, turned by yaw about z."""
    import math

    world = load_replay_world(box_world(0))
    try:
        world.set_config([0.5, -1.0, 1.2, math.pi / 2])
        pose = world.ee_pose()
    finally:
        world.close()
    assert pose.position == pytest.approx((0.5, -1.0, 1.2), abs=1e-6)  # Bullet: float32
    half = math.sqrt(0.5)  # a quarter turn about z: (x, y, z, w) = (0, 0, sin 45, cos 45)
    assert pose.orientation == pytest.approx((0.0, 0.0, half, half), abs=1e-6)


def test_what_rides_on_the_held_object_moves_with_it():
    """can2 carried on can1 (5 cm above it, a quarter turn about z): wherever the arm takes
    can1, can2 is at can1's pose times that offset."""
    world = load_replay_world(pick_place_scene().scene)
    rng = random.Random(5)
    held, rel = HeldObject("can1", Pose((0.0, 0.0, 0.1))), Pose((0.0, 0.0, 0.05),
                                                                 (0.0, 0.0, 0.7071068, 0.7071068))
    try:
        for _ in range(5):
            world.set_config([rng.uniform(lo, hi) for lo, hi in world.joint_limits])
            world.carry(held, [("can2", rel)])
            base = world.held_pose(held)
            want = p.multiplyTransforms(base.position, base.orientation, rel.position,
                                        rel.orientation)
            got = p.getBasePositionAndOrientation(world.bodies["can2"],
                                                  physicsClientId=world.client)
            assert got[0] == pytest.approx(want[0], abs=1e-6)
            assert got[1] == pytest.approx(want[1], abs=1e-6)
    finally:
        world.close()


@pytest.mark.parametrize("make", [lambda: pick_place_scene().scene, lambda: mobile_table(0)],
                         ids=["fixed-arm", "mobile-base"])
def test_first_only_stops_at_the_first_penetration_and_returns_it(make):
    """At random configurations, holding an object at every other one, ``first_only`` gives
    exactly the first of the full list, for every kind of penetration (robot and body, two
    links, the platform, the held object)."""
    scene = make()
    world = load_replay_world(scene)
    rng = random.Random(13)
    name = next(b.name for b in scene.bodies if b.movable)
    seen = 0
    try:
        for k in range(200):
            world.set_config([rng.uniform(lo, hi) for lo, hi in world.joint_limits])
            held = HeldObject(name, Pose((0.0, 0.0, 0.1))) if k % 2 else None
            if held is not None:
                world.carry(held)
            else:
                world.place(name, scene.body(name).pose)
            every = world.penetrations(held)
            first = world.penetrations(held, first_only=True)
            assert first == every[:1]
            seen += bool(every)
    finally:
        world.close()
    assert seen > 20


def test_a_mobile_arm_at_home_rests_on_its_platform_without_a_collision():
    """The arm's root link sits on the platform it rides (their pair is not checked); at home
    nothing else touches: no penetration at all."""
    scene = mobile_table(0)
    world = load_replay_world(scene)
    try:
        world.set_config(scene.robot.vector_from_config(scene.robot.home_config()))
        assert world.penetrations(None) == []
    finally:
        world.close()


def test_a_body_penetrates_what_it_is_put_into_and_nothing_else():
    """can2 at its scene pose touches nothing; put where can1 stands, it penetrates can1 (and
    only can1)."""
    scene = pick_place_scene().scene
    world = load_replay_world(scene)
    try:
        world.set_config(scene.robot.vector_from_config(scene.robot.home_config()))
        assert world.body_penetrations("can2") == []
        world.place("can2", scene.body("can1").pose)
        hits = world.body_penetrations("can2")
    finally:
        world.close()
    assert [(h.a, h.b) for h in hits] == [("can2", "can1")] and hits[0].depth > world.margin


@pytest.mark.parametrize("gripper", [("base",), ()])
def test_a_flying_robot_may_hold_a_parcel_against_its_gripper(gripper):
    """A UAV whose gripper is its body (``"base"`` names a primitive robot's one link) carries a
    parcel pressed 4 mm into its underside: no penetration. The same UAV with no gripper links
    penetrates it."""
    from common.scene import Body, Box, Scene, uav_robot

    uav = replace(uav_robot(), gripper_links=gripper)
    parcel = Body("parcel", Box((0.05, 0.05, 0.03)), Pose((2.0, 2.0, 0.03)), movable=True)
    world = load_replay_world(Scene((parcel,), uav))
    try:
        world.set_config([0.0, 0.0, 1.5, 0.3])
        held = HeldObject("parcel", Pose((0.0, 0.0, -(0.05 + 0.03 - 0.004))))
        world.carry(held)
        hits = world.penetrations(held)
    finally:
        world.close()
    if gripper:
        assert hits == []
    else:
        assert [h.a for h in hits] == ["parcel"] and hits[0].b.startswith("robot/")
        assert hits[0].depth == pytest.approx(0.004, abs=5e-4)
