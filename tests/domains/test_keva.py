"""The Keva domain: its abstract model, its problems and parameters, and solves with real
workers whose policies pass ``stamp validate``, the physics check that the structure stands
included."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from common.concrete_state import ConcreteState, Pose
from common.outcome_match import match_outcomes
from coordinator.ssp.lao import LAOStar
from domains.keva import DOMAIN
from domains.keva.scene import jittered_layout, plank_name
from domains.registry import get_domain
from tests.domains.support import acting_states, action_ref, stamp, task_of

SOLVE_TIME = 60


def test_the_domain_and_its_problems_are_listed():
    assert get_domain("keva") is DOMAIN
    run = stamp("domains", timeout=60)
    assert run.returncode == 0, run.stderr
    section = run.stdout[run.stdout.index("keva"):]
    for problem in ("3pi", "tower-12", "twisted-tower-12", "tower-24", "twisted-tower-24"):
        assert problem in section
    assert "--set p_a=<float>" in section


@pytest.mark.parametrize("setting, field", [("planks=99", "planks"), ("planks=1", "planks"),
                                            ("structure=tower-13", "structure"),
                                            ("p_a=0", "p_a"), ("jitter=0.5", "jitter")])
def test_bad_parameters_exit_2_naming_the_parameter(setting, field):
    run = stamp("solve", "keva", "--set", setting, "--time-limit", "5", timeout=60)
    assert run.returncode == 2
    assert field in run.stderr and "Traceback" not in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1, run.stderr


def test_layouts_are_seeded_and_stay_within_the_jitter():
    a, b = jittered_layout(1, 0.02), jittered_layout(2, 0.02)
    assert a == jittered_layout(1, 0.02) and a != b
    nominal = jittered_layout(0, 0.0)
    for (_, x0, y0), (_, x1, y1) in zip(nominal.feeder_xy, a.feeder_xy):
        assert abs(x1 - x0) <= 0.02 and abs(y1 - y0) <= 0.02


@pytest.mark.parametrize("problem, p_a", [("tower-4", 0.8), ("3pi", 0.8), ("tower-4", 0.3)])
def test_the_policy_is_a_chain_of_two_states_a_plank_and_its_outcomes_match_the_ppddl(problem,
                                                                                      p_a):
    """n planks: the policy acts in the start and the state holding plank 1, then for each later
    plank in two states before its pick (it is at a or at b) and one holding it (the abstract
    state does not say which feeder it came from): 2 + 3 (n - 1) states. Named outcomes match
    the model's in all of them."""
    instance = DOMAIN.build(problem, values={"p_a": p_a})
    n = len(instance.refiner_params["targets"])
    task = task_of(instance)
    solver = LAOStar(task)
    result = solver.solve(task.init, max_time=SOLVE_TIME)
    assert result.goal_probability == pytest.approx(1.0)
    states = acting_states(task, result, task.init)
    assert len(states) == 2 + 3 * (n - 1)
    for state in states:
        for action in task.applicable(state):
            match_outcomes(task, state, action, instance.outcomes(action_ref(task, action)))


def test_placement_poses_put_the_hand_on_the_side_away_from_what_was_built():
    """The second leg of a pi (standing on end, thin side along y, the first leg 9 cm away in
    x): gripped with the approach horizontal along y, not along -x (the hand would be on the
    first leg). A flat plank: approached from straight above."""
    from domains.keva.refiners import target_variants
    from workers.manip.poses import axes

    instance = DOMAIN.build("3pi")
    targets = [Pose.from_list(t) for t in instance.refiner_params["targets"]]
    variants = target_variants(targets, (0.0, 0.0))
    leg2, bar = variants[1][0], variants[2][0]
    approach = -axes(leg2.orientation)[:, 2]
    assert abs(approach[2]) < 1e-9 and abs(abs(approach[1]) - 1.0) < 1e-9
    assert -axes(bar.orientation)[:, 2] == pytest.approx((0.0, 0.0, -1.0), abs=1e-9)
    # Every variant is the target itself for a box: the same centre and the same set of axes.
    for target, poses in zip(targets, variants):
        for pose in poses:
            assert pose.position == pytest.approx(target.position)
            same = np.abs(axes(pose.orientation).T @ axes(target.orientation))
            assert same == pytest.approx(np.eye(3), abs=1e-9)


