"""The policy file format: exact round trip, structural errors naming file and field, paths."""

from __future__ import annotations

import json

import pytest

from common.concrete_state import ConcreteState, HeldObject, Pose
from common.pick_place import bin_goal, pick_place_scene, start_state
from common.policy_file import (
    FORMAT,
    PolicyEdge,
    PolicyFile,
    PolicyFormatError,
    PolicyNode,
    PolicyOutcome,
    iter_paths,
    policy_from_path,
    policy_from_plain,
    policy_to_plain,
    read_policy,
    write_policy,
)
from common.refinement import (
    ActionConcretization,
    ActionRef,
    Effect,
    GroundOutcome,
    OutcomeState,
    PathStep,
    RefinementJob,
    RefinementResult,
    Segment,
)

SCENE = pick_place_scene().scene
START = start_state(SCENE)
HOME = START.robot.joints
GRASP = HeldObject("can1", Pose((0.0, 0.0, 0.02), (1.0, 0.0, 0.0, 0.0)))


def _holding() -> ConcreteState:
    objects = tuple((n, pose) for n, pose in START.objects if n != "can1")
    return ConcreteState(START.robot, objects, GRASP)


def _policy() -> PolicyFile:
    """n0 --pick: ok 0.75 -> n1 (goal), crushed 0.25 -> n2 (open)."""
    held = _holding()
    edge = PolicyEdge(
        ActionRef("pick", ("can1", "g", "t")), True, (("g", (0.0, 0.1, 0.2)), ("family", "top")),
        (Segment((HOME, HOME), None), Segment((HOME,), GRASP)),
        (PolicyOutcome("ok", 0.75, Effect(("(holding can1)",), ("(handempty)",)), 1),
         PolicyOutcome("crushed", 0.25, Effect(("(crushed can1)",)), 2)),
    )
    nodes = (
        PolicyNode(0, START, ("(handempty)",), None, edge),
        PolicyNode(1, held, ("(holding can1)",), "goal"),
        PolicyNode(2, held, None, "open"),
    )
    return PolicyFile(SCENE, bin_goal("can1"), 0, nodes, (("key", "test"),), (("coverage", 0.75),))


def test_round_trip_is_exact(tmp_path):
    policy = _policy()
    path = tmp_path / "p.json"
    write_policy(policy, path)
    assert read_policy(path) == policy
    data = json.loads(path.read_text())
    assert data["format"] == FORMAT == "stamp-policy/2"
    assert data["scene"]["robot"]["urdf"]["path"] == "franka_panda/panda.urdf"
    assert data["nodes"][0]["edge"]["name"] == "(pick can1 g t)"


def test_paths_in_file_order_with_probabilities():
    paths = list(iter_paths(_policy()))
    assert [p.nodes for p in paths] == [(0, 1), (0, 2)]
    assert [p.probability for p in paths] == [0.75, 0.25]
    assert paths[1].label() == "n0 -crushed-> n2"


def _error(data, tmp_path) -> PolicyFormatError:
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(PolicyFormatError) as info:
        read_policy(path)
    assert str(path) in str(info.value)
    return info.value


def test_wrong_format_names_the_format_field(tmp_path):
    data = policy_to_plain(_policy())
    data["format"] = "stamp-policy/0"
    assert _error(data, tmp_path).field == "format"


def test_missing_and_mistyped_fields_are_named(tmp_path):
    data = policy_to_plain(_policy())
    del data["nodes"][0]["edge"]["outcomes"][1]["child"]
    assert _error(data, tmp_path).field == "nodes[0].edge.outcomes[1].child"
    data = policy_to_plain(_policy())
    data["nodes"][0]["edge"]["outcomes"][0]["probability"] = "high"
    err = _error(data, tmp_path)
    assert err.field == "nodes[0].edge.outcomes[0].probability" and "number" in err.message
    data = policy_to_plain(_policy())
    data["nodes"][1]["state"]["joints"] = None
    assert _error(data, tmp_path).field == "nodes[1].state"


