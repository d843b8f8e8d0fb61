"""Objects resting on objects (a can on a tray): the state algebra, the refiners carrying what
rests on a held tray, and ``stamp validate``'s replay moving it along and checking it."""

from __future__ import annotations

import copy
import math

import pytest

from common.concrete_state import ConcreteState, HeldObject, Pose, Resting, RobotConfig
from common.pick_place import outcomes, pick_place_scene
from common.policy_file import policy_from_path, policy_from_plain, policy_to_plain
from common.problem import Goal, GoalCondition
from common.refinement import ActionRef, Budget, PathStep, RefinementJob
from common.scene import Body, Box, Scene

ROBOT = RobotConfig((0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785))
TRAY = Pose((0.5, 0.2, 0.005))
ON_TRAY = Pose((0.11, 0.0, 0.065))
"""The can's pose in the tray's frame: 11 cm along the tray, standing on its top (the tray 1 cm
thick, the can 12 cm tall: 0.5 + 6 cm up from the tray's centre)."""
YAW = 1.0
TURNED = Pose((0.1, -0.2, 0.3), (0.0, 0.0, math.sin(YAW / 2), math.cos(YAW / 2)))


def _state(**kw) -> ConcreteState:
    objects = kw.pop("objects", {"tray": TRAY, "can1": TRAY.compose(ON_TRAY)})
    resting = kw.pop("resting", {"can1": Resting("tray", ON_TRAY)})
    return ConcreteState(ROBOT, tuple(objects.items()), kw.pop("held", None), (),
                         tuple(resting.items()))


def test_a_can_on_a_tray_rides_along_when_the_tray_is_picked_and_is_free_where_it_is_put():
    """Picked: the can has no free pose, it is carried at its resting pose. Released at a pose
    turned by 1 rad about z: the can is at that pose * (0.11, 0, 0.065), derived by hand:
    (0.1 + 0.11 cos 1, -0.2 + 0.11 sin 1, 0.3 + 0.065)."""
    held = _state().picked("tray", Pose((0.0, 0.0, 0.02)), ROBOT)
    assert held.objects == () and held.held.name == "tray"
    assert held.carried() == (("can1", ON_TRAY),)
    put = held.released(TURNED, ROBOT)
    assert put.held is None and put.resting == (("can1", Resting("tray", ON_TRAY)),)
    can = put.object_pose("can1")
    assert can.position == pytest.approx((0.1 + 0.11 * math.cos(YAW), -0.2 + 0.11 * math.sin(YAW),
                                          0.365))
    assert can.orientation == pytest.approx(TURNED.orientation)
    assert put.object_pose("tray") == TURNED


def test_a_can_picked_off_the_tray_rests_on_nothing_and_the_chain_carries_through():
    off = _state().picked("can1", Pose(), ROBOT)
    assert off.resting == () and off.object_pose("tray") == TRAY
    stacked = _state(objects={"tray": TRAY, "can1": TRAY.compose(ON_TRAY),
                              "lid": TRAY.compose(ON_TRAY).compose(Pose((0, 0, 0.06)))},
                     resting={"can1": Resting("tray", ON_TRAY),
                              "lid": Resting("can1", Pose((0, 0, 0.06)))})
    carried = dict(stacked.picked("tray", Pose(), ROBOT).carried())
    assert carried["lid"].position == pytest.approx((0.11, 0.0, 0.125))


@pytest.mark.parametrize("kw, message", [
    ({"resting": {"can1": Resting("can1", Pose())}}, "rests on itself"),
    ({"objects": {"tray": TRAY}}, "has no free pose"),
    ({"objects": {"can1": TRAY}, "held": HeldObject("tray", Pose())}, "rests on the held"),
    ({"objects": {"tray": TRAY}, "held": HeldObject("can1", Pose())}, "held object"),
])
def test_impossible_resting_is_refused(kw, message):
    with pytest.raises(ValueError, match=message):
        _state(**kw)


def test_the_wire_form_round_trips_and_states_without_resting_keep_their_form():
    state = _state()
    assert ConcreteState.from_plain(state.to_plain()) == state
    assert ConcreteState.from_msgpack(state.to_msgpack()) == state
    plain = ConcreteState(ROBOT, (("tray", TRAY),)).to_plain()
    assert "resting" not in plain and len(ConcreteState(ROBOT, (("tray", TRAY),)).canonical_key()) == 4
    assert state.digest() != _state(resting={}).digest()


