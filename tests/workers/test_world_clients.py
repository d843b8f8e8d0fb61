"""PyBullet clients: a spare one opened ahead of need is the next world's, and only once."""

from __future__ import annotations

import pybullet as p

from workers import world
from workers.world import connect, connect_spare


def test_the_spare_client_is_handed_over_once_and_then_fresh_ones_are_opened():
    opened = []
    try:
        connect_spare()
        spare = world._spare_client
        assert spare is not None and p.isConnected(spare)
        connect_spare()  # one is open: no second
        assert world._spare_client == spare
        opened.append(connect())
        assert opened[0] == spare and world._spare_client is None
        opened.append(connect())
        assert opened[1] != spare and p.isConnected(opened[1])
        # the handed-over client is a fresh world with the data path set (a plane loads)
        assert p.loadURDF("plane.urdf", physicsClientId=opened[0]) >= 0
    finally:
        for client in opened + [world._spare_client]:
            if client is not None and p.isConnected(client):
                p.disconnect(client)
        world._spare_client = None


def test_a_spare_client_disconnected_meanwhile_is_replaced():
    connect_spare()
    p.disconnect(world._spare_client)
    client = connect()
    try:
        assert p.isConnected(client) and world._spare_client is None
    finally:
        p.disconnect(client)
