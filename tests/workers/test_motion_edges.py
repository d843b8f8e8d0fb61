"""The edge checks of workers.motion_edges on hand-built geometry: bisection order finds the same
verdict as a linear sweep over the same states, and checks no state twice."""

from __future__ import annotations

import random

import pytest

from tests.workers.recorder import Recorder
from workers.motion_edges import (
    interpolate,
    motion_is_valid,
    path_is_valid,
    segment_count,
    segments_are_valid,
)


def _linear(a, b, is_valid, resolution) -> bool:
    """The reference: every state of the motion, in order."""
    return all(is_valid(q) for q in list(interpolate([a, b], resolution))[1:])


def _boxes(rng: random.Random, k: int):
    """``k`` random axis-aligned boxes in the unit square, some thinner than a step."""
    boxes = []
    for _ in range(k):
        x, y = rng.uniform(0, 1), rng.uniform(0, 1)
        w, h = rng.uniform(0.01, 0.2), rng.uniform(0.01, 0.2)
        boxes.append((x, x + w, y, y + h))
    return lambda q: not any(x0 <= q[0] <= x1 and y0 <= q[1] <= y1 for x0, x1, y0, y1 in boxes)


@pytest.mark.parametrize("seed", range(20))
def test_bisection_finds_the_same_collisions_as_a_linear_sweep(seed):
    rng = random.Random(seed)
    free = _boxes(rng, 4)
    res = (0.02, 0.02)
    for _ in range(50):
        a = (rng.uniform(0, 1), rng.uniform(0, 1))
        b = (rng.uniform(0, 1), rng.uniform(0, 1))
        if not free(a):
            continue
        rec = Recorder(free)
        verdict = motion_is_valid(a, b, rec, res)
        assert verdict == _linear(a, b, free, res)
        assert len(rec.seen) == len(set(rec.seen))  # no state twice
        if verdict:  # a valid motion: exactly the linear sweep's states, no more
            assert sorted(rec.seen) == sorted(list(interpolate([a, b], res))[1:])


def test_a_collision_in_the_middle_is_found_in_one_check_after_the_end():
    wall = lambda q: not (0.49 <= q[0] <= 0.51)  # noqa: E731
    rec = Recorder(wall)
    assert not motion_is_valid((0.0,), (1.0,), rec, (0.01,))
    assert len(rec.seen) == 2  # the end, then the midpoint


def test_end_valid_skips_exactly_the_end():
    rec = Recorder(lambda q: True)
    assert motion_is_valid((0.0,), (1.0,), rec, (0.1,), end_valid=True)
    assert sorted(round(q[0], 9) for q in rec.seen) == [round(0.1 * k, 9) for k in range(1, 10)]


def test_segments_agree_with_their_motions_and_reject_early():
    rng = random.Random(3)
    free = _boxes(rng, 5)
    res = (0.02, 0.02)
    for _ in range(200):
        path = [(rng.uniform(0, 1), rng.uniform(0, 1)) for _ in range(3)]
        if not all(map(free, path)):
            continue
        expected = all(motion_is_valid(a, b, free, res) for a, b in zip(path, path[1:]))
        assert segments_are_valid(path, free, res) == expected
    # A collision in the middle of the second motion: found before the first is checked whole.
    wall = lambda q: not (1.49 <= q[0] <= 1.51)  # noqa: E731
    rec = Recorder(wall)
    assert not segments_are_valid([(0.0,), (1.0,), (2.0,)], rec, (0.01,))
    assert len(rec.seen) == 2
    assert segment_count((0.0,), (1.0,), (0.01,)) == 100


def test_segments_check_every_state_but_the_vertices():
    rec = Recorder(lambda q: True)
    path = [(0.0, 0.0), (0.3, 0.0), (0.3, 0.2)]
    assert segments_are_valid(path, rec, (0.05, 0.05))
    expected = set(interpolate(path, (0.05, 0.05))) - set(path)
    assert len(rec.seen) == len(expected) == 5 + 3
    assert path_is_valid(path, lambda q: True, (0.05, 0.05))
