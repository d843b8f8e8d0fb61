"""The refiners' world of a scene for a module-scoped fixture: built on its own PyBullet client,
disconnected when the fixture ends."""

from __future__ import annotations

from collections.abc import Iterator

import pybullet as p

from workers.world import World, build_world, connect


def world_of(scene) -> Iterator[World]:
    """Yield the world of ``scene`` (a fixture yields from it), then disconnect its client."""
    client = connect()
    try:
        yield build_world(scene, client)
    finally:
        p.disconnect(client)