def test_the_check_simulates_the_free_planks_and_leaves_out_hidden_ones():
    from workers.stability_check import bodies

    instance = DOMAIN.build("tower-4")
    targets = [Pose.from_list(t) for t in instance.refiner_params["targets"]]
    base = instance.start
    objects = dict(base.objects) | {plank_name(2): targets[2]}
    flags = dict(base.flags) | {f"hidden:{plank_name(2)}": False}
    state = ConcreteState.make(base.robot, objects, flags=flags)
    planks, supports = bodies(instance.scene, state)
    assert sorted(b.name for b in planks) == [plank_name(0), plank_name(2)]
    assert sorted(b.name for b in supports) == ["floor", "pedestal", "table"]


def _structure_file(tmp_path: Path, planks: list[dict]) -> Path:
    path = tmp_path / "s.json"
    path.write_text(json.dumps({"name": "test", "description": "a test", "planks": planks}))
    return path


@pytest.mark.slow
def test_tower_4_is_solved_with_every_path_merged_and_validated(tmp_path):
    """4 planks: 8 paths; refining them is 2 + 4 (n - 1) - 2 = 4 n - 2 = 14 actions when every
    path meets the others after each placement (2 picks and 2 places a plank after the first,
    place-last twice), and at most 4 n = 16 if a placement once snaps the other way round."""
    out = tmp_path / "tower-4.json"
    run = stamp("solve", "keva", "--problem", "tower-4", "--seed", "3", "--workers", "2",
                "--time-limit", "120", "--json", "--out", str(out))
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report["status"] == "solved" and report["refined_paths"] == report["total_paths"] == 8
    assert 14 <= report["refined_actions"] <= 16
    check = stamp("validate", "--json", str(out))
    assert check.returncode == 0, check.stdout + check.stderr
    result = json.loads(check.stdout)
    assert result["valid"] and result["covered_probability"] == pytest.approx(1.0)
    data = json.loads(out.read_text())
    assert data["scene"]["stability"] == {"duration_s": 1.0, "tolerance_m": 0.005}


@pytest.mark.slow
def test_a_plank_placed_without_support_fails_the_stability_check(tmp_path):
    """A structure whose second plank is 2 cm above the first: refinement places it (it only
    checks collisions), and ``stamp validate`` refuses the policy: the plank falls 2 cm. The
    same structure with the plank resting on the first passes."""
    h = 0.0032
    floating = _structure_file(tmp_path, [{"xyz": [0, 0, h], "rpy_deg": [0, 0, 0]},
                                          {"xyz": [0, 0, 3 * h + 0.02], "rpy_deg": [0, 0, 90]}])
    out = tmp_path / "floating.json"
    run = stamp("solve", "keva", "--set", f"structure={floating}", "--seed", "1",
                "--workers", "1", "--time-limit", "60", "--out", str(out))
    assert run.returncode == 0, run.stderr
    check = stamp("validate", "--json", str(out))
    assert check.returncode == 1
    report = json.loads(check.stdout)
    errors = report["errors"]
    assert errors and all("plank02 moves" in e and "does not stand" in e for e in errors), errors
    assert report["covered_probability"] == 0.0  # the one path goes through the edge refused
    moved = [float(e.split("plank02 moves ")[1].split(" mm")[0]) for e in errors]
    assert all(15.0 < m < 25.0 for m in moved), moved  # it falls its 2 cm onto plank01
    resting = _structure_file(tmp_path, [{"xyz": [0, 0, h], "rpy_deg": [0, 0, 0]},
                                         {"xyz": [0, 0, 3 * h], "rpy_deg": [0, 0, 90]}])
    out2 = tmp_path / "resting.json"
    run = stamp("solve", "keva", "--set", f"structure={resting}", "--seed", "1",
                "--workers", "1", "--time-limit", "60", "--out", str(out2))
    assert run.returncode == 0, run.stderr
    assert stamp("validate", str(out2)).returncode == 0
    assert math.isfinite(json.loads(out2.read_text())["stats"]["coverage"])