# -- real refiners and the validator ---------------------------------------------------------------


def _tray_problem():
    """The pick-and-place table with a 30 x 6 x 1 cm tray at (0.5, 0.2) and can1 standing on it
    11 cm from its centre: a top grasp across the tray's 6 cm width near its centre leaves the
    hand and wrist clear of the can."""
    base = pick_place_scene([("can1", 0.57, 0.2)])
    tray = Body("tray", Box((0.15, 0.03, 0.005)), TRAY, movable=True)
    bodies = tuple(b if b.name != "can1" else Body(b.name, b.shape, TRAY.compose(ON_TRAY),
                                                   movable=True, color=b.color)
                   for b in base.scene.bodies) + (tray,)
    scene = Scene(bodies, base.scene.robot, base.scene.metadata)
    start = ConcreteState(scene.robot.home_config(),
                          (("can1", TRAY.compose(ON_TRAY)), ("tray", TRAY)), None, (),
                          (("can1", Resting("tray", ON_TRAY)),))
    return scene, base.params, start


def _solve(scene, params, start, seed=0):
    from workers.refine_path import refine_path
    from workers.world_cache import WorldCache

    pick = ActionRef("pick", ("tray", "grasp_tray", "traj_pick_tray"))
    place = ActionRef("place", ("tray", "pose_table", "traj_place_tray"))
    steps = tuple(PathStep(a, "ok", outcomes(a, params)) for a in (pick, place))
    job = RefinementJob("tray", "tray", "pick_place", scene, start, steps, seed=seed,
                        budget=Budget(samples_per_action=10, max_time=30.0, motion_time=1.0),
                        params=params.to_plain())
    with WorldCache(capacity=1) as cache:
        return job, refine_path(job, cache)


@pytest.mark.slow
def test_a_tray_with_a_can_on_it_is_moved_and_the_policy_validates():
    from workers.validate import validate_policy

    scene, params, start = _tray_problem()
    job, result = _solve(scene, params, start)
    assert result.refined, result.failure
    pick, place = result.concretizations
    holding = pick.outcome("ok").state
    assert holding.held.name == "tray" and dict(holding.carried())["can1"] == ON_TRAY
    final = place.outcome("ok").state
    tray, can = final.object_pose("tray"), final.object_pose("can1")
    assert math.dist(tray.position, TRAY.position) > 0.05  # it went somewhere else
    assert math.dist(can.position, tray.compose(ON_TRAY).position) < 1e-9
    goal = Goal(atoms=(), conditions=(GoalCondition("hand_empty"),))
    policy = policy_from_path(job, result, goal=goal)
    report = validate_policy(policy)
    assert report.valid, report.errors
    # The leaf saying the can stayed where it was: refused as inconsistent with its resting
    # pose; and without the resting entry, refused by the replay, which carried it along.
    data = policy_to_plain(policy)
    for drop_resting, expected in ((False, "can1 rests on tray but is stated"),
                                   (True, "can1 is stated")):
        bad = copy.deepcopy(data)
        leaf = next(n for n in bad["nodes"] if n["leaf"] == "goal")
        leaf["state"]["objects"] = [[n, TRAY.compose(ON_TRAY).to_list() if n == "can1" else pose]
                                    for n, pose in leaf["state"]["objects"]]
        if drop_resting:
            del leaf["state"]["resting"]
        errors = validate_policy(policy_from_plain(bad)).errors
        assert len(errors) == 1 and expected in errors[0], errors


def test_the_replay_checks_what_rides_on_the_held_object():
    """A fixed box where the carried can is, clear of the tray and the robot: a collision of
    can1 with it, found only when the can is checked as carried."""
    from workers.replay import load_replay_world

    scene, _, start = _tray_problem()
    holding = start.picked("tray", Pose((0.0, 0.0, 0.02)), start.robot)
    world = load_replay_world(scene)
    try:
        world.load_state(holding)
        tray = world.held_pose(holding.held)
        can = tray.compose(ON_TRAY)
        block = Scene(scene.bodies + (Body("block", Box((0.02, 0.02, 0.02)), can),),
                      scene.robot, scene.metadata)
    finally:
        world.close()
    world = load_replay_world(block)
    try:
        world.load_state(holding)
        hits = world.penetrations(holding.held, carried=["can1"])
        assert any("can1" in (h.a, h.b) and "block" in (h.a, h.b) for h in hits), hits
    finally:
        world.close()
