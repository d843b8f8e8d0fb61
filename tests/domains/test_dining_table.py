"""Setting a dining table: the abstract model (a policy that never overloads the tray), the
named outcomes against the PPDDL, bad parameters, and a solve with real workers whose policy
passes ``stamp validate`` with the tray carried, glasses and plates riding on it."""

from __future__ import annotations

import json

import pytest

from common.outcome_match import match_outcomes
from coordinator.ssp.lao import LAOStar
from domains.dining_table import DOMAIN
from domains.dining_table.model import fall_outcomes
from domains.registry import get_domain
from tests.domains.support import acting_states, action_ref, stamp, task_of

SOLVE_TIME = 60


def test_the_domain_and_its_problems_are_listed():
    assert get_domain("dining_table") is DOMAIN
    run = stamp("domains", timeout=60)
    assert run.returncode == 0, run.stderr
    section = run.stdout[run.stdout.index("dining_table"):]
    assert "dining-table" in section and "--set p_fall=<float>" in section


@pytest.mark.parametrize("setting, field", [("p_fall=1", "p_fall"), ("max_safe=0", "max_safe"),
                                            ("jitter=1", "jitter"), ("colour=red", "colour")])
def test_bad_parameters_exit_2_naming_the_parameter(setting, field):
    run = stamp("solve", "dining_table", "--set", setting, "--time-limit", "5", timeout=60)
    assert run.returncode == 2
    assert field in run.stderr and "Traceback" not in run.stderr
    assert len(run.stderr.strip().splitlines()) == 1, run.stderr


def test_fall_outcomes_are_independent_falls():
    """Three items at 0.2 each: 8 outcomes; nothing falls with 0.8^3 = 0.512, exactly one given
    item with 0.8^2 0.2 = 0.128, all three with 0.008 (by hand)."""
    out = {name: float(p) for name, p, _ in fall_outcomes(("plate1", "glass1", "plate2"), 0.2)}
    assert len(out) == 8 and sum(out.values()) == pytest.approx(1.0)
    assert out["ok"] == pytest.approx(0.512)
    assert out["fell_glass1"] == pytest.approx(0.128)
    assert out["fell_plate1_glass1_plate2"] == pytest.approx(0.008)


def _policy(instance):
    task = task_of(instance)
    result = LAOStar(task).solve(task.init, max_time=SOLVE_TIME)
    return task, result


@pytest.mark.parametrize("max_safe", [2, 3])
def test_the_policy_reaches_the_goal_surely_and_never_overloads_the_tray(max_safe):
    """Goal probability 1; the tray is never carried with more than ``max_safe`` items: no
    loaded carry (carry3/carry4 for 2, carry4 for 3) in any state the policy acts in, and every
    carry's count is at most ``max_safe``. Every state it acts in has outcomes matching the
    PPDDL, for every applicable action (the loaded carries included)."""
    instance = DOMAIN.build(values={"max_safe": max_safe})
    task, result = _policy(instance)
    assert result.goal_probability == pytest.approx(1.0)
    states = acting_states(task, result, task.init)
    used = [action_ref(task, result.action_for(s)) for s in states]
    assert not [a for a in used if a.schema in ("carry3", "carry4")]
    carries = [a for a in used if a.schema == "carry"]
    assert carries and all(int(a.args[2][1:]) <= max_safe for a in carries)
    for state in states:
        for action in task.applicable(state):
            match_outcomes(task, state, action, instance.outcomes(action_ref(task, action)))


def test_a_loaded_carry_is_applicable_and_its_outcomes_match_after_loading_three():
    """Load three items and pick the tray up (following the model by hand): carry3 is there,
    with the 8 named fall outcomes the PPDDL gives."""
    instance = DOMAIN.build()
    task = task_of(instance)
    names = ["(pick plate1 counter)", "(put-on-tray plate1 n0 n1)", "(pick glass1 counter)",
             "(put-on-tray glass1 n1 n2)", "(pick plate2 counter)", "(put-on-tray plate2 n2 n3)",
             "(pick-tray counter)"]
    state = task.init
    for name in names:
        action = next(a for a in task.applicable(state) if action_ref(task, a).name == name)
        state = task.transition(action, state).successors[0][1]
    loaded = [a for a in task.applicable(state) if action_ref(task, a).schema == "carry3"]
    assert [action_ref(task, a).name for a in loaded] == [
        "(carry3 counter table plate1 glass1 plate2)"]
    outcomes = instance.outcomes(action_ref(task, loaded[0]))
    assert len(outcomes) == 8
    match_outcomes(task, state, loaded[0], outcomes)


@pytest.mark.slow
def test_the_table_is_set_by_real_workers_and_the_policy_validates(tmp_path):
    out = tmp_path / "dining.json"
    run = stamp("solve", "dining_table", "--seed", "2", "--workers", "2", "--time-limit",
                "120", "--json", "--out", str(out))
    assert run.returncode == 0, run.stderr
    report = json.loads(run.stdout.strip().splitlines()[-1])
    assert report["status"] == "solved" and report["coverage"] == pytest.approx(1.0)
    check = stamp("validate", "--json", str(out))
    assert check.returncode == 0, check.stdout + check.stderr
    assert json.loads(check.stdout)["valid"]
    # On the file: every carry holds the tray with at most two items riding on it, and two
    # carries out of the counter do carry two.
    data = json.loads(out.read_text())
    riding = []
    for node in data["nodes"]:
        edge = node.get("edge")
        if edge and edge["action"]["schema"] == "carry":
            state = node["state"]
            assert state["held"][0] == "tray"
            riding.append(sorted(n for n, on, _ in state.get("resting", []) if on == "tray"))
    assert len(riding) == 3 and all(len(r) <= 2 for r in riding), riding
    assert sorted(len(r) for r in riding) == [0, 2, 2], riding
