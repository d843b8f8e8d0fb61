"""``stamp validate`` refuses a policy with a single defect, and its report names the defect.

Each policy is built by hand (``tests/workers/policy_builders.py``) and is valid as built (see the
controls first). Each test then adds one defect and checks two things: the policy is refused,
and the report names the right check, node and edge. ``valid: false`` alone is not enough, since
a validator that refuses for the wrong reason would still pass that.

Covered in other files, so not repeated here: a trajectory waypoint or a node configuration of
the wrong dimension (``tests/test_cli_validate.py::test_a_configuration_of_the_wrong_dimension_
is_refused``), an outcome whose child is not in the file
(``tests/workers/test_policy_file.py::test_dangling_child_and_cycles_are_refused``), and
probabilities that do not sum to 1 (``test_validate.py``, ``test_cli_validate.py``).
"""

from __future__ import annotations

import copy
import json
import math
import subprocess
import sys
from pathlib import Path

import pybullet as p
import pytest

from common.concrete_state import ConcreteState, HeldObject, Pose
from common.policy_file import (
    PolicyEdge,
    PolicyFile,
    PolicyFormatError,
    PolicyNode,
    PolicyOutcome,
    policy_from_plain,
    policy_to_plain,
)
from common.problem import Goal
from common.refinement import ActionRef, Effect, Segment
from common.scene import Body, Box, RobotSpec, Scene, panda_robot
from tests.workers.policy_builders import (
    GRASP,
    HOME,
    PANDA_JOINT1_UPPER,
    carry_policy,
    ee_at,
    held_at,
    node,
    pick_policy,
    turn_policy,
    turned,
)
from workers.validate import validate_policy

ROOT = Path(__file__).resolve().parent.parent.parent

PICK = "path n0: node n0, edge (pick can1 grasp_can1 traj_pick_can1): "
CARRY = "path n0: node n0, edge (move home_left home_right): "
TURN = "path n0: node n0, edge (move home away): "
"""How the report names the one edge each kind of policy has (its root's)."""

URDF_LIMITS = ((-2.9671, 2.9671), (-1.8326, 1.8326), (-2.9671, 2.9671), (-3.1416, 0.0),
               (-2.9671, 2.9671), (-0.0873, 3.8223), (-2.9671, 2.9671))
"""The Panda's joint limits as pybullet_data's ``franka_panda/panda.urdf`` gives them."""
FILE_LIMITS = ((-1.0, 1.0),) + URDF_LIMITS[1:]
"""Limits a file may record itself (``scene.robot.joint_limits``): the first joint narrowed to
+-1 rad, well inside the URDF's +-2.9671."""


def _validate(data):
    return validate_policy(policy_from_plain(copy.deepcopy(data)))


def _only_error(data) -> str:
    """The one error of a policy that must be refused (and then covers nothing)."""
    report = _validate(data)
    assert not report.valid and report.covered_probability == 0.0
    assert len(report.errors) == 1, report.errors
    return report.errors[0]


# -- controls: every policy below, without its defect, is valid ------------------------------------

CONTROLS = {
    "pick": (lambda: pick_policy(), 0.8, 2),
    "pick-three-outcomes": (
        lambda: pick_policy((("ok", 0.5), ("crushed", 0.3), ("dropped", 0.2))), 0.5, 3),
    "pick-one-outcome": (lambda: pick_policy((("ok", 1.0),)), 1.0, 1),
    "carry": (lambda: carry_policy(), 1.0, 1),
    "empty-hand-over-the-obstacle": (lambda: carry_policy(obstacle="box", holding=False), 1.0, 1),
    "empty-hand-over-can2": (lambda: carry_policy(obstacle="can2", holding=False), 1.0, 1),
    "turn-inside-the-urdf-limits": (
        lambda: turn_policy([HOME, turned(2.95), turned(2.9)]), 1.0, 1),
    "turn-inside-the-file-limits": (
        lambda: turn_policy([HOME, turned(0.95), turned(0.9)], FILE_LIMITS), 1.0, 1),
    "turn-past-the-file-limit-of-another-file": (
        lambda: turn_policy([HOME, turned(1.05), turned(0.9)]), 1.0, 1),
}


