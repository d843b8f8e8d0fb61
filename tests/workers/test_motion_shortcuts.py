"""The cheap searches around the planner: the straight path when free, one via point, the greedy
shortcut, and what they cost in checks (counted, not timed)."""

from __future__ import annotations

from tests.workers.recorder import Recorder
from workers.motion import plan_motion, segment_count
from workers.motion_edges import path_is_valid
from workers.motion_shortcuts import shortcut_path, via_point_path

UNIT = ((0.0, 1.0), (0.0, 1.0))


def _wall(q) -> bool:
    """Unit square with a wall at x in [0.45, 0.55] below y = 0.8."""
    return not (0.45 <= q[0] <= 0.55 and q[1] < 0.8)


def test_a_free_straight_path_is_returned_checking_each_state_once():
    rec = Recorder(_wall)
    start, goal = (0.1, 0.1), (0.3, 0.9)
    r = plan_motion(start, goal, rec, UNIT, max_time=1.0, seed=0, resolution=(0.01, 0.01))
    assert r.planner == "direct" and r.path == (start, goal)
    # start, goal, and the n - 1 states between: the goal is not checked twice.
    assert r.checks == len(rec.seen) == segment_count(start, goal, (0.01, 0.01)) + 1
    assert len(set(rec.seen)) == len(rec.seen)


def test_cheap_searches_check_at_their_own_resolution():
    """With ``cheap_resolution`` finer than the planner's, the straight path is checked at it:
    every state of the fine path valid, and no state of the coarse one checked besides."""
    rec = Recorder(_wall)
    start, goal = (0.1, 0.1), (0.3, 0.9)  # a straight motion of 0.8 along y
    r = plan_motion(start, goal, rec, UNIT, max_time=1.0, seed=0, resolution=(0.05, 0.05),
                    cheap_resolution=(0.01, 0.01))
    assert r.planner == "direct" and r.path == (start, goal)
    assert len(rec.seen) == 80 + 1  # 0.8 / 0.01 steps, the start too
    assert path_is_valid(r.path, _wall, (0.01, 0.01))
    over = plan_motion((0.1, 0.1), (0.9, 0.1), Recorder(_wall), UNIT, max_time=2.0, seed=1,
                       resolution=(0.05, 0.05), cheap_resolution=(0.01, 0.01))
    assert over.planner == "via" and path_is_valid(over.path, _wall, (0.01, 0.01))

def test_one_via_point_over_the_wall():
    r = plan_motion((0.1, 0.1), (0.9, 0.1), _wall, UNIT, max_time=2.0, seed=1,
                    resolution=(0.01, 0.01))
    assert r.solved and r.planner == "via" and len(r.path) == 3
    assert r.path[0] == (0.1, 0.1) and r.path[-1] == (0.9, 0.1)
    assert path_is_valid(r.path, _wall, (0.01, 0.01))
    again = plan_motion((0.1, 0.1), (0.9, 0.1), _wall, UNIT, max_time=2.0, seed=1,
                        resolution=(0.01, 0.01))
    assert again.path == r.path


def test_via_point_gives_up_after_its_tries():
    closed = lambda q: not (0.45 <= q[0] <= 0.55)  # noqa: E731  (no way round)
    rec = Recorder(closed)
    assert via_point_path((0.1, 0.1), (0.9, 0.1), rec, UNIT, (0.01, 0.01), seed=0,
                          tries=20) is None
    # One check per draw, a few more for a valid draw (its motions are refused early): far
    # fewer than the motions' 2 x ~80 states each.
    assert 20 <= len(rec.seen) <= 20 * 10
    stopped = Recorder(closed)
    assert via_point_path((0.1, 0.1), (0.9, 0.1), stopped, UNIT, (0.01, 0.01), seed=0,
                          stop=lambda: True) is None
    assert stopped.seen == []


def test_planner_paths_check_each_vertex_once():
    """With the via points off, RRTConnect and the shortcut: no vertex of the returned path
    (tree vertices, start and goal) is checked twice."""
    rec = Recorder(_wall)
    r = plan_motion((0.1, 0.1), (0.9, 0.1), rec, UNIT, max_time=2.0, seed=4,
                    resolution=(0.01, 0.01), via_tries=0)
    assert r.solved and r.planner == "RRTConnect"
    assert path_is_valid(r.path, _wall, (0.01, 0.01))
    for q in r.path:
        assert rec.seen.count(q) == 1, q


def test_shortcut_keeps_only_the_vertices_it_needs():
    free = lambda q: True  # noqa: E731
    zigzag = [(0.1, 0.1), (0.2, 0.5), (0.3, 0.1), (0.4, 0.5), (0.9, 0.1)]
    assert shortcut_path(zigzag, free, (0.01, 0.01)) == [zigzag[0], zigzag[-1]]
    assert shortcut_path(zigzag, free, (0.01, 0.01), known_invalid={(0, 4)}) == [
        zigzag[0], zigzag[3], zigzag[4]]
    over = [(0.1, 0.1), (0.2, 0.9), (0.5, 0.95), (0.8, 0.9), (0.9, 0.1)]
    short = shortcut_path(over, _wall, (0.01, 0.01))
    assert short[0] == over[0] and short[-1] == over[-1] and len(short) < len(over)
    assert path_is_valid(short, _wall, (0.01, 0.01))


def test_shortcut_stops_keeping_the_rest_of_the_path():
    path = [(0.1, 0.1), (0.2, 0.5), (0.3, 0.1), (0.9, 0.1)]
    rec = Recorder(lambda q: True)
    assert shortcut_path(path, rec, (0.01, 0.01), stop=lambda: True) == path
    assert rec.seen == []
