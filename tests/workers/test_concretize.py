"""Backtracking concretization with injected lambda geometry."""

from __future__ import annotations

import itertools

import pytest

import workers.concretize as concretize_module
from tests.workers.fake_clock import FakeClock
from workers.concretize import Concretization, Failure, concretize, from_candidates


def _pick(action: str, options, feasible=lambda state, v: True, facts=lambda state, v: ()):
    """A refiner sampling ``options`` in order; the successor state is the values chosen so far."""

    def candidates(state):
        for v in options:
            if feasible(state, v):
                yield Concretization(action, (("v", v),), ((float(v),),), state + (v,))
            else:
                yield Failure(tuple(facts(state, v)), f"{action}={v} infeasible")

    return from_candidates(candidates)


def test_finds_the_one_feasible_combination():
    # grasp in 0..4, place in 0..4, move only works for grasp 3 with place 1.
    refiners = [
        _pick("grasp", range(5)),
        _pick("place", range(5)),
        _pick(
            "move", [0], feasible=lambda s, v: s == (3, 1), facts=lambda s, v: ["(obstructs t b)"]
        ),
    ]
    result = concretize((), refiners, max_time=5.0)
    assert result.refined
    assert [c.action for c in result.concretizations] == ["grasp", "place", "move"]
    assert [dict(c.values)["v"] for c in result.concretizations] == [3, 1, 0]
    assert result.concretizations[-1].state == (3, 1, 0)
    # Backtracking visited 3 grasps x 5 places + 2 places, each with one move attempt.
    assert result.samples_per_depth == (4, 17, 17)


def test_reports_failure_depth_and_facts():
    refiners = [
        _pick("pick", range(3)),
        _pick(
            "move",
            range(4),
            feasible=lambda s, v: False,
            facts=lambda s, v: [f"(obstructs traj{v} blue)", "(blocked door)"],
        ),
        _pick("place", range(3)),
    ]
    result = concretize((), refiners, max_time=5.0)
    assert result.status == "failed" and not result.refined
    assert result.failed_depth == 1
    # The prefix that first led to the failure, and that failure's facts, deduplicated.
    assert [dict(c.values)["v"] for c in result.concretizations] == [0]
    assert result.facts == (
        "(obstructs traj0 blue)",
        "(blocked door)",
        "(obstructs traj1 blue)",
        "(obstructs traj2 blue)",
        "(obstructs traj3 blue)",
    )
    assert result.samples_per_depth == (3, 12, 0)


def test_failure_depth_is_the_deepest_reached():
    # The third action fails for every prefix; the second only for some.
    refiners = [
        _pick("a", range(2)),
        _pick("b", range(2), feasible=lambda s, v: s == (1,), facts=lambda s, v: ["(b-fails)"]),
        _pick("c", range(2), feasible=lambda s, v: False, facts=lambda s, v: ["(c-fails)"]),
    ]
    result = concretize((), refiners, max_time=5.0)
    assert result.status == "failed"
    assert result.failed_depth == 2 and result.facts == ("(c-fails)",)
    assert [dict(c.values)["v"] for c in result.concretizations] == [1, 0]


def test_samples_per_action_bounds_an_infinite_generator():
    refiners = [
        _pick("a", itertools.count()),
        _pick("b", itertools.count(), feasible=lambda s, v: False, facts=lambda s, v: ["(no)"]),
    ]
    result = concretize((), refiners, max_time=5.0, samples_per_action=4)
    assert result.status == "failed" and result.failed_depth == 1
    assert result.samples_per_depth == (4, 16)


def test_deadline_stops_the_search_after_the_candidates_its_budget_pays_for(monkeypatch):
    """Each candidate of ``slow`` costs 1 s of the clock: a 20 s budget draws exactly 20 of them
    (and the one of ``a``), then the search reports ``timeout`` though 10**6 were allowed."""
    clock = FakeClock()
    monkeypatch.setattr(concretize_module, "time", clock)

    def slow(state, deadline):
        while True:
            clock.now += 1.0
            yield Failure(("(slow)",))

    result = concretize(
        (), [_pick("a", itertools.count()), slow], max_time=20.0, samples_per_action=10**6
    )
    assert result.status == "timeout"
    assert result.samples_per_depth == (1, 20)


def test_empty_sequence_is_trivially_refined():
    assert concretize("s", [], max_time=1.0).refined


def test_refiner_sees_its_predecessors_successor_state():
    seen = []

    def record(state, deadline):
        seen.append(state)
        yield Concretization("b", (), (), state + ("b",))

    result = concretize(("s0",), [_pick("a", [7]), record], max_time=1.0)
    assert result.refined and seen == [("s0", 7)]
    assert result.concretizations[-1].state == ("s0", 7, "b")


def test_samples_per_action_must_be_positive():
    with pytest.raises(ValueError):
        concretize((), [_pick("a", [1])], max_time=1.0, samples_per_action=0)
