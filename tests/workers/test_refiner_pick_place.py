"""Pick and place refined for real: PyBullet worlds, OMPL motions, the example RTL path."""

from __future__ import annotations

import math

import pytest

from common.pick_place import (
    BIN_CENTER,
    BIN_INNER_HALF,
    example_problem,
    outcomes,
    pick_place_scene,
    start_state,
)
from common.refinement import (
    ActionRef,
    Budget,
    PathStep,
    RefinementJob,
    RefinementResult,
)
from workers.collision import CollisionChecker
from workers.motion import path_is_valid
from workers.manip.arm import FINE_RESOLUTION
from workers.refine_path import refine_path
from workers.world_cache import WorldCache


@pytest.fixture(scope="module")
def cache():
    with WorldCache() as c:
        yield c


def _job(example, seed=0, steps=None, key="example", budget=None):
    return RefinementJob(
        f"job-{seed}", key, "pick_place", example.problem.scene, example.start,
        steps or example.steps, seed=seed,
        budget=budget or Budget(samples_per_action=5, max_time=20.0, motion_time=1.0),
        params=example.problem.params.to_plain(),
    )


def _recheck(world, state, segment):
    """Re-check a segment at the fine resolution with the refiners' own checker."""
    from workers.world import set_state

    set_state(world, state)
    checker = CollisionChecker(world, segment.held)
    return path_is_valid(segment.path, checker.is_valid, (FINE_RESOLUTION,) * 7)


def test_example_path_is_refined_with_every_outcome(cache):
    example = example_problem("can1", delicate=True)
    job = _job(example)
    result = refine_path(job, cache)
    assert result.refined, result.failure
    pick, place = result.concretizations
    # pick: outcomes ok (0.8) and crushed (0.2), both holding can1; the trajectory starts home.
    assert [(o.name, o.probability) for o in pick.outcomes] == [("ok", 0.8), ("crushed", 0.2)]
    assert pick.segments[0].path[0] == example.start.robot.joints
    assert pick.segments[0].held is None and pick.segments[1].held.name == "can1"
    ok, crushed = pick.outcome("ok").state, pick.outcome("crushed").state
    assert ok.held.name == crushed.held.name == "can1"
    assert crushed.flag("crushed:can1") is True and ok.flag("crushed:can1") is None
    assert ok.robot.joints == pick.segments[-1].path[-1]
    assert "can1" not in dict(ok.objects)
    # place: starts where the pick ended, leaves can1 free in the bin and the hand empty.
    assert place.segments[0].path[0] == ok.robot.joints
    placed = place.outcome("ok").state
    assert placed.held is None
    x, y, _ = placed.object_pose("can1").position
    assert abs(x - BIN_CENTER[0]) <= BIN_INNER_HALF and abs(y - BIN_CENTER[1]) <= BIN_INNER_HALF
    assert dict(place.values)["pose_bin"] == tuple(placed.object_pose("can1").to_list())
    # The motions are collision-free at the validator's resolution for the refiners' checker.
    world = cache.get(job).world
    assert _recheck(world, example.start, pick.segments[0])
    assert _recheck(world, ok, place.segments[0])


def test_pick_and_place_succeeds_on_nine_of_ten_seeds(cache):
    example = example_problem("can2", delicate=False)
    builds, loaded = cache.builds, example.problem.scene.digest() in cache.digests()
    results = [refine_path(_job(example, seed, key="can2"), cache) for seed in range(10)]
    assert sum(r.refined for r in results) >= 9
    assert all(len(r.concretizations[0].outcomes) == 1 for r in results if r.refined)
    assert cache.builds == builds + (not loaded)  # one world for the ten jobs of the problem


def test_job_arriving_as_bytes_is_refined(cache):
    example = example_problem("can3", delicate=False)
    payload = _job(example, 4, key="can3").to_msgpack()
    result = refine_path(RefinementJob.from_msgpack(payload), cache)
    assert result.refined
    assert RefinementResult.from_msgpack(result.to_msgpack()) == result


def _surrounded():
    """``red`` in a ring of six cans 1 cm apart, ``can1`` free elsewhere."""
    cx, cy = 0.55, 0.25
    ring = [(f"ring{k}", cx + 0.07 * math.cos(k * math.pi / 3), cy + 0.07 * math.sin(k * math.pi / 3))
            for k in range(6)]
    return pick_place_scene([("red", cx, cy), *ring, ("can1", 0.5, -0.1)])


def test_surrounded_can_fails_at_its_depth_with_obstruction_facts(cache):
    problem = _surrounded()
    steps = tuple(PathStep(a, "ok", outcomes(a, problem.params)) for a in (
        ActionRef("pick", ("can1", "grasp_can1", "traj_can1")),
        ActionRef("place", ("can1", "pose_bin", "traj_bin")),
        ActionRef("pick", ("red", "grasp_red", "traj_red")),
    ))
    job = RefinementJob("surrounded", "surrounded", "pick_place", problem.scene,
                        start_state(problem.scene), steps, seed=0,
                        budget=Budget(samples_per_action=2, max_time=30.0, motion_time=0.5),
                        params=problem.params.to_plain())
    result = refine_path(job, cache)
    assert result.status == "failed"
    assert result.failure.depth == 2
    assert len(result.concretizations) == 2  # the refined prefix: can1 in the bin
    facts = result.failure.facts
    assert facts and all(f.startswith("(obstructs traj_red ring") for f in facts)
    assert "(pick red grasp_red traj_red)" in result.failure.reason


def test_place_without_holding_the_can_fails_with_no_facts(cache):
    example = example_problem("can1", delicate=False)
    place = ActionRef("place", ("can1", "pose_bin", "t"))
    steps = (PathStep(place, "ok", outcomes(place, example.problem.params)),)
    result = refine_path(_job(example, steps=steps, key="no-hold"), cache)
    assert result.status == "failed" and result.failure.depth == 0
    assert result.failure.facts == () and "does not hold can1" in result.failure.reason
