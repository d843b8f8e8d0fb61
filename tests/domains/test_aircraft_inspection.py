"""Aircraft inspection: the belief model against Bayes' rule computed directly, the named
outcomes against the PPDDL, and whole solves with real workers whose policy files validate,
including the battery: a first plan that only refinement can find unfundable is replanned
through the dock, and a policy file that lies about the battery is refused."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from common.outcome_match import match_outcomes
from common.policy_file import policy_to_plain, read_policy, write_policy
from common.problem import DomainError
from coordinator.embedded import run_solve
from coordinator.policy_export import policy_file
from coordinator.solve_types import SolveOptions
from domains.aircraft_inspection.model import found_probability
from domains.aircraft_inspection.scene import spot_names
from domains.registry import get_domain
from tests.domains.support import action_ref, task_of

DOMAIN = get_domain("aircraft_inspection")


def posterior_found(n: int, missed: list[int], spot: int, q: float) -> float:
    """P(the sensor finds the fault at ``spot``) after inspections of the spots in ``missed``
    came up clear: Bayes' rule over the parts, one by one (a uniform prior)."""
    weight = [1.0 / n] * n
    for m in missed:
        weight = [w * (q if i == m else 1.0) for i, w in enumerate(weight)]
        total = sum(weight)
        weight = [w / total for w in weight]
    return (1.0 - q) * weight[spot]


@settings(max_examples=60, deadline=None)
@given(st.integers(3, 8), st.floats(0.0, 0.9), st.data())
def test_the_found_probability_is_bayes_rule_within_a_round(n, q, data):
    k = data.draw(st.integers(0, n - 1))
    cleared = data.draw(st.permutations(range(n)))[:k]
    spot = next(i for i in range(n) if i not in cleared)
    assert float(found_probability(n, k, q)) == pytest.approx(
        posterior_found(n, cleared, spot, q), abs=1e-11)


def test_a_round_that_missed_everywhere_leaves_a_uniform_posterior():
    # After one miss at every spot, the next inspection finds the fault as at the start.
    assert posterior_found(6, [0, 1, 2, 3, 4, 5], 2, 0.1) == pytest.approx(0.9 / 6)
    assert float(found_probability(6, 0, 0.1)) == pytest.approx(0.15)
    assert float(found_probability(6, 5, 0.1)) == pytest.approx(0.9 / 1.5)


@pytest.mark.parametrize("values", [{"n_locations": 4}, {"n_locations": 5, "rounds": 2},
                                    {"n_locations": 3, "drift": 0.0, "q": 0.0}])
def test_named_outcomes_match_the_ppddl_in_every_reachable_state(values):
    instance = DOMAIN.build(values=values)
    task = task_of(instance)
    seen, stack, checked = {task.init}, [task.init], 0
    while stack:
        state = stack.pop()
        for action in task.applicable(state):
            for m in match_outcomes(task, state, action, instance.outcomes(
                    action_ref(task, action))):
                checked += 1
                if m.successor not in seen:
                    seen.add(m.successor)
                    stack.append(m.successor)
    assert checked > 50 and len(seen) > 20


def test_spots_have_distinct_part_names_and_the_problems_are_listed():
    assert spot_names(4) == ("nose", "left_wing", "tail", "right_wing")
    assert all(len(set(spot_names(n))) == n for n in range(3, 9))
    names = {p.name for p in DOMAIN.problems}
    assert {"aircraft-4", "aircraft-6", "aircraft-8", "aircraft-6-q0.05",
            "aircraft-6-q0.15"} <= names


@pytest.mark.parametrize("values, field", [({"n_locations": 9}, "n_locations"),
                                           ({"q": 1.0}, "q"), ({"battery": -0.1}, "battery")])
def test_bad_parameters_name_the_parameter(values, field):
    with pytest.raises(DomainError) as err:
        DOMAIN.build(values=values)
    assert err.value.field == field and field in str(err.value)


def _solve(problem: str, tmp_path: Path, **options):
    instance = DOMAIN.build(problem, seed=1)
    summary, solve = run_solve(instance, SolveOptions(seed=1, time_limit=90.0, **options),
                               workers=2)
    out = tmp_path / "policy.json"
    write_policy(policy_file(solve), out)
    return summary, out


@pytest.fixture(scope="module")
def low_battery(tmp_path_factory):
    return _solve("aircraft-4-low-battery", tmp_path_factory.mktemp("low"))


@pytest.mark.slow
def test_an_empty_battery_is_learned_and_the_uav_charges_first(low_battery):
    from workers.validate import validate_file

    summary, out = low_battery
    assert summary["status"] == "solved", summary
    policy = read_policy(out)
    root = policy.index[policy.root]
    # The first plan flies straight off; refinement says the battery cannot fund it, the
    # fact is learned at the root, and the policy charges before it goes.
    learned = [row for row in dict(policy.stats)["prg"] if row["facts"]]
    assert any(row["facts"] == ["(battery-low)"] and row["depth"] == 0 for row in learned)
    assert root.edge.action.schema == "charge"
    assert "(battery-low)" in root.atoms
    report = validate_file(out, jobs=2)
    assert report.valid, report.errors[:3]
    assert report.covered_probability == pytest.approx(summary["coverage"], abs=1e-9)
    assert summary["goal_probability"] > 0.85


def _tampered(out: Path, tmp_path: Path, change) -> list[str]:
    from workers.validate import validate_file

    data = json.loads(out.read_text())
    change(data)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(data))
    return list(validate_file(bad, jobs=2).errors)


