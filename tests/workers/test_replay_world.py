"""The replay world's box pre-filter skips queries, never collisions: with and without it,
:meth:`ReplayWorld.penetrations` reports the same penetrations at random configurations."""

from __future__ import annotations

import random

import pytest

from common.concrete_state import HeldObject, Pose
from common.pick_place import pick_place_scene
from workers import replay
from workers.replay import load_replay_world
from workers.scenes import box_world, mobile_table


def _unfiltered(monkeypatch) -> None:
    """Every box meets every box: each pair is queried."""
    monkeypatch.setattr(replay, "_meets", lambda a, b: True)
    monkeypatch.setattr(replay, "_meets_any", lambda box, others: True)


@pytest.mark.parametrize("make, held_name", [
    (lambda: pick_place_scene().scene, "can1"),
    (lambda: mobile_table(0), None),
    (lambda: box_world(0), None),
], ids=["fixed-arm", "mobile-base", "flying"])
def test_the_box_filter_finds_every_penetration(make, held_name, monkeypatch):
    scene = make()
    world = load_replay_world(scene)
    rng = random.Random(7)
    try:
        held = None if held_name is None else HeldObject(held_name, Pose((0.0, 0.0, 0.1)))
        states = []
        for k in range(150):
            q = [rng.uniform(lo, hi) for lo, hi in world.joint_limits]
            states.append((q, held if k % 2 else None))

        def found(q, carried):
            world.set_config(q)
            if carried is not None:
                world.carry(carried)
            elif held is not None:
                world.place(held.name, scene.body(held.name).pose)
            return sorted((h.a, h.b, round(h.depth, 9)) for h in world.penetrations(carried))

        filtered = [found(q, h) for q, h in states]
        _unfiltered(monkeypatch)
        everything = [found(q, h) for q, h in states]
    finally:
        world.close()
    assert filtered == everything
    colliding = sum(1 for hits in everything if hits)
    assert 10 <= colliding <= 140, colliding  # both kinds of state were tried