@pytest.mark.parametrize("name", list(CONTROLS))
def test_the_policies_without_their_defect_are_valid(name):
    """Every reject test below starts from one of these; each is valid, so the one defect a test
    adds is the only problem in its policy."""
    build, covered, paths = CONTROLS[name]
    report = _validate(build())
    assert report.valid and report.errors == (), report.errors
    assert report.covered_probability == pytest.approx(covered)
    assert report.paths_checked == paths


# -- continuity: joint limits -----------------------------------------------------------------------


def test_a_waypoint_beyond_the_urdf_joint_limit_is_rejected():
    """The file records no limits of its own, so the URDF's apply: panda_joint1 at 2.98 rad is
    0.013 rad past its upper limit of 2.9671 (the control turns to 2.95)."""
    assert 2.98 > PANDA_JOINT1_UPPER > 2.95
    error = _only_error(turn_policy([HOME, turned(2.98), turned(2.9)]))
    assert error == TURN + "segment 0 waypoint 1 is outside the limits of coordinate 0"


def test_a_waypoint_beyond_the_joint_limits_the_file_records_is_rejected():
    """The file's own ``joint_limits`` bound the first joint to +-1 rad: 1.05 rad is refused,
    though the URDF allows it (that control is valid) and the other control turns to 0.95."""
    error = _only_error(turn_policy([HOME, turned(1.05), turned(0.9)], FILE_LIMITS))
    assert error == TURN + "segment 0 waypoint 1 is outside the limits of coordinate 0"


# -- dimension: the outcome motions' waypoints (the trajectory's are tested elsewhere) -------------


def test_an_outcome_motion_waypoint_of_the_wrong_dimension_is_refused_when_read():
    """A motion of one outcome only (``outcomes[i].segments``) is checked for the robot's
    dimension like the trajectory: 8 values for the 7-joint Panda is a format error naming
    the field. The same motion with 7 values (staying put) is valid."""
    end = list(turned(0.4))
    good = pick_policy()
    crushed = node(good, 0)["edge"]["outcomes"][1]
    crushed["segments"] = [{"held": ["can1", GRASP.to_list()], "path": [end, end]}]
    assert _validate(good).valid, _validate(good).errors
    bad = copy.deepcopy(good)
    node(bad, 0)["edge"]["outcomes"][1]["segments"][0]["path"][1] = end + [0.0]
    with pytest.raises(PolicyFormatError) as info:
        policy_from_plain(bad)
    assert info.value.field == "nodes[0].edge.outcomes[1].segments[0].path[1]"
    assert info.value.message == "8 values, but the robot 'panda' has 7"


# -- attachments ------------------------------------------------------------------------------------


def test_grasping_a_second_object_while_holding_one_is_rejected():
    """The robot holds can1 at its node; the trajectory says it holds can2, with no release in
    between (the control: the trajectory holds can1)."""
    error = _only_error(carry_policy(segment_holds="can2"))
    assert error == CARRY + ("segment 0 holds can2 with another grasp than the previous "
                             "segment's can1 (no release in between)")


def test_grasping_a_fixed_body_is_rejected():
    """The pick's second segment grasps the table, a fixed body of the scene (the control:
    it grasps can1)."""
    error = _only_error(pick_policy(held_name="table"))
    assert error == PICK + "segment 1 holds table, which is not a movable body of the scene"


def _holding_instead(data, name):
    """``data`` with every node's state, and the trajectory, holding ``name`` instead of can1
    (can1 back on the table at its scene pose)."""
    table_pose = next(b for b in data["scene"]["bodies"] if b["name"] == "can1")["pose"]
    for n in data["nodes"]:
        n["state"]["held"][0] = name
        n["state"]["objects"] = sorted(n["state"]["objects"] + [["can1", table_pose]])
    node(data, 0)["edge"]["segments"][0]["held"][0] = name
    return data


def test_a_node_state_holding_a_fixed_body_is_rejected():
    """A fixed body never moves, so no state may hold it. Here the fixed post under the gripper
    is held all along, so there is no grasp between segments for the check to catch."""
    report = _validate(_holding_instead(carry_policy(obstacle="box"), "obstacle"))
    assert not report.valid
    assert any("obstacle" in e and "not a movable body" in e for e in report.errors), report


def test_a_node_state_holding_an_unknown_body_is_refused_not_a_crash():
    """A state holding a body the scene does not have is bad input or an invalid policy, and
    never a traceback."""
    data = _holding_instead(carry_policy(), "ghost")
    try:
        report = _validate(data)
    except PolicyFormatError as exc:
        assert "ghost" in str(exc)
    else:
        assert not report.valid and any("ghost" in e for e in report.errors)


