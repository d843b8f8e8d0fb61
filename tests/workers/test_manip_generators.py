"""The toolkit's grasp and placement generators (``workers.manip``), against values derived by
hand from the shapes: which grasps fit between the Panda's open fingers, where the fingertips
stop, and where placements land."""

from __future__ import annotations

import itertools
import math
import random

import numpy as np
import pytest

from common.concrete_state import Pose
from common.pick_place import Region
from common.refinement import ActionRef
from common.scene import Box, Cylinder, Sphere
from workers.manip.grasps import (
    FINGERTIP_REACH,
    box_families,
    box_grasps,
    default_grasps,
)
from workers.manip.placements import region_placements, slot_placements, target_placements
from workers.manip.poses import axes, yaw_turned

OPENING = 0.08
"""The Panda's fingers pinned open at 4 cm each."""
PLANK = Box((0.057, 0.0095, 0.0032))
"""A Keva plank, 11.4 x 1.9 x 0.64 cm, lying flat."""
FLAT = Pose((0.5, 0.0, 0.0032))
"""The plank lying on the floor (z = 0), along x."""


def _grasps(pose, box, n, seed=0):
    return list(itertools.islice(box_grasps(pose, box, (0.0, 0.0), random.Random(seed),
                                            OPENING), n))


def test_a_flat_plank_has_fourteen_families_none_from_below():
    """Top face: fingers across the 1.9 cm width only (11.4 cm does not fit in 7 cm), 2 wrist
    turns = 2. End faces (+-x): across the width or the thickness, 2 turns, 2 ends = 8. Long
    sides (+-y): across the thickness only = 4. The bottom face is against the floor: none."""
    families = box_families(PLANK, FLAT.orientation, OPENING)
    assert len(families) == 14
    assert sum(1 for f in families if f.face == 2) == 2
    assert all(not (f.face == 2 and f.sign == -1) for f in families)
    assert {f.closing for f in families if f.face == 2} == {1}


def test_the_first_grasps_of_a_flat_plank_pinch_it_from_above_clear_of_the_floor():
    """Top grasps come first; the fingers close along the plank's width (world y); the
    fingertips, :data:`FINGERTIP_REACH` beyond the grasp frame, stop 1 mm above the floor: the
    grasp frame is at 1 mm + 11.2 mm = 12.2 mm, 5.8 mm above the plank's top."""
    first = _grasps(FLAT, PLANK, 2)
    for g in first:
        r = axes(g.ee.orientation)
        assert g.family == "top" and g.approach == pytest.approx((0.0, 0.0, -1.0))
        assert r[:, 2] == pytest.approx((0.0, 0.0, -1.0), abs=1e-9)
        assert abs(r[1, 1]) == pytest.approx(1.0)  # fingers close along world y
        assert g.ee.position == pytest.approx((0.5, 0.0, 0.0122), abs=1e-9)
        assert g.ee.position[2] - FINGERTIP_REACH == pytest.approx(0.001)
    # The two wrist turns are the same grasp point, the hand turned by 180 degrees.
    assert axes(first[0].ee.orientation)[:, 0] == pytest.approx(
        -axes(first[1].ee.orientation)[:, 0])


def test_a_box_too_wide_for_the_fingers_is_only_taken_from_the_side():
    """A 9 x 9 x 5 cm box: 9 cm does not fit between fingers 8 cm apart (7 cm with clearance),
    so no top grasp; its sides are taken across its 5 cm height."""
    box = Box((0.045, 0.045, 0.025))
    grasps = _grasps(Pose((0.5, 0.0, 0.025)), box, 30)
    assert grasps and all(g.family == "side" and abs(g.approach[2]) < 1e-9 for g in grasps)
    assert all(abs(axes(g.ee.orientation)[2, 1]) == pytest.approx(1.0) for g in grasps)
    too_big = Box((0.05, 0.05, 0.05))
    assert list(box_grasps(Pose(), too_big, (0, 0), random.Random(0), OPENING)) == []


