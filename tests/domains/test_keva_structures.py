"""The Keva structure files: they load, they hold the planks their names say, the planks neither
interpenetrate nor float, every prefix of the build order stands under the physics, and bad
files are refused with one line naming the file and the field."""

from __future__ import annotations

import itertools
import json
import math

import pybullet as p
import pytest

from common.concrete_state import Pose
from common.scene import Box, quaternion_yaw, yaw_quaternion
from domains.keva.structure import (
    PLANK_BOX,
    PLANK_SIZE,
    Structure,
    load_structure,
    quaternion_from_rpy,
    structure_names,
)
from workers.stability import BoxBody, simulate

COUNTS = {"3pi": 9, "tower-12": 12, "tower-24": 24, "twisted-tower-12": 12, "twisted-tower-24": 24}
NAMES = tuple(COUNTS)
T = 0.0064  # plank thickness: a flat layer's height
TABLE_TOP = Pose((0.45, -0.1, 0.72), yaw_quaternion(math.radians(30.0)))
"""A table top away from the origin and turned, so that plank_pose's transform is exercised."""
TABLE = BoxBody("table", Box((0.3, 0.3, 0.02)), Pose((0.45, -0.1, 0.70), TABLE_TOP.orientation))


def yaw_deg(pose: Pose) -> float:
    return math.degrees(quaternion_yaw(pose.orientation))


def same_angle(a_deg: float, b_deg: float, tol: float = 1e-6) -> bool:
    return abs((a_deg - b_deg + 180.0) % 360.0 - 180.0) < tol


def rotate(q, v):
    pos, _ = p.multiplyTransforms((0, 0, 0), q, v, (0, 0, 0, 1))
    return pos


# -- loading -----------------------------------------------------------------------------------


def test_every_bundled_structure_loads_under_its_file_name():
    assert structure_names() == tuple(sorted(NAMES))
    for name in NAMES:
        structure = load_structure(name)
        assert isinstance(structure, Structure)
        assert structure.name == name and structure.description
        assert len(structure.planks) == COUNTS[name]


def test_the_plank_is_a_keva_plank():
    assert PLANK_SIZE == (0.114, 0.019, 0.0064)
    assert PLANK_BOX.half_extents == pytest.approx((0.057, 0.0095, 0.0032))


def test_tower_12_is_6_layers_of_2_each_turned_90_degrees():
    # By hand: layer k (0..5) lies on the layers below, so its centre is at 3.2 mm + k * 6.4 mm;
    # even layers run along x, 4 cm either side of the centre line, odd ones along y.
    expected = []
    for k in range(6):
        z = 0.0032 + 0.0064 * k
        if k % 2 == 0:
            expected += [((0.0, -0.04, z), 0.0), ((0.0, 0.04, z), 0.0)]
        else:
            expected += [((-0.04, 0.0, z), 90.0), ((0.04, 0.0, z), 90.0)]
    planks = load_structure("tower-12").planks
    assert len(planks) == 12
    for plank, (xyz, yaw) in zip(planks, expected, strict=True):
        assert plank.position == pytest.approx(xyz, abs=1e-9)
        assert same_angle(yaw_deg(plank), yaw)
        assert rotate(plank.orientation, (0, 0, 1)) == pytest.approx((0, 0, 1), abs=1e-9)  # flat
    layer_yaws = [yaw_deg(planks[2 * k]) for k in range(6)]
    for below, above in itertools.pairwise(layer_yaws):
        assert same_angle(abs(above - below), 90.0)


def test_twisted_tower_12_layer_i_is_turned_15_i_degrees_and_centred():
    planks = load_structure("twisted-tower-12").planks
    assert len(planks) == 12
    for i, plank in enumerate(planks):
        assert plank.position == pytest.approx((0.0, 0.0, 0.0032 + 0.0064 * i), abs=1e-9)
        assert same_angle(yaw_deg(plank), 15.0 * i), (i, yaw_deg(plank))


def test_the_24_plank_towers_begin_with_the_12_plank_ones():
    for short, tall in (("tower-12", "tower-24"), ("twisted-tower-12", "twisted-tower-24")):
        assert load_structure(tall).planks[:12] == load_structure(short).planks
    twisted = load_structure("twisted-tower-24").planks
    assert same_angle(yaw_deg(twisted[23]), 345.0)
    assert load_structure("tower-24").planks[23].position == pytest.approx(
        (0.04, 0.0, 0.0032 + 0.0064 * 11))