# -- collision: the held object against the scene ---------------------------------------------------


@pytest.mark.parametrize("obstacle", ["box", "can2"])
def test_a_held_can_carried_through_the_scene_is_a_collision(obstacle):
    """The arm turns over a fixed post (``box``) or a can standing in mid-air (``can2``). Both
    are below the fingertips but in the way of the can hanging in the gripper. With an empty
    hand the same motion is valid (the controls), so the collision is the held can's alone."""
    name = "obstacle" if obstacle == "box" else "can2"
    error = _only_error(carry_policy(obstacle=obstacle))
    assert error.startswith(CARRY + "segment 0, between waypoints 0 and 1 (t=")
    assert f"): collision: can1 penetrates {name} by " in error


def test_stamp_validate_rejects_a_held_can_carried_through_an_obstacle(tmp_path):
    """At the command line: exit code 1, one line of JSON naming the collision, no traceback."""
    path = tmp_path / "through.json"
    path.write_text(json.dumps(carry_policy(obstacle="box")))
    run = subprocess.run([sys.executable, "-m", "cli", "validate", str(path), "--json"],
                         cwd=ROOT, capture_output=True, text=True, timeout=120, check=False)
    assert run.returncode == 1, run.stderr
    assert "Traceback" not in run.stderr
    (line,) = run.stdout.splitlines()
    report = json.loads(line)
    assert report["valid"] is False and report["covered_probability"] == 0.0
    (error,) = report["errors"]
    assert error.startswith(CARRY) and "collision: can1 penetrates obstacle by " in error


# -- probabilities and outcome names ----------------------------------------------------------------


def test_duplicate_outcome_names_on_one_edge_are_rejected():
    """Two outcomes of the pick both named ``ok`` (the control: ``ok`` and ``crushed``)."""
    error = _only_error(pick_policy((("ok", 0.8), ("ok", 0.2))))
    assert error == PICK + "outcome names ['ok', 'ok'] are not unique"


def test_stamp_validate_rejects_duplicate_outcome_names(tmp_path, capsys):
    """``cli.main.main``, as ``stamp validate`` runs it: exit code 1, and the error is listed on
    one line under the summary."""
    from cli.main import main

    path = tmp_path / "names.json"
    path.write_text(json.dumps(pick_policy((("ok", 0.8), ("ok", 0.2)))))
    assert main(["validate", str(path), "--jobs", "1"]) == 1
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert lines[0].split() == ["valid", "false"] and lines[3].split() == ["errors", "1"]
    assert lines[4].strip() == PICK + "outcome names ['ok', 'ok'] are not unique"
    assert len(lines) == 5 and "Traceback" not in err


@pytest.mark.parametrize("outcomes", [
    (("ok", 1.0), ("crushed", 0.0)),
    (("ok", 0.7), ("crushed", 0.5), ("dropped", -0.2)),
    (("ok", 1.0000005),),
], ids=["zero", "negative", "above-one"])
def test_a_probability_outside_zero_to_one_is_rejected(outcomes):
    """Each list sums to 1 within the 1e-6 tolerance, so only the (0, 1] check can refuse it:
    0 ([1, 0]), a negative ([0.7, 0.5, -0.2]), and above 1 (a single outcome of 1 + 5e-7). The
    controls have the same outcome names with 0.8/0.2, 0.5/0.3/0.2 and 1."""
    probabilities = [q for _, q in outcomes]
    assert abs(math.fsum(probabilities) - 1.0) <= 1e-6
    error = _only_error(pick_policy(outcomes))
    assert error.startswith(PICK + f"outcome probabilities {probabilities} ")


# -- the held object and the free poses of a state --------------------------------------------------


def test_a_state_holding_an_object_that_also_has_a_free_pose_is_refused_when_read():
    """In the format, a held object has no free pose: its pose is ``ee * grasp``. A child that
    holds can1 but also places it back on the table is malformed, and the error names the
    state."""
    data = pick_policy()
    table_pose = next(b for b in data["scene"]["bodies"] if b["name"] == "can1")["pose"]
    node(data, 1)["state"]["objects"].append(["can1", table_pose])
    with pytest.raises(PolicyFormatError) as info:
        policy_from_plain(data)
    assert info.value.field == "nodes[1].state"
    assert "held object 'can1' must not also have a free pose" in info.value.message


