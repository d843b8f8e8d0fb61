"""``stamp validate`` and ``stamp render`` on a policy file written from a real refinement."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory) -> Path:
    """A policy file of the example path (can1 into the bin), refined with PyBullet and OMPL."""
    from common.pick_place import example_problem
    from common.policy_file import policy_from_path, write_policy
    from common.refinement import Budget, RefinementJob
    from workers.refine_path import refine_path
    from workers.world_cache import WorldCache

    example = example_problem("can1", delicate=True)
    job = RefinementJob("cli", "cli", "pick_place", example.problem.scene, example.start,
                        example.steps, seed=2, budget=Budget(5, 20.0),
                        params=example.problem.params.to_plain())
    with WorldCache() as cache:
        result = refine_path(job, cache)
    assert result.refined, result.failure
    path = tmp_path_factory.mktemp("cli") / "policy.json"
    write_policy(policy_from_path(job, result, goal=example.goal, root_atoms=example.root_atoms),
                 path)
    return path


def _stamp(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=120, check=False)


def test_validate_json_on_a_refined_policy(policy_file):
    run = _stamp("validate", str(policy_file), "--json")
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report == {"valid": True, "covered_probability": pytest.approx(0.8),
                      "paths_checked": 2, "errors": []}


def test_validate_text_output(policy_file):
    run = _stamp("validate", str(policy_file))
    assert run.returncode == 0
    lines = dict(line.split(None, 1) for line in run.stdout.splitlines())
    assert lines["valid"] == "true" and lines["paths_checked"] == "2"
    assert "pybullet build time" not in run.stderr + run.stdout  # the simulator's banner


def test_validate_rejects_a_tampered_file_with_exit_code_1(policy_file, tmp_path):
    data = json.loads(policy_file.read_text())
    root = next(n for n in data["nodes"] if n["id"] == data["root"])
    root["edge"]["outcomes"][0]["probability"] = 0.5
    tampered = tmp_path / "tampered.json"
    tampered.write_text(json.dumps(data))
    run = _stamp("validate", str(tampered), "--json")
    assert run.returncode == 1
    report = json.loads(run.stdout)
    assert report["valid"] is False and report["covered_probability"] == 0.0
    assert report["errors"] == [
        (
            "path n0: node n0, edge (pick can1 grasp_can1 traj_pick_can1): outcome probabilities "
            "[0.5, 0.2] sum to 0.7, not 1"
        )
    ]


def test_bad_input_is_exit_code_2_naming_file_and_field(policy_file, tmp_path):
    data = json.loads(policy_file.read_text())
    data["nodes"][0]["edge"]["segments"][0]["path"][0] = "home"
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    run = _stamp("validate", str(bad))
    assert run.returncode == 2 and run.stdout == ""
    assert f"{bad}: nodes[0].edge.segments[0].path[0]: must be a list" in run.stderr
    assert "Traceback" not in run.stderr
    missing = _stamp("validate", str(tmp_path / "nope.json"), "--json")
    assert missing.returncode == 2 and "nope.json: cannot read the file" in missing.stderr
    assert "Traceback" not in missing.stderr


def test_a_scene_that_does_not_load_is_bad_input(policy_file, tmp_path):
    data = json.loads(policy_file.read_text())
    data["scene"]["robot"]["urdf"]["path"] = "no_such_robot/robot.urdf"
    bad = tmp_path / "robot.json"
    bad.write_text(json.dumps(data))
    for command in (("validate", str(bad)), ("render", str(bad), "--out", str(tmp_path / "x"))):
        run = _stamp(*command)
        assert run.returncode == 2, run.stderr
        assert f"{bad}: scene.robot.urdf: no_such_robot/robot.urdf" in run.stderr
        assert "Traceback" not in run.stderr


def test_render_writes_a_gif(policy_file, tmp_path):
    out = tmp_path / "branch.gif"
    run = _stamp("render", str(policy_file), "--out", str(out), "--branch", "0",
                 "--size", "64x48", "--max-frames", "6")
    assert run.returncode == 0, run.stderr
    assert out.read_bytes().startswith(b"GIF8")
    assert "pybullet build time" not in run.stderr + run.stdout
    assert "n0 -ok-> n1 -ok-> n3" in run.stdout


def test_render_of_a_missing_branch_is_bad_input(policy_file, tmp_path):
    run = _stamp("render", str(policy_file), "--out", str(tmp_path / "x.gif"), "--branch", "9")
    assert run.returncode == 2 and "there is no branch 9" in run.stderr
    assert "Traceback" not in run.stderr


def test_a_robot_urdf_that_is_another_shape_is_bad_input(policy_file, tmp_path):
    """A box where the robot's URDF reference should be: a one-line error naming the field,
    exit code 2 (it reached PyBullet's loader as an object without a path, a traceback)."""
    data = json.loads(policy_file.read_text())
    data["scene"]["robot"]["urdf"] = {"type": "box", "half_extents": [0.1, 0.1, 0.1]}
    bad = tmp_path / "robot-box.json"
    bad.write_text(json.dumps(data))
    run = _stamp("validate", str(bad))
    assert run.returncode == 2, run.stderr
    assert run.stderr.strip() == (f"error: {bad}: scene.robot: malformed (a robot's urdf must be "
                                  'a {"type": "urdf", ...} reference, not a box)')


def _tampered(policy_file, tmp_path, change, name="bad.json", raw=None):
    data = json.loads(policy_file.read_text())
    change(data)
    path = tmp_path / name
    path.write_text(raw if raw is not None else json.dumps(data))
    return path


def _root(data):
    return next(n for n in data["nodes"] if n["id"] == data["root"])


@pytest.mark.parametrize("change, field", [
    (lambda d: _root(d)["state"]["objects"][0][1].__setitem__(0, float("nan")),
     "nodes[0].state.objects[0][1][0]"),
    (lambda d: _root(d)["state"].__setitem__("joints", [0.1, float("nan")] + [0.0] * 5),
     "nodes[0].state.joints[1]"),
    (lambda d: d["scene"]["bodies"][1]["pose"].__setitem__(2, float("inf")),
     "scene.bodies[1].pose[2]"),
], ids=["object-pose", "joint", "body-pose"])
def test_numbers_that_are_not_finite_are_refused_naming_the_field(policy_file, tmp_path,
                                                                 change, field):
    bad = _tampered(policy_file, tmp_path, change)
    run = _stamp("validate", str(bad), "--json")
    assert run.returncode == 2 and run.stdout == "" and "Traceback" not in run.stderr
    assert run.stderr.strip() == (f"error: {bad}: {field}: every number must be finite (not "
                                  f"NaN or infinite)")


def test_a_configuration_of_the_wrong_dimension_is_refused(policy_file, tmp_path):
    bad = _tampered(policy_file, tmp_path, lambda d: _root(d)["state"].__setitem__(
        "joints", [0.0, 0.1, 0.2]))
    run = _stamp("validate", str(bad))
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert run.stderr.strip() == (f"error: {bad}: nodes[0].state.robot: 3 values, but the "
                                  f"robot 'panda' has 7")
    waypoint = _tampered(policy_file, tmp_path, lambda d: _root(d)["edge"]["segments"][0][
        "path"].__setitem__(1, [0.0] * 8), "waypoint.json")
    run = _stamp("validate", str(waypoint))
    assert run.returncode == 2
    assert "nodes[0].edge.segments[0].path[1]: 8 values, but the robot 'panda' has 7" in (
        run.stderr)


def test_a_body_without_volume_and_deep_json_are_refused(policy_file, tmp_path):
    flat = _tampered(policy_file, tmp_path, lambda d: d["scene"]["bodies"][1].__setitem__(
        "shape", {"type": "box", "half_extents": [0.1, 0.0, 0.1]}))
    run = _stamp("validate", str(flat))
    assert run.returncode == 2 and run.stderr.strip() == (
        f"error: {flat}: scene.bodies[1]: malformed (a box's y half extent must be a positive "
        f"number, not 0.0)")
    deep = _tampered(policy_file, tmp_path, lambda d: None, "deep.json",
                     raw="[" * 200_000 + "]" * 200_000)
    run = _stamp("validate", str(deep))
    assert run.returncode == 2 and "Traceback" not in run.stderr
    assert run.stderr.strip() == f"error: {deep}: not a policy file: its JSON is nested too deeply"