def _first_edge(data, schema, outcome=None):
    for node in data["nodes"]:
        edge = node["edge"]
        if edge and edge["refined"] and edge["action"]["schema"] == schema and (
                outcome is None or any(o["name"] == outcome for o in edge["outcomes"])):
            return node, edge
    raise AssertionError(f"no refined {schema}")


@pytest.mark.slow
def test_a_policy_that_lies_about_the_battery_or_drifts_through_the_aircraft_is_refused(
        low_battery, tmp_path):
    _, out = low_battery
    policy = policy_to_plain(read_policy(out))

    def overstate_a_charge(data):
        _, edge = _first_edge(data, "fly")
        child = next(n for n in data["nodes"] if n["id"] == edge["outcomes"][0]["child"])
        child["state"]["flags"] = [[k, v + 0.05 if k == "battery" else v]
                                   for k, v in child["state"]["flags"]]

    errors = _tampered(out, tmp_path, overstate_a_charge)
    assert any("battery is stated" in e for e in errors), errors

    def a_battery_ten_times_weaker(data):
        data["scene"]["resources"][0]["per_metre"] *= 10

    errors = _tampered(out, tmp_path, a_battery_ten_times_weaker)
    assert any("battery runs out" in e for e in errors), errors

    def drift_through_the_fuselage(data):
        _, edge = _first_edge(data, "fly", "drifted")
        drift = next(o for o in edge["outcomes"] if o["name"] == "drifted")
        path = drift["segments"][0]["path"]
        centre = next(b for b in data["scene"]["bodies"] if b["name"] == "fuselage")["pose"]
        path.insert(1, [centre[0], centre[1], centre[2], 0.0])

    errors = _tampered(out, tmp_path, drift_through_the_fuselage)
    assert any("outcome drifted: motion segment 0" in e and "collision" in e
               for e in errors), errors

    def a_drift_that_does_not_start_where_the_flight_ended(data):
        _, edge = _first_edge(data, "fly", "drifted")
        drift = next(o for o in edge["outcomes"] if o["name"] == "drifted")
        drift["segments"][0]["path"][0][2] += 0.3

    errors = _tampered(out, tmp_path, a_drift_that_does_not_start_where_the_flight_ended)
    assert any("motion segment 0 starts 0.3 away from the end of the trajectory" in e
               for e in errors), errors
    assert policy["format"] == "stamp-policy/2"


@pytest.mark.slow
def test_every_branch_keeps_the_dock_in_reach(low_battery):
    """On every refined edge, the battery left at each child covers the flight home that the
    refiners keep (each child's level is at least what flying its path to the dock uses)."""
    _, out = low_battery
    policy = read_policy(out)
    battery = policy.scene.resources[0]
    levels = [n.state.flag("battery") for n in policy.nodes if n.state is not None]
    assert min(levels) >= 0.0 and max(levels) <= battery.capacity
    # A straight flight home is a lower bound on any flight home.
    dock = policy.scene.robot.base_pose.position
    for n in policy.nodes:
        if n.state is not None and n.state.robot.base is not None:
            home = math.dist(n.state.robot.base.position, dock) * battery.per_metre
            assert n.state.flag("battery") >= home - 1e-9, n.id


@pytest.mark.slow
def test_the_default_camera_frames_the_whole_hangar_and_the_uav(low_battery, tmp_path):
    from PIL import Image

    from workers.render import render_branch

    _, out = low_battery
    result = render_branch(read_policy(out), tmp_path / "f.png", branch=0, max_frames=4)
    for name in result.files:
        image = Image.open(name).convert("RGB")
        pixels = [image.getpixel((x, y)) for y in range(image.height) for x in range(image.width)]
        background = sum(1 for px in pixels if min(px) >= 250) / len(pixels)
        uav = sum(1 for r, g, b in pixels if r > 180 and 60 < g < 150 and b < 60)
        # The hangar's floor and walls fill most of the view (nothing clipped away by the far
        # plane), and the orange UAV is in it. How much depends on the route the solve took:
        # 0.53 of the pixels were background on one run, under 0.5 on most.
        assert background < 0.6, (name, background)
        assert uav > 0, name


@pytest.mark.slow
def test_a_flight_a_full_battery_cannot_fund_is_out_of_range_not_a_low_battery():
    import time
    from dataclasses import replace

    from common.refinement import ActionRef
    from domains.aircraft_inspection.refiners import make_refiners
    from workers.concretize import Failure
    from workers.refiner import RefineContext
    from workers.world_cache import build_pybullet

    instance = DOMAIN.build("aircraft-4", values={"range_m": 20.0})
    world, close = build_pybullet(instance.scene)
    try:
        fly = make_refiners(world, instance.refiner_params)["fly"]
        action = ActionRef("fly", ("dock", "nose", "left_wing"))

        def first(state):
            ctx = RefineContext(time.perf_counter() + 20.0, 0, 2.0)
            return next(iter(fly.generate(state, action, instance.outcomes(action), ctx)))

        # The nose is 13 m from the dock: there and back is more than 20 m of range.
        full = first(instance.start)
        assert isinstance(full, Failure) and full.facts[0].startswith("(out-of-range "), full
        half = replace(instance.start, flags=tuple(
            (k, 0.5 if k == "battery" else v) for k, v in instance.start.flags))
        low = first(half)
        assert isinstance(low, Failure) and low.facts == ("(battery-low)",), low
    finally:
        close()