def test_3pi_is_three_pi_shapes_of_two_legs_on_end_and_a_top():
    planks = load_structure("3pi").planks
    for j in range(3):
        left, right, top = planks[3 * j: 3 * j + 3]
        for leg in (left, right):
            # Standing on end: the plank's length (local x) is vertical, its centre half up.
            assert abs(rotate(leg.orientation, (1, 0, 0))[2]) == pytest.approx(1.0)
            assert leg.position[2] == pytest.approx(PLANK_SIZE[0] / 2)
        assert rotate(top.orientation, (0, 0, 1)) == pytest.approx((0, 0, 1), abs=1e-9)
        assert top.position[2] == pytest.approx(PLANK_SIZE[0] + PLANK_SIZE[2] / 2)
        assert left.position[1] == right.position[1] == top.position[1]
        assert abs(left.position[0] - right.position[0]) == pytest.approx(0.09)


def test_plank_pose_puts_the_structure_frame_on_the_table_top():
    structure = load_structure("3pi")
    for i, local in enumerate(structure.planks):
        world = structure.plank_pose(i, TABLE_TOP)
        pos, orn = p.multiplyTransforms(TABLE_TOP.position, TABLE_TOP.orientation,
                                        local.position, local.orientation)
        assert world.position == pytest.approx(pos, abs=1e-6)  # PyBullet's math is float32
        assert abs(sum(a * b for a, b in zip(world.orientation, orn))) == pytest.approx(1.0)


@pytest.mark.parametrize("rpy", [(0.0, 0.0, 0.0), (0.3, -1.2, 2.5), (0.0, math.pi / 2, 0.4),
                                 (-2.0, 0.7, -3.0)])
def test_quaternion_from_rpy_is_pybullets(rpy):
    assert quaternion_from_rpy(*rpy) == pytest.approx(p.getQuaternionFromEuler(rpy), abs=1e-12)


# -- geometry: no interpenetration, every plank supported ----------------------------------------


@pytest.fixture(scope="module")
def client():
    cid = p.connect(p.DIRECT)
    yield cid
    p.disconnect(physicsClientId=cid)


def _load(client: int, box: Box, pose: Pose) -> int:
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=list(box.half_extents),
                                   physicsClientId=client)
    return p.createMultiBody(1.0, shape, -1, list(pose.position), list(pose.orientation),
                             physicsClientId=client)


@pytest.mark.parametrize("name", NAMES)
def test_no_plank_penetrates_another_and_each_rests_on_the_table_or_on_planks_placed_before(
        client, name):
    p.resetSimulation(physicsClientId=client)
    structure = load_structure(name)
    table = _load(client, TABLE.box, TABLE.pose)
    placed = [table]
    for i in range(len(structure.planks)):
        pose = structure.plank_pose(i, TABLE_TOP)
        body = _load(client, PLANK_BOX, pose)
        supported = False
        for other in placed:
            points = p.getClosestPoints(body, other, 0.002, physicsClientId=client)
            assert all(c[8] > -0.0005 for c in points), (name, i, other, min(c[8] for c in points))
            # Within 1 mm of a body placed before, touching it below the plank's centre.
            supported |= any(c[8] < 0.001 and c[6][2] < pose.position[2] - 0.001 for c in points)
        assert supported, (name, i)
        placed.append(body)


# -- physics: every prefix of the build order stands --------------------------------------------

PREFIXES = {name: range(1, len(load_structure(name).planks) + 1)
            for name in ("3pi", "tower-12", "twisted-tower-12")}
# The first 12 planks of the 24-plank towers are the 12-plank ones (tested above), so their
# prefixes up to 12 are covered there; of the longer ones, three: the first plank above the
# 12-plank tower, the last but one and the whole tower (all 12 would take ~20 s more).
PREFIXES |= {"tower-24": (13, 23, 24), "twisted-tower-24": (13, 23, 24)}


def _bodies(structure: Structure, n: int) -> list[BoxBody]:
    return [BoxBody(f"plank{i}", PLANK_BOX, structure.plank_pose(i, TABLE_TOP)) for i in range(n)]


@pytest.mark.parametrize("name", sorted(PREFIXES))
def test_every_prefix_of_the_build_order_stands(name):
    structure = load_structure(name)
    for n in PREFIXES[name]:
        settling = simulate(_bodies(structure, n), [TABLE])
        worst = max(settling.planks, key=lambda m: m.displacement)
        assert settling.moved() == [], (name, n, worst)  # nothing moves 5 mm (measured: < 1.5)