def test_a_child_holding_the_object_with_another_grasp_than_the_replay_is_rejected():
    """The crushed child says the can sits 5 cm further along the gripper than the trajectory
    holds it."""
    data = pick_policy()
    node(data, 2)["state"]["held"][1][2] += 0.05
    error = _only_error(data)
    assert error == PICK + ("outcome crushed: child n2: its held object disagrees with the "
                            "replay (the gripper holds can1)")


def test_a_child_that_frees_the_object_the_gripper_still_holds_is_rejected():
    """The crushed child says the hand is empty and can1 free, at the very pose where the
    gripper holds it. Yet the trajectory never releases it, so both the held object and the
    free poses disagree with the replay."""
    data = pick_policy()
    state = node(data, 2)["state"]
    state["held"] = None
    state["objects"] = sorted(state["objects"] + [["can1", held_at(turned(0.4)).to_list()]])
    report = _validate(data)
    assert not report.valid and report.covered_probability == 0.0
    assert report.errors == (
        PICK + "outcome crushed: child n2: its held object disagrees with the replay (the "
               "gripper holds can1)",
        PICK + "outcome crushed: child n2: can1 has a free pose in the state but is held in the "
               "replay",
    )


# -- the validator's 1 mm margin, in literal distances ----------------------------------------------
#
# ``separation`` is the signed distance between two faces, chosen by hand: positive is a gap,
# negative a penetration. The format says a penetration deeper than 1 mm is a collision and a
# shallower one is resting contact, so every gap is free, as are penetrations of 0.5 and 0.8 mm,
# while 1.2, 2 and 5 mm are collisions. The numbers are literals here, never the module's
# constant, so a margin changed to 0 or to 10 cm fails these tests.

FREE = [0.05, 0.002, 0.0005, 0.0, -0.0005, -0.0008]
COLLIDING = [(-0.0012, "1.2"), (-0.002, "2.0"), (-0.005, "5.0")]
"""Separations (m) that are free, and that collide with the depth the report prints (mm)."""


def _one_motion(scene, start, end, held=None, objects=None) -> dict:
    """n0 --move--> n1 (goal leaf): one straight segment from ``start`` to ``end``."""
    spec = scene.robot

    def state(q):
        return ConcreteState(spec.config_from_vector(q), tuple((objects or {}).items()), held)

    edge = PolicyEdge(ActionRef("move", ("a", "b")), True, (),
                      (Segment((tuple(start), tuple(end)), held),),
                      (PolicyOutcome("ok", 1.0, Effect(), 1),))
    nodes = (PolicyNode(0, state(start), None, None, edge), PolicyNode(1, state(end), None, "goal"))
    return policy_to_plain(PolicyFile(scene, Goal(), 0, nodes))


def _cube_to_the_wall(separation: float) -> dict:
    """A flying 20 cm cube (half extent 0.1) moving in +x toward a wall whose near face is at
    x = 0.9 (a box with half extent 0.1 centred at x = 1.0). At x the cube's front face is at
    x + 0.1, so it stops at x = 0.8 - separation."""
    wall = Body("wall", Box((0.1, 0.5, 0.5)), Pose((1.0, 0.0, 1.0)))
    cube = RobotSpec(name="cube", kind="flying", base_pose=Pose((0.7, 0.0, 1.0)),
                     shape=Box((0.1, 0.1, 0.1)), self_collision=False,
                     base_limits=((-5.0, 5.0), (-5.0, 5.0), (0.1, 3.0), (-math.pi, math.pi)))
    return _one_motion(Scene((wall,), cube), (0.7, 0.0, 1.0, 0.0),
                       (0.8 - separation, 0.0, 1.0, 0.0))


def _platform_to_the_block(separation: float) -> dict:
    """A mobile Panda whose platform (half extents 0.3 x 0.25 x 0.15, under the arm's base at
    z = 0.3) drives in +x toward a block 10 cm high whose near face is at x = 0.9 (half extent
    0.1 centred at x = 1.0). At base x the platform's front face is at x + 0.3, so the base stops
    at x = 0.6 - separation. The arm, at home, stays 20 cm above the block."""
    block = Body("block", Box((0.1, 0.1, 0.05)), Pose((1.0, 0.0, 0.05)))
    scene = Scene((block,), panda_robot(Pose((0.5, 0.0, 0.3)), mobile=True))
    return _one_motion(scene, (0.5, 0.0, 0.0) + HOME, (0.6 - separation, 0.0, 0.0) + HOME)