def test_a_plank_standing_on_end_is_gripped_from_above_on_its_small_end():
    """Turned so its long axis is vertical, the plank's top is its 1.9 x 0.64 cm end: both
    directions fit, the grasp frame 2.5 cm below the top (the usual depth)."""
    up = Pose((0.5, 0.0, 0.057), (0.0, math.sin(math.pi / 4), 0.0, math.cos(math.pi / 4)))
    tops = [g for g in _grasps(up, PLANK, 4) if g.family == "top"]
    assert len(tops) == 4
    assert all(g.ee.position[2] == pytest.approx(0.114 - 0.025) for g in tops)


def test_later_box_grasps_slide_along_the_face_within_its_length():
    grasps = _grasps(FLAT, PLANK, 200)[14:]
    tops = [g for g in grasps if g.family == "top"]
    assert tops
    xs = [g.ee.position[0] - 0.5 for g in tops]
    assert max(abs(x) for x in xs) <= 0.057 - 0.02 + 1e-9
    assert max(xs) - min(xs) > 0.02


def test_shapes_without_a_grasp_generator_are_named():
    with pytest.raises(TypeError, match="no grasp generator for a sphere"):
        default_grasps(ActionRef("pick", ("a",)), Pose(), Sphere(0.03), (0, 0),
                       random.Random(0))


def test_region_placements_keep_the_whole_footprint_inside_the_region():
    """A box's footprint radius is its half diagonal, hypot(5.7, 0.95) = 5.78 cm, plus 5 mm."""
    region = Region("r", (0.3, -0.2), (0.6, 0.2), 0.1)
    poses = list(itertools.islice(region_placements(region, PLANK, 0.002, random.Random(1)),
                                  300))
    margin = math.hypot(0.057, 0.0095) + 0.005
    for pose in poses:
        x, y, z = pose.position
        assert 0.3 + margin <= x <= 0.6 - margin and -0.2 + margin <= y <= 0.2 - margin
        assert z == pytest.approx(0.1 + 0.0032 + 0.002)
        assert pose.orientation[0] == pose.orientation[1] == 0.0  # upright, yaw only
    can = list(itertools.islice(region_placements(region, Cylinder(0.03, 0.12), 0.0,
                                                  random.Random(1)), 5))
    assert all(p.position[2] == pytest.approx(0.16) for p in can)
    narrow = Region("n", (0.0, 0.0), (0.1, 0.5), 0.0)
    assert list(region_placements(narrow, PLANK, 0.0, random.Random(0))) == []


def test_target_placements_try_the_target_then_its_half_turn_then_stay_within_tolerance():
    target = Pose((0.4, 0.1, 0.02), yaw_turned(Pose(), 0.3).orientation)
    poses = list(itertools.islice(target_placements(target, random.Random(2), clearance=0.001,
                                                    position_tol=0.002, yaw_tol=0.01,
                                                    half_turn_symmetric=True), 100))
    assert poses[0].position == pytest.approx((0.4, 0.1, 0.021))
    assert poses[0].orientation == pytest.approx(target.orientation)
    turned = axes(poses[1].orientation)[:, 0]
    assert turned == pytest.approx(-axes(target.orientation)[:, 0], abs=1e-9)
    for pose in poses[2:]:
        assert abs(pose.position[0] - 0.4) <= 0.002 and abs(pose.position[1] - 0.1) <= 0.002
        x_axis = axes(pose.orientation)[:, 0]
        angle = math.acos(min(1.0, abs(float(np.dot(x_axis, axes(target.orientation)[:, 0])))))
        assert angle <= 0.01 + 1e-9


def test_slot_placements_go_slot_by_slot_within_the_jitter():
    slots = [(0.1, 0.2), (0.3, -0.1)]
    can = Cylinder(0.03, 0.12)
    poses = list(slot_placements(slots, 0.5, can, 0.002, random.Random(3), per_slot=4,
                                 jitter=0.001))
    assert len(poses) == 8
    for pose, (x, y) in zip(poses, [slots[0]] * 4 + [slots[1]] * 4):
        assert abs(pose.position[0] - x) <= 0.001 and abs(pose.position[1] - y) <= 0.001
        assert pose.position[2] == pytest.approx(0.5 + 0.06 + 0.002)
