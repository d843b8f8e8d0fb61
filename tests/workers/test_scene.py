"""Scene specs: plain-data round trip, configuration vectors, reference scenes."""

from __future__ import annotations

import json
import math
import re

import pytest

from common.concrete_state import Pose
from common.scene import (
    Box,
    Cylinder,
    Scene,
    Sphere,
    Urdf,
    panda_robot,
    quaternion_yaw,
    uav_robot,
    yaw_quaternion,
)
from workers.scenes import box_world, cluttered_table, mobile_table


@pytest.mark.parametrize("scene", [cluttered_table(0), mobile_table(1), box_world(2)])
def test_scene_round_trips_through_json(scene):
    assert Scene.from_plain(json.loads(json.dumps(scene.to_plain()))) == scene


def test_cluttered_table_is_a_pure_function_of_its_seed():
    assert cluttered_table(3) == cluttered_table(3)
    assert cluttered_table(3) != cluttered_table(4)
    assert len(cluttered_table(0).movable_names) == 20


def test_mobile_config_vector_round_trip():
    robot = panda_robot(Pose((0.0, 0.0, 0.3)), mobile=True)
    q = (0.5, -0.25, 2.0) + robot.home
    config = robot.config_from_vector(q)
    assert config.base.position == (0.5, -0.25, 0.3)
    assert robot.vector_from_config(config) == pytest.approx(q)


def test_flying_config_vector_round_trip():
    robot = uav_robot()
    q = (1.0, 2.0, 1.5, -3.0)
    assert robot.vector_from_config(robot.config_from_vector(q)) == pytest.approx(q)
    assert robot.dimension == 4 and robot.config_from_vector(q).joints == ()


def test_yaw_quaternion_inverse():
    for yaw in (-3.1, -1.0, 0.0, 0.5, 3.1):
        assert quaternion_yaw(yaw_quaternion(yaw)) == pytest.approx(yaw)
    assert quaternion_yaw(yaw_quaternion(math.pi)) == pytest.approx(math.pi)


@pytest.mark.parametrize("make, words", [
    (lambda: Box((0.1, 0.0, 0.1)), "box's y half extent must be a positive number, not 0.0"),
    (lambda: Box((0.1, 0.1)), "a box has 3 half extents, not 2"),
    (lambda: Cylinder(0.03, float("nan")), "cylinder's height must be a positive number"),
    (lambda: Sphere(-0.1), "sphere's radius must be a positive number, not -0.1"),
    (lambda: Urdf("tray/traybox.urdf", 0.0), "URDF body's scale must be a positive number"),
])
def test_a_shape_without_volume_is_refused(make, words):
    with pytest.raises(ValueError, match=re.escape(words)):
        make()
