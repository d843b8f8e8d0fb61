"""The stability check: a plank on the table stays, a floating or overhanging one falls, the
numbers repeat, and the caller's PyBullet clients are left alone."""

from __future__ import annotations

import math

import pybullet as p
import pytest

from common.concrete_state import Pose
from common.scene import Box, Scene, panda_robot, yaw_quaternion
from workers.stability import (
    TOLERANCE,
    BoxBody,
    PlankMotion,
    Settling,
    settles,
    simulate,
)

PLANK = Box((0.057, 0.0095, 0.0032))
TOP = 0.72  # the table top's height
TABLE = BoxBody("table", Box((0.3, 0.3, 0.02)), Pose((0.4, 0.0, TOP - 0.02)))


def flat(x: float, y: float, z_bottom: float, yaw_deg: float = 0.0) -> Pose:
    """A plank lying flat with its bottom face at ``z_bottom``."""
    return Pose((x, y, z_bottom + 0.0032), yaw_quaternion(math.radians(yaw_deg)))


def test_a_plank_resting_on_the_table_does_not_move():
    settling = simulate([("plank", PLANK, flat(0.4, 0.0, TOP, 20.0))], [TABLE])
    assert isinstance(settling, Settling) and settling.steps == 240
    (motion,) = settling.planks
    assert motion.name == "plank"
    assert motion.displacement < 0.001 and motion.rotation < math.radians(0.5)
    assert settles([("plank", PLANK, flat(0.4, 0.0, TOP, 20.0))], [TABLE]) == []


def test_a_plank_floating_2_cm_above_the_table_falls():
    plank = BoxBody("floating", PLANK, flat(0.4, 0.0, TOP + 0.02))
    (motion,) = simulate([plank], [TABLE]).planks
    # It falls the 2 cm (and lands: it does not go through the table).
    assert motion.displacement == pytest.approx(0.02, abs=0.002)
    assert motion.final_displacement == pytest.approx(0.02, abs=0.002)
    assert motion.displacement > TOLERANCE
    assert settles([plank], [TABLE]) == ["floating"]


def test_a_plank_whose_centre_of_mass_overhangs_its_support_tips_over():
    # A fixed pedestal 5 cm tall whose top ends 5.7 cm from x = 0.4; the plank's centre is 7 cm
    # out (1.3 cm past the edge), so it tips about the edge until its far end meets the table
    # (about 45 degrees; its centre moves 1.1 cm).
    pedestal = BoxBody("pedestal", Box((0.057, 0.0095, 0.025)), Pose((0.4, 0.0, TOP + 0.025)))
    plank = BoxBody("plank", PLANK, flat(0.47, 0.0, TOP + 0.05))
    settling = simulate([plank], [TABLE, pedestal])
    assert settling.displacement("plank") > 0.01
    assert settling.planks[0].rotation > math.radians(30)
    assert settles([plank], [TABLE, pedestal]) == ["plank"]
    # The same plank with its centre 1 cm inside the edge stays.
    inside = BoxBody("plank", PLANK, flat(0.447, 0.0, TOP + 0.05))
    assert simulate([inside], [TABLE, pedestal]).displacement("plank") < 0.001


def test_displacement_is_measured_at_every_step_of_the_run():
    drop = BoxBody("a", PLANK, flat(0.4, 0.0, TOP + 0.01))
    settling = simulate([drop], [TABLE], duration=0.25)
    (motion,) = settling.planks
    assert settling.steps == 60
    assert motion.displacement >= motion.final_displacement > 0.009
    # 6 steps of 1/240 s: still falling, by Bullet's semi-implicit Euler g dt^2 n (n + 1) / 2.
    short = simulate([drop], [TABLE], duration=0.025)
    assert short.steps == 6
    fallen = 9.81 * (1 / 240) ** 2 * 6 * 7 / 2
    assert short.planks[0].displacement == pytest.approx(fallen, rel=0.02)
    assert short.planks[0].final_displacement == pytest.approx(fallen, rel=0.02)


def test_the_same_inputs_give_the_same_numbers():
    planks = [BoxBody("a", PLANK, flat(0.4, 0.0, TOP)),
              BoxBody("b", PLANK, flat(0.45, 0.0, TOP + 0.0064, 45.0))]
    first = simulate(planks, [TABLE])
    assert simulate(planks, [TABLE]) == first
    assert all(isinstance(m, PlankMotion) for m in first.planks)


def test_the_caller_s_clients_are_left_alone():
    own = p.connect(p.DIRECT)
    try:
        body = p.createMultiBody(1.0, p.createCollisionShape(p.GEOM_SPHERE, radius=0.1,
                                                             physicsClientId=own),
                                 basePosition=[0, 0, 1], physicsClientId=own)
        simulate([("a", PLANK, flat(0.4, 0.0, TOP + 0.01))], [TABLE])
        assert p.isConnected(physicsClientId=own)
        assert p.getNumBodies(physicsClientId=own) == 1
        assert p.getBasePositionAndOrientation(body, physicsClientId=own)[0] == (0.0, 0.0, 1.0)
    finally:
        p.disconnect(physicsClientId=own)


def test_duplicate_names_and_bad_durations_are_refused():
    plank = ("a", PLANK, flat(0.4, 0.0, TOP))
    with pytest.raises(ValueError, match="names must be unique"):
        simulate([plank, plank], [TABLE])
    with pytest.raises(ValueError, match="duration"):
        simulate([plank], [TABLE], duration=0.0)
    with pytest.raises(ValueError, match="timestep"):
        simulate([plank], [TABLE], timestep=-1.0)
    with pytest.raises(KeyError):
        simulate([plank], [TABLE], duration=0.01).displacement("b")


def test_a_collision_world_built_in_the_same_process_changes_nothing():
    """Bullet keeps its contact breaking threshold in one process-wide global, and the refiners'
    worlds set it to 1 mm: the same 13 planks of twisted-tower-24 must stand as well after one
    was built (they moved 89 mm when the check ran with that threshold), and the world's own
    threshold is back in force afterwards."""
    from domains.keva.structure import PLANK_BOX, load_structure
    from workers import world as worlds
    from workers.world import CONTACT_BREAKING_THRESHOLD

    structure = load_structure("twisted-tower-24")
    top = Pose((0.5, 0.0, TOP))
    planks = [(f"p{i}", PLANK_BOX, structure.plank_pose(i, top)) for i in range(13)]
    before = simulate(planks, [TABLE])
    client = p.connect(p.DIRECT)
    try:
        worlds.build_world(Scene((), panda_robot()), client)
        assert worlds._threshold[0] == CONTACT_BREAKING_THRESHOLD
        after = simulate(planks, [TABLE])
        assert worlds._threshold[0] == CONTACT_BREAKING_THRESHOLD
    finally:
        p.disconnect(physicsClientId=client)
    assert after == before and after.moved() == []
