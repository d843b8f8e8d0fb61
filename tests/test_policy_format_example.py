"""``docs/examples/policy-example.json`` and what ``docs/policy-format.md`` says of it.

The file is a real ``stamp solve`` output (the doc's section "A walk through the example file"
gives the command). Checked here:

- ``stamp validate`` on it says valid, and prints what the doc quotes;
- it is byte for byte what the writer writes of what the reader reads (not hand-edited);
- every statement of the walk-through that names a value is a :data:`CLAIMS` entry, checked
  against the file, and the walk-through names no number outside a claim: a changed file or a
  changed sentence fails instead of drifting;
- the values the format sections quote from such a file (the Panda's Franka joint limits, the
  find-the-can placeholder pose, the keys of ``stats``, the URDF numbers) agree with it.

The doc's JSON examples and its Python example are ``tests/workers/test_policy_file_docs.py``'s.
"""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

import pybullet_data
import pytest

from common.policy_file import CONVENTIONS, iter_paths, policy_to_plain, read_policy

ROOT = Path(__file__).resolve().parent.parent
DOC = ROOT / "docs" / "policy-format.md"
EXAMPLE = ROOT / "docs" / "examples" / "policy-example.json"
SECTION = "## A walk through the example file"


def _squash(text: str) -> str:
    """Whitespace runs (line breaks of the doc included) as one space."""
    return " ".join(text.split())


def _doc() -> str:
    return DOC.read_text()


def walk_through() -> str:
    """The walk-through section, whitespace squashed."""
    text = _doc()
    assert text.count(SECTION) == 1, f"the doc has no section {SECTION!r}"
    body = text.split(SECTION, 1)[1]
    return _squash(re.split(r"^## ", body, maxsplit=1, flags=re.MULTILINE)[0])


def _section(title: str) -> str:
    """A ``## `` section of the doc (its first line starting with ``title``), squashed."""
    body = _doc().split(f"\n## {title}", 1)[1]
    return _squash(re.split(r"^## ", body, maxsplit=1, flags=re.MULTILINE)[0])


# -- the file ---------------------------------------------------------------------------------


class Example:
    """The example file as JSON, with look-ups by node id."""

    def __init__(self, path: Path) -> None:
        self.text = path.read_text()
        self.data = json.loads(self.text)
        self.nodes = {n["id"]: n for n in self.data["nodes"]}
        self.scene = self.data["scene"]
        self.robot = self.scene["robot"]
        self.stats = self.data["stats"]

    def node(self, i: int) -> dict:
        return self.nodes[i]

    def state(self, i: int) -> dict:
        return self.nodes[i]["state"]

    def edge(self, i: int) -> dict:
        return self.nodes[i]["edge"]

    def objects(self, i: int) -> dict[str, list[float]]:
        return dict(self.state(i)["objects"])

    def flags(self, i: int) -> dict:
        return dict(self.state(i)["flags"])

    def body(self, name: str) -> dict:
        (body,) = [b for b in self.scene["bodies"] if b["name"] == name]
        return body

    def outcomes(self, i: int) -> list[tuple[str, float, int]]:
        return [(o["name"], o["probability"], o["child"]) for o in self.edge(i)["outcomes"]]

    def segments(self, i: int) -> list[tuple[str | None, int]]:
        """``(held object or None, number of waypoints)`` of each segment of node ``i``'s edge."""
        return [(s["held"] and s["held"][0], len(s["path"])) for s in self.edge(i)["segments"]]

    def trajectory_end(self, i: int) -> list[float]:
        return self.edge(i)["segments"][-1]["path"][-1]


@pytest.fixture(scope="module")
def example() -> Example:
    return Example(EXAMPLE)