def test_a_structure_missing_its_legs_falls():
    """The check on prefixes can fail: the top of the first pi without its second leg tips."""
    structure = load_structure("3pi")
    planks = [b for i, b in enumerate(_bodies(structure, 3)) if i != 1]
    settling = simulate(planks, [TABLE])
    assert settling.displacement("plank2") > 0.02


# -- bad files ----------------------------------------------------------------------------------

GOOD_PLANK = {"xyz": [0.0, 0.0, 0.0032], "rpy_deg": [0, 0, 0]}


def _write(tmp_path, data) -> str:
    path = tmp_path / "bad.json"
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return str(path)


def _good(**changes):
    data = {"name": "bad", "description": "a test file", "planks": [dict(GOOD_PLANK)]}
    data.update(changes)
    return data


@pytest.mark.parametrize("data, expected", [
    ({"description": "d", "planks": [GOOD_PLANK]}, "missing field 'name'"),
    ({"name": "n", "planks": [GOOD_PLANK]}, "missing field 'description'"),
    ({"name": "n", "description": "d"}, "missing field 'planks'"),
    (_good(planks=[]), "field 'planks' must be a non-empty list"),
    (_good(name=3), "field 'name' must be a non-empty string"),
    (_good(planks=[{"rpy_deg": [0, 0, 0]}]), "planks[0]: missing field 'xyz'"),
    (_good(planks=[GOOD_PLANK, {"xyz": [0, 0, 0.0096]}]), "planks[1]: missing field 'rpy_deg'"),
    (_good(planks=[{"xyz": [0, 0], "rpy_deg": [0, 0, 0]}]),
     "planks[0].xyz: expected a list of 3 numbers, got 2"),
    (_good(planks=[{"xyz": [0, 0, 0.0032], "rpy_deg": 90}]),
     "planks[0].rpy_deg: expected a list of 3 numbers, got int"),
    (_good(planks=[{"xyz": [0, "a", 0.0032], "rpy_deg": [0, 0, 0]}]),
     "planks[0].xyz[1]: expected a finite number, got 'a'"),
    (_good(planks=[{"xyz": [0, 0, 0.0032], "rpy_deg": [0, 0, True]}]),
     "planks[0].rpy_deg[2]: expected a finite number, got True"),
    (_good(planks=[{"xyz": [0, 0, 0.0032], "rpy_deg": [0, 0, 0], "yaw": 3}]),
     "planks[0]: unknown field 'yaw' (known: xyz, rpy_deg)"),
    ([1, 2], "expected a JSON object, got list"),
])
def test_a_bad_file_is_refused_with_one_line_naming_the_file_and_the_field(
        tmp_path, data, expected):
    path = _write(tmp_path, data)
    with pytest.raises(ValueError) as error:
        load_structure(path)
    message = str(error.value)
    assert "\n" not in message
    assert message.startswith(path) and message.endswith(expected), message


@pytest.mark.parametrize("text, value", [('[0, NaN, 0.0032]', "nan"),
                                         ('[0, 0, Infinity]', "inf")])
def test_a_non_finite_number_is_refused(tmp_path, text, value):
    path = _write(tmp_path, '{"name": "n", "description": "d", "planks": '
                            f'[{{"xyz": {text}, "rpy_deg": [0, 0, 0]}}]}}')
    with pytest.raises(ValueError, match=r"planks\[0\]\.xyz\[\d\]: expected a finite number, "
                                         f"got {value}$"):
        load_structure(path)


def test_a_file_that_is_not_json_is_refused_in_one_line(tmp_path):
    path = _write(tmp_path, '{"name": "n",\n "planks": [')
    with pytest.raises(ValueError) as error:
        load_structure(path)
    assert str(error.value).startswith(f"{path}: not a JSON file: ")
    assert "\n" not in str(error.value)


def test_a_missing_file_is_refused_naming_it(tmp_path):
    path = str(tmp_path / "nowhere.json")
    with pytest.raises(ValueError, match=f"^{path}: cannot read: "):
        load_structure(path)


def test_an_unknown_structure_name_lists_the_known_ones():
    with pytest.raises(ValueError) as error:
        load_structure("pyramid")
    assert str(error.value) == ("unknown Keva structure 'pyramid'; known: "
                                "3pi, tower-12, tower-24, twisted-tower-12, twisted-tower-24")
