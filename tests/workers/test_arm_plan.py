"""``Arm.plan`` re-checks a planner's path state by state at the fine resolution, and takes the
straight and via-point paths ``plan_motion`` has already checked at that resolution as they are.

``plan_motion`` is replaced by one that answers a fixed path, so that what is counted is
``Arm.plan``'s own checking: a path whose two vertices are free but whose middle is not."""

from __future__ import annotations

import random
import time
from types import SimpleNamespace

import pytest

import workers.manip.arm as arm_module
from workers.manip.arm import Arm
from workers.motion import MotionResult
from workers.refiner import RefineContext

A = (0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.8)
B = (0.4, -0.5, 0.0, -2.0, 0.0, 1.5, 0.8)  # 0.4 rad away in the first joint


def _middle_blocked(calls: list):
    """Free at both vertices, blocked where the first joint is between 0.15 and 0.25 rad."""
    def is_valid(q) -> bool:
        calls.append(tuple(q))
        return not 0.15 < q[0] < 0.25
    return SimpleNamespace(is_valid=is_valid, certify=None)


@pytest.mark.parametrize("planner, checked", [("RRTConnect", True), ("direct", False),
                                              ("via", False)])
def test_only_the_planners_paths_are_checked_again(table_world, monkeypatch, planner, checked):
    answer = MotionResult("solved", (A, B), planner, 0.0, 0.0, 0)
    seen = {}

    def fake_plan_motion(*args, **kwargs):
        seen.update(kwargs)
        return answer

    monkeypatch.setattr(arm_module, "plan_motion", fake_plan_motion)
    arm = Arm.of(table_world)
    calls: list = []
    ctx = RefineContext(time.perf_counter() + 10.0, 0, 1.0)
    path = arm.plan(A, B, _middle_blocked(calls), random.Random(0), ctx)
    # The cheap searches were asked to check at the fine resolution.
    assert seen["cheap_resolution"] == arm.fine
    if checked:
        assert path is None and calls  # the blocked middle is found
        assert any(0.15 < q[0] < 0.25 for q in calls)
    else:
        assert path == (A, B) and calls == []  # plan_motion checked it at the fine resolution