def test_dangling_child_and_cycles_are_refused(tmp_path):
    data = policy_to_plain(_policy())
    data["nodes"][0]["edge"]["outcomes"][1]["child"] = 7
    assert "no node has id 7" in _error(data, tmp_path).message
    data = policy_to_plain(_policy())
    data["nodes"][1]["leaf"] = None
    data["nodes"][1]["edge"] = dict(data["nodes"][0]["edge"])
    assert "cycle" in _error(data, tmp_path).message


def test_a_node_is_a_leaf_or_has_an_edge(tmp_path):
    data = policy_to_plain(_policy())
    data["nodes"][2]["leaf"] = None
    assert _error(data, tmp_path).field == "nodes[2]"
    data["nodes"][2]["leaf"] = "won"
    assert _error(data, tmp_path).field == "nodes[2].leaf"


def test_unreadable_and_non_json_files(tmp_path):
    with pytest.raises(PolicyFormatError, match="cannot read"):
        read_policy(tmp_path / "missing.json")
    (tmp_path / "t.json").write_text('{"format": ')
    with pytest.raises(PolicyFormatError, match="not JSON.*line 1"):
        read_policy(tmp_path / "t.json")
    with pytest.raises(PolicyFormatError, match="JSON object"):
        policy_from_plain([1, 2])


def test_probabilities_are_not_checked_when_reading():
    # Summing to 1 is validation (an error of the policy), not a format error.
    data = policy_to_plain(_policy())
    data["nodes"][0]["edge"]["outcomes"][0]["probability"] = 0.5
    assert policy_from_plain(data).nodes[0].edge.outcomes[0].probability == 0.5


def test_policy_from_a_refined_path_branches_at_every_outcome():
    held = _holding()
    pick = ActionConcretization(
        ActionRef("pick", ("can1", "g", "t")), (), (Segment((HOME, HOME)),),
        (OutcomeState("ok", 0.8, Effect(("(holding can1)",), ("(handempty)",)), held),
         OutcomeState("crushed", 0.2, Effect(("(crushed can1)",)), held)),
    )
    place = ActionConcretization(
        ActionRef("place", ("can1", "pose_bin", "t2")), (), (Segment((HOME, HOME), GRASP),),
        (OutcomeState("ok", 1.0, Effect(("(at can1 pose_bin)", "(handempty)"),
                                        ("(holding can1)",)), START),),
    )
    steps = tuple(PathStep(c.action, "ok", tuple(GroundOutcome(o.name, o.probability, o.effect)
                                                 for o in c.outcomes)) for c in (pick, place))
    job = RefinementJob("j", "k", "pick_place", SCENE, START, steps)
    result = RefinementResult("j", 0, "refined", (pick, place))
    policy = policy_from_path(job, result, goal=bin_goal("can1"), root_atoms=("(handempty)",))
    kinds = {n.id: (n.leaf, n.edge.action.schema if n.edge else None) for n in policy.nodes}
    assert kinds == {0: (None, "pick"), 1: (None, "place"), 2: ("open", None), 3: ("goal", None)}
    assert policy.node(3).atoms == ("(at can1 pose_bin)", "(handempty)")
    assert policy.node(2).atoms == ("(crushed can1)", "(handempty)")
    failed = RefinementResult("j", 0, "failed", (pick,))
    assert policy_from_path(job, failed, goal=bin_goal("can1")).node(1).leaf == "open"


def test_a_version_1_file_is_still_read_with_its_linear_yaw(tmp_path):
    from common.scene import Scene
    from workers.scenes import box_world

    flying = Scene(box_world(0).bodies, box_world(0).robot)
    root = ConcreteState(flying.robot.home_config())
    policy = PolicyFile(flying, bin_goal("can1"), 0, (PolicyNode(0, root, None, "goal"),))
    path = tmp_path / "p.json"
    write_policy(policy, path)
    assert read_policy(path).wrapped == (3,)  # version 2: the UAV's yaw wraps
    data = json.loads(path.read_text())
    data["format"] = "stamp-policy/1"
    path.write_text(json.dumps(data))
    assert read_policy(path).wrapped == ()
    data["format"] = "stamp-policy/3"
    path.write_text(json.dumps(data))
    with pytest.raises(PolicyFormatError, match="format"):
        read_policy(path)
