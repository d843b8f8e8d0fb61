"""A base yaw wraps at ±pi: straight motions turn the shorter way in the planner, the
validator's replay and the policy file's definition (common.straight_motion)."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from common.straight_motion import angle_delta, deltas, lerp, wrap_angle
from workers.edge_replay import substeps
from workers.motion import interpolate, motion_is_valid, path_is_valid, plan_motion

angles = st.floats(-math.pi, math.pi)


@given(angles, angles, st.floats(0.0, 1.0))
def test_the_shorter_turn_stays_in_range_and_is_never_longer_than_half_a_turn(a, b, t):
    d = angle_delta(a, b)
    assert -math.pi < d <= math.pi + 1e-12
    assert math.isclose(math.cos(a + d), math.cos(b), abs_tol=1e-9)
    assert math.isclose(math.sin(a + d), math.sin(b), abs_tol=1e-9)
    (q,) = lerp([a], [d], t, (0,))
    assert -math.pi <= q <= math.pi


def test_from_3_1_to_minus_3_1_is_a_turn_of_0_083_rad():
    assert deltas((0.0, 3.1), (0.0, -3.1), (1,)) == pytest.approx([0.0, 2 * math.pi - 6.2])
    assert deltas((0.0, 3.1), (0.0, -3.1)) == pytest.approx([0.0, -6.2])  # not wrapped
    assert wrap_angle(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    # The replay's 0.01 rad steps: 9 of them, not 620.
    assert substeps((0, 0, 0, 3.1), (0, 0, 0, -3.1), (0.005, 0.005, 0.005, 0.01), (3,)) == 9


def _near_pi_only(q):
    return abs(q[-1]) > 3.0


def test_a_motion_across_pi_is_checked_only_near_pi():
    assert motion_is_valid((3.1,), (-3.1,), _near_pi_only, (0.01,), (0,))
    assert not motion_is_valid((3.1,), (-3.1,), _near_pi_only, (0.01,))
    states = list(interpolate(((3.1,), (-3.1,)), (0.01,), (0,)))
    assert len(states) == 10 and all(abs(q[0]) > 3.0 for q in states)


def _wall_unless_turned_round(q):
    x, yaw = q
    return not (0.4 < x < 0.6 and abs(yaw) < 2.5)


def test_the_planner_turns_through_pi_when_that_is_the_way():
    limits = ((0.0, 1.0), (-math.pi, math.pi))
    r = plan_motion((0.1, 2.9), (0.9, -2.9), _wall_unless_turned_round, limits, max_time=2.0,
                    seed=3, wrapped=(1,))
    assert r.solved and r.planner == "direct"  # 0.48 rad through pi, clear of the wall
    r = plan_motion((0.1, 0.0), (0.9, 0.0), _wall_unless_turned_round, limits, max_time=5.0,
                    seed=3, resolution=(0.02, 0.05), wrapped=(1,))
    assert r.solved and r.planner == "RRTConnect"
    assert path_is_valid(r.path, _wall_unless_turned_round, (0.01, 0.01), (1,))
    # The same path read without wrapping would swing through the wall somewhere, or never
    # came near pi: the planner used the SO(2) turn.
    crossing = [q for q in interpolate(r.path, (0.01, 0.01), (1,)) if 0.4 < q[0] < 0.6]
    assert crossing and all(abs(q[1]) >= 2.5 for q in crossing)


def test_a_battery_pays_for_metres_and_for_the_shorter_turn():
    from common.scene import Resource, uav_robot

    battery = Resource("battery", 1.0, per_metre=0.1, per_radian=0.5)
    # 5 m (a 3-4-5 triangle) and a turn of 2 pi - 6.2 rad through pi: 0.5 + 0.0416.
    path = [(0.0, 0.0, 1.0, 3.1), (3.0, 4.0, 1.0, -3.1)]
    assert battery.used(uav_robot(), path) == pytest.approx(0.5 + 0.5 * (2 * math.pi - 6.2))
    assert battery.used(uav_robot(), path[:1]) == 0.0
    with pytest.raises(ValueError, match="per_metre"):
        Resource("battery", 1.0, per_metre=-0.1)