def _held_cube_on_the_block(separation: float) -> dict:
    """The fixed Panda at home holds a 4 cm cube (half extent 0.02) whose grasp puts it at
    (0.6, 0.4, 0.27 + separation), away from the arm, right above a block whose top face is at
    z = 0.25 (half extent 0.05 centred at z = 0.2). The cube's bottom face is at
    0.25 + separation. The motion is the home configuration alone."""
    block = Body("block", Box((0.05, 0.05, 0.05)), Pose((0.6, 0.4, 0.2)))
    cube = Body("cube", Box((0.02, 0.02, 0.02)), Pose((0.0, 0.6, 0.02)), movable=True)
    ee = ee_at(HOME)  # the same Panda, at the same origin, as the builders' scene
    inv_pos, inv_orn = p.invertTransform(ee.position, ee.orientation)
    pos, orn = p.multiplyTransforms(inv_pos, inv_orn, (0.6, 0.4, 0.27 + separation), (0, 0, 0, 1))
    held = HeldObject("cube", Pose(tuple(pos), tuple(orn)))
    return _one_motion(Scene((block, cube), panda_robot()), HOME, HOME, held)


MOVERS = {
    "robot": (_cube_to_the_wall, "penetrates wall by"),
    "platform": (_platform_to_the_block, "robot/platform penetrates block by"),
    "held-object": (_held_cube_on_the_block, "collision: cube penetrates block by"),
}


@pytest.mark.parametrize("mover", list(MOVERS))
def test_the_validator_tolerates_gaps_and_penetrations_up_to_one_millimetre(mover):
    build, _ = MOVERS[mover]
    for separation in FREE:
        report = _validate(build(separation))
        assert report.valid, (separation, report.errors)


@pytest.mark.parametrize("mover", list(MOVERS))
def test_the_validator_refuses_penetrations_deeper_than_one_millimetre(mover):
    build, says = MOVERS[mover]
    for separation, depth in COLLIDING:
        error = _only_error(build(separation))
        assert "collision: " in error and error.endswith(f"{says} {depth} mm"), (separation, error)


# -- a DAG whose edge has two outcomes arriving at one child --------------------------------------


def _merged_pick(defect: bool) -> dict:
    """n0 --pick--> ok (0.5) and again (0.3) both to n1 (a goal leaf), crushed (0.2) to n3,
    which has an unrefined edge to n4 (an open leaf): with ``defect``, that edge's only outcome
    has probability 0.5."""
    data = pick_policy((("ok", 0.5), ("again", 0.3), ("crushed", 0.2)))
    data["nodes"][0]["edge"]["outcomes"][1]["child"] = 1
    data["nodes"] = [n for n in data["nodes"] if n["id"] != 2]
    n3 = node(data, 3)
    n3["leaf"], n3["edge"] = None, {
        "action": {"schema": "look", "args": []}, "name": "(look)", "refined": False,
        "values": [], "segments": [],
        "outcomes": [{"name": "seen", "probability": 0.5 if defect else 1.0,
                      "effect": {"add": [], "delete": []}, "child": 4}]}
    data["nodes"].append({"id": 4, "state": n3["state"], "atoms": n3["atoms"], "leaf": "open",
                          "edge": None})
    return data


def test_a_node_after_a_child_that_two_outcomes_share_is_checked():
    """The walk that gives each node its first path meets n1 twice (both outcomes put it on the
    stack before either is taken off); n3, below them on the stack, must still be reached."""
    control = _validate(_merged_pick(defect=False))
    assert control.valid and control.covered_probability == pytest.approx(0.8)
    report = _validate(_merged_pick(defect=True))
    assert not report.valid and len(report.errors) == 1, report.errors
    assert report.errors[0].startswith("path n0 -crushed-> n3: node n3, edge (look): outcome "
                                       "probabilities [0.5] sum to 0.5"), report.errors


def test_a_root_without_a_concrete_state_is_rejected():
    """Nothing can be replayed from it: the report says so (and that its refined edge has no
    start), whatever else the file holds."""
    data = turn_policy([HOME, turned(0.4)])
    node(data, 0)["state"] = None
    report = _validate(data)
    assert not report.valid and report.covered_probability == 0.0
    assert "path n0: node n0: the root has no concrete state" in report.errors
