"""Shared fixtures: one PyBullet client per world, built once per test module."""

from __future__ import annotations

import random
from collections.abc import Iterator, Sequence

import pytest

from tests.workers.worlds import world_of
from workers.collision import CollisionChecker
from workers.scenes import box_world, cluttered_table, mobile_table
from workers.world import World


@pytest.fixture(scope="module")
def table_world() -> Iterator[World]:
    """The benchmark scene: fixed Panda, table, divider, 20 boxes (seed 0)."""
    yield from world_of(cluttered_table(0))


@pytest.fixture(scope="module")
def mobile_world() -> Iterator[World]:
    """A Panda on a mobile base next to the table."""
    yield from world_of(mobile_table(0))


@pytest.fixture(scope="module")
def uav_world() -> Iterator[World]:
    """The UAV box world: a wall with a window and pillars."""
    yield from world_of(box_world(0))


def _sample_free(checker: CollisionChecker, rng: random.Random) -> tuple[float, ...]:
    """A uniformly random collision-free configuration of the checker's robot."""
    limits: Sequence[tuple[float, float]] = checker.world.robot.limits
    while True:
        q = tuple(rng.uniform(lo, hi) for lo, hi in limits)
        if not checker(q):
            return q


@pytest.fixture(scope="session")
def sample_free():
    """``sample_free(checker, rng)``: a uniformly random collision-free configuration."""
    return _sample_free