@pytest.fixture(scope="module")
def validated() -> tuple[int, dict]:
    """``stamp validate --json`` on the example: exit code and report."""
    run = subprocess.run([sys.executable, "-m", "cli", "validate", str(EXAMPLE), "--json"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300, check=False)
    lines = run.stdout.strip().splitlines()
    assert lines, f"stamp validate printed nothing (exit {run.returncode}): {run.stderr[-2000:]}"
    return run.returncode, json.loads(lines[-1])


def test_stamp_validate_says_the_example_is_valid(validated):
    code, report = validated
    assert code == 0, report
    assert report["valid"] is True and report["errors"] == [], report


def test_the_example_is_as_the_writer_writes_it(example):
    """A file the writer wrote reads back and writes again to the same bytes (floats exact,
    fields in the writer's order): the example has not been edited by hand."""
    policy = read_policy(EXAMPLE)
    assert json.dumps(policy_to_plain(policy), indent=1, allow_nan=False) + "\n" == example.text
    assert example.data["conventions"] == CONVENTIONS


# -- the walk-through's claims ------------------------------------------------------------------


def _close(a, b, tol: float = 1e-9) -> bool:
    return len(a) == len(b) and all(math.isclose(x, y, abs_tol=tol) for x, y in zip(a, b))


def _backticked_json(snippet: str):
    """The JSON value of the last backticked span of ``snippet``."""
    return json.loads(re.findall(r"`([^`]+)`", snippet)[-1])


def _command(f: Example) -> None:
    words = COMMAND.split()
    assert words[:2] == ["stamp", "solve"]
    opts = dict(zip(words[3::2], words[4::2]))
    assert words[2] == f.data["problem"]["domain"]
    assert opts["--problem"] == f.data["problem"]["name"]
    assert int(opts["--seed"]) == f.stats["seed"]
    assert ROOT / opts["--out"] == EXAMPLE
    assert f.stats["status"] == "solved" and f.stats["time_s"] < float(opts["--time-limit"])


def _bodies(f: Example) -> None:
    bodies = f.scene["bodies"]
    assert len(bodies) == 11
    fixed = [b["name"] for b in bodies if not b["movable"]]
    assert fixed == ["floor", "pedestal", "plinth", "middle_shelf", "top_panel", "side_left",
                     "side_right", "back_panel"]
    assert all(b["shape"]["type"] == "box" for b in bodies if not b["movable"])
    movable = [(b["name"], b["shape"]["type"]) for b in bodies if b["movable"]]
    assert movable == [("upper_drawer", "box"), ("lower_drawer", "box"), ("can", "cylinder")]
    can = f.body("can")["shape"]
    assert (can["radius"], can["height"]) == (0.03, 0.12)
    pedestal = f.body("pedestal")
    top = pedestal["pose"][2] + pedestal["shape"]["half_extents"][2]
    assert top <= f.robot["base_pose"][2] + 1e-9  # under the robot


def _robot_kind(f: Example) -> None:
    assert f.robot["name"] == "panda" and f.robot["kind"] == "fixed"
    assert f.robot["base_pose"] == [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]


def _joints_and_limits(f: Example) -> None:
    assert len(f.robot["active_joints"]) == 7
    assert f.robot["joint_limits"] == franka_limits_quoted()


def _goal(f: Example) -> None:
    goal = f.data["goal"]
    assert goal["atoms"] == ["(holding can)"]
    assert goal["conditions"] == [{"type": "held", "object": "can"}]


def _node_counts(f: Example) -> None:
    assert sorted(f.nodes) == list(range(7))
    edges = [n["edge"] for n in f.data["nodes"] if n["edge"] is not None]
    assert len(edges) == 5 and all(e["refined"] for e in edges)
    leaves = {n["id"]: n["leaf"] for n in f.data["nodes"] if n["edge"] is None}
    assert leaves == {3: "goal", 6: "goal"}


def _root_state(f: Example) -> None:
    assert f.data["root"] == 0
    state = f.state(0)
    assert state["joints"] == f.robot["home"] and state["base"] is None
    movable = {b["name"] for b in f.scene["bodies"] if b["movable"]}
    assert set(f.objects(0)) == movable


def _placeholder(f: Example) -> None:
    quoted = _backticked_json(CLAIM_PLACEHOLDER.split(" (the file has")[0])
    assert _close(f.objects(0)["can"], quoted) and _close(f.body("can")["pose"], quoted)
    assert f.objects(0)["can"][2] == -0.7999999999999999 and "-0.7999999999999999" in f.text


def _open_upper(f: Example) -> None:
    edge = f.edge(0)
    assert edge["name"] == "(open upper can prior)"
    assert f.segments(0) == [(None, 3), ("upper_drawer", 9), (None, 4)]
    assert edge["segments"][1]["held"][1] == dict(edge["values"])["lip_grasp"]


def _children_of_root(f: Example) -> None:
    end = f.trajectory_end(0)
    for child in (1, 2):
        assert _close(f.state(child)["joints"], end, 1e-6)
        assert f.state(child)["held"] is None
        assert f.objects(child)["upper_drawer"] == f.objects(1)["upper_drawer"]
    # released out of the cabinet: the drawer moved towards the robot
    assert f.objects(1)["upper_drawer"][0] < f.body("upper_drawer")["pose"][0] - 0.1


def _reveal_upper(f: Example) -> None:
    can = f.objects(1)["can"]
    assert round(can[2], 3) == 0.457 and can != f.objects(0)["can"]
    assert can[2] > f.objects(1)["upper_drawer"][2]  # on the drawer, not under the floor
    assert f.flags(1)["hidden:can"] is False
    assert f.objects(2)["can"] == f.objects(0)["can"] and f.flags(2)["hidden:can"] is True


def _pick_upper(f: Example) -> None:
    assert f.edge(1)["name"] == "(pick can upper)"
    assert f.segments(1) == [(None, 4), ("can", 2)]
    grasp = f.edge(1)["segments"][1]["held"][1]
    assert _close(grasp[:3], [0.0, 0.0, 0.035], 1e-3)


def _goal_leaf_3(f: Example) -> None:
    assert f.outcomes(1) == [("ok", 1.0, 3)] and f.node(3)["leaf"] == "goal"
    assert f.state(3)["held"][0] == "can" and "can" not in f.objects(3)


def _close_upper(f: Example) -> None:
    assert f.edge(2)["name"] == "(close upper)" and f.outcomes(2) == [("ok", 1.0, 4)]


def _open_lower(f: Example) -> None:
    assert f.edge(4)["name"] == "(open lower can known)"
    assert [held for held, _ in f.segments(4)] == [None, "lower_drawer", None]
    assert f.segments(4)[1][1] == 11
    assert f.outcomes(4) == [("found", 1.0, 5)]


def _reveal_lower(f: Example) -> None:
    assert f.flags(4)["hidden:can"] is True and f.objects(4)["can"] == f.objects(0)["can"]
    assert round(f.objects(5)["can"][2], 3) == 0.227 and f.flags(5)["hidden:can"] is False


def _pick_lower(f: Example) -> None:
    assert f.edge(5)["name"] == "(pick can lower)" and f.outcomes(5) == [("ok", 1.0, 6)]
    assert f.node(6)["leaf"] == "goal"


def _paths(f: Example) -> None:
    paths = [(p.label(), round(p.probability, 12)) for p in iter_paths(read_policy(EXAMPLE))]
    assert paths == [("n0 -found-> n1 -ok-> n3", 0.6),
                     ("n0 -empty-> n2 -ok-> n4 -found-> n5 -ok-> n6", 0.4)]


def _stats(f: Example) -> None:
    s = f.stats
    assert (s["coverage"], s["goal_probability"], s["status"]) == (1.0, 1.0, "solved")
    assert (s["refined_paths"], s["total_paths"]) == (2, 2)
    assert s["dag_nodes"] == 7 == len(f.nodes)
    assert s["refined_actions"] == 5
    assert not [n for n in f.data["nodes"] if n["leaf"] == "open"]  # nothing left open


COMMAND = ("stamp solve find_the_can --problem find-the-can --seed 0 --workers 1 "
           "--time-limit 120 --out docs/examples/policy-example.json")
VALIDATE_OUTPUT = '`{"valid": true, "covered_probability": 1.0, "paths_checked": 2, "errors": []}`'
CLAIM_PLACEHOLDER = ("the can at its placeholder `[0.8, 0.0, -0.8, 0.0, 0.0, 0.0, 1.0]` (the file "
                     "has `-0.7999999999999999`: floats are written as computed)")
CLAIM_PROBLEM = ('`{"domain": "find_the_can", "name": "find-the-can", '
                 '"key": "find_the_can/find-the-can/e0121021b56654e5"}`')
CLAIM_URDF = '`urdf` `{"type": "urdf", "path": "franka_panda/panda.urdf", "scale": 1.0}`'
CLAIM_HOME = "`home` `[0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785]`"
CLAIM_METADATA = '`metadata` is `[["name", "find_the_can"]]`; there are no `resources`'
CLAIM_FLAGS = 'and `flags` `[["hidden:can", true]]`'

Check = Callable[[Example, dict], None]
"""A claim's check: the example file and the report ``stamp validate --json`` printed."""


def _ok(condition: bool) -> None:
    assert condition, "the file does not hold what the walk-through says"


def _on_file(check: Callable[[Example], None]) -> Check:
    return lambda f, report: check(f)


def _validate_output(f: Example, report: dict) -> None:
    assert report == _backticked_json(VALIDATE_OUTPUT)


def _covered(f: Example, report: dict) -> None:
    assert (report["covered_probability"], report["paths_checked"]) == (1.0, 2)
    # the solver's claim in stats agrees with the validator's figure
    assert math.isclose(report["covered_probability"], f.stats["coverage"], abs_tol=1e-9)


CLAIMS: dict[str, Check] = {
    # a snippet of the walk-through (whitespace squashed): its check
    COMMAND: _on_file(_command),
    "`stamp validate docs/examples/policy-example.json --json` prints " + VALIDATE_OUTPUT:
        _validate_output,
    '`"format": "stamp-policy/2"`': _on_file(lambda f: _ok(f.data["format"] == "stamp-policy/2")),
    CLAIM_PROBLEM: _on_file(lambda f: _ok(f.data["problem"] == _backticked_json(CLAIM_PROBLEM))),
    "`root` is `0`": _on_file(lambda f: _ok(f.data["root"] == 0)),
    ("11 bodies. 8 fixed boxes: `floor`, `pedestal` (under the robot) and the cabinet (`plinth`, "
     "`middle_shelf`, `top_panel`, `side_left`, `side_right`, `back_panel`); 2 movable boxes, "
     "`upper_drawer` and `lower_drawer`; the movable cylinder `can` (radius 0.03 m, height "
     "0.12 m)"): _on_file(_bodies),
    "The robot is the Panda, `kind` `fixed` at the origin": _on_file(_robot_kind),
    CLAIM_URDF: _on_file(lambda f: _ok(f.robot["urdf"] == _backticked_json(CLAIM_URDF))),
    "7 active joints with the Franka `joint_limits` above": _on_file(_joints_and_limits),
    "the fingers pinned at 0.04 m": _on_file(lambda f: _ok(
        [v for _, v in f.robot["fixed_joint_values"]] == [0.04, 0.04])),
    "`ee_link` `panda_grasptarget`": _on_file(lambda f: _ok(
        f.robot["ee_link"] == "panda_grasptarget")),
    CLAIM_HOME: _on_file(lambda f: _ok(f.robot["home"] == _backticked_json(CLAIM_HOME))),
    CLAIM_METADATA: _on_file(lambda f: _ok(
        f.scene["metadata"] == [["name", "find_the_can"]] and "resources" not in f.scene)),
    ('**Goal**: `"atoms": ["(holding can)"]` and one condition, '
     '`{"type": "held", "object": "can"}`'): _on_file(_goal),
    "7 nodes, ids 0 to 6; 5 edges, all refined; 2 `goal` leaves, `n3` and `n6`":
        _on_file(_node_counts),
    ("`n0`, the root: the joints at `home`, `base` `null` (a fixed robot), every movable body in "
     "`objects`"): _on_file(_root_state),
    CLAIM_PLACEHOLDER: _on_file(_placeholder),
    CLAIM_FLAGS: _on_file(lambda f: _ok(f.flags(0) == dict(_backticked_json(CLAIM_FLAGS)))),
    ("Its edge `(open upper can prior)` has 3 segments: `held` `null` (3 waypoints, to the "
     "drawer's lip), `upper_drawer` with the grasp `lip_grasp` of `values` (9 waypoints, the "
     "drawer pulled out), `null` again (4 waypoints, released, the gripper backs off)"):
        _on_file(_open_upper),
    "Outcomes: `found` (0.6) to `n1`, `empty` (0.4) to `n2`": _on_file(lambda f: _ok(
        f.outcomes(0) == [("found", 0.6, 1), ("empty", 0.4, 2)])),
    "Both children start at the trajectory's end, the drawer where it was released":
        _on_file(_children_of_root),
    ("`n1` reveals the can standing on the open upper drawer (z = 0.457 m) and has `hidden:can` "
     "`false`; `n2` keeps it at the placeholder, `hidden:can` `true`"): _on_file(_reveal_upper),
    ("`n1`: `(pick can upper)`, 2 segments: `null` (4 waypoints), then `can` (2 waypoints, "
     "lifting it) with a grasp that puts the can's centre 0.035 m along the end-effector's z"):
        _on_file(_pick_upper),
    ("Outcome `ok` (1.0) to `n3`, a goal leaf: its `held` is the can, which its `objects` no "
     "longer lists"): _on_file(_goal_leaf_3),
    "`n2`: `(close upper)`, outcome `ok` (1.0) to `n4`": _on_file(_close_upper),
    ("`(open lower can known)`, which holds `lower_drawer` in its middle segment of 11 "
     "waypoints; outcome `found` (1.0) to `n5`"): _on_file(_open_lower),
    "the can revealed on the lower drawer (z = 0.227 m)": _on_file(_reveal_lower),
    "`(pick can lower)`, outcome `ok` (1.0) to `n6`, a goal leaf": _on_file(_pick_lower),
    ("`n0 -found-> n1 -ok-> n3` (probability 0.6) and "
     "`n0 -empty-> n2 -ok-> n4 -found-> n5 -ok-> n6` (probability 0.4)"): _on_file(_paths),
    "`covered_probability` 1.0 over 2 paths checked": _covered,
    ("`coverage` 1.0 and `goal_probability` 1.0 (nothing is left open; `status` `solved`), "
     "`refined_paths` 2 of `total_paths` 2, `dag_nodes` 7, `refined_actions` 5"): _on_file(_stats),
}


def test_every_claim_is_in_the_walk_through():
    text = walk_through()
    missing = [c for c in CLAIMS if _squash(c) not in text]
    assert not missing, f"claims the walk-through no longer makes (update CLAIMS): {missing}"


def test_the_walk_through_names_no_value_that_no_claim_checks():
    """Every number the walk-through gives is inside a claim: a new statement needs a check."""
    rest = walk_through()
    for claim in sorted(CLAIMS, key=len, reverse=True):
        rest = rest.replace(_squash(claim), " ")
    unchecked = re.findall(r"[^\s]*\d[^\s]*", rest)
    assert not unchecked, f"values the walk-through names without a claim: {unchecked}"


@pytest.mark.parametrize("claim", list(CLAIMS), ids=[c[:50] for c in CLAIMS])
def test_each_claim_holds_in_the_file(claim, example, validated):
    CLAIMS[claim](example, validated[1])


# -- values the format sections quote ---------------------------------------------------------


def franka_limits_quoted() -> list[list[float]]:
    """The Panda's joint ranges as the Scene section quotes them (joint 1 to 7)."""
    quoted = re.findall(r"joint (\d) \[(-?[\d.]+), (-?[\d.]+)\]", _section("Scene"))
    assert [int(j) for j, _, _ in quoted] == list(range(1, 8)), quoted
    return [[float(lo), float(hi)] for _, lo, hi in quoted]


def test_the_quoted_franka_limits_are_the_files(example):
    assert example.robot["joint_limits"] == franka_limits_quoted()


def _panda_urdf() -> ET.Element:
    return ET.parse(Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf").getroot()


def test_the_quoted_urdf_numbers_are_the_urdfs():
    """The Scene section: the URDF allows joint 1 to ±2.9671 and joint 4 up to 0 (wider than
    the file's limits); panda_link0's inertial origin is at (0, 0, 0.05)."""
    scene = _section("Scene")
    assert "allows joint 1 ±2.9671, joint 4 up to 0" in scene
    assert "inertial origin at `(0, 0, 0.05)`" in scene
    urdf = _panda_urdf()
    limits = {j.get("name"): j.find("limit") for j in urdf.iter("joint")}
    assert float(limits["panda_joint1"].get("upper")) == 2.9671
    assert float(limits["panda_joint1"].get("lower")) == -2.9671
    assert float(limits["panda_joint4"].get("upper")) == 0.0
    link0 = next(link for link in urdf.iter("link") if link.get("name") == "panda_link0")
    xyz = [float(v) for v in link0.find("inertial").find("origin").get("xyz").split()]
    assert xyz == [0.0, 0.0, 0.05]


def test_the_quoted_placeholder_is_the_files(example):
    """Hidden objects: "find_the_can: `[0.8, 0.0, -0.8, 0, 0, 0, 1]`, under the floor"."""
    nodes = _section("Nodes")
    quoted = re.search(r"find_the_can: `(\[[^`]+\])`, under the floor", nodes)
    assert quoted, "the Hidden objects paragraph no longer quotes the placeholder"
    placeholder = json.loads(quoted.group(1))
    assert _close(example.body("can")["pose"], placeholder)
    floor = example.body("floor")
    floor_bottom = floor["pose"][2] - floor["shape"]["half_extents"][2]
    can_top = placeholder[2] + example.body("can")["shape"]["height"] / 2
    assert can_top < floor_bottom  # under the floor, touching nothing


def test_the_stats_table_names_the_keys_stamp_solve_writes(example):
    """The Top level section's table of ``stats`` keys is the keys of a ``stamp solve`` file."""
    top = _doc().split("\n## Top level", 1)[1].split("\n## ", 1)[0]
    table = top.split("`stats`, as `stamp solve --out` writes it", 1)[1]
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    keys = {k for row in rows for k in re.findall(r"`([a-z_]+)`", row.split("|")[1])}
    assert keys == set(example.stats)


def test_the_coverage_key_is_named_coverage(example):
    """What an independent checker compares ``stamp validate``'s ``covered_probability`` with."""
    assert "| `coverage` | the solver's claim" in _doc()
    assert "coverage" in example.stats and "covered_probability" not in example.stats
