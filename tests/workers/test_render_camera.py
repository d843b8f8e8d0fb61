"""``stamp render``'s default camera frames what a branch touches, from the robot's side.

The policy is the solved find_the_can example of ``docs/policy-format.md``: a Panda at the origin
facing +x, a cabinet whose front is at x = 0.938 - 0.2 = 0.738 m (its side panels' centre and
half-depth), drawers that open towards -x (towards the robot), a can revealed on the upper drawer
at z = 0.457 (branch 0) or on the lower one at z = 0.227 (branch 1). Points are projected with
the view and projection matrices the renderer draws with; the camera's position is read off the
inverted view matrix.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.policy_file import policy_from_plain
from workers.render import render_branch
from workers.render_camera import (
    FILL,
    Camera,
    branch_touches,
    camera_for_box,
    camera_matrices,
    default_camera,
)
from workers.render_frames import branch_path
from workers.replay import load_replay_world

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "docs" / "examples" / "policy-example.json"
CABINET_FRONT_X = 0.938 - 0.2
CAN_HALF = (0.03, 0.03, 0.06)
DRAWER_HALF = (0.18, 0.18, 0.015)
CAN_RED = (0.85, 0.2, 0.15)


@pytest.fixture(scope="module")
def plain() -> dict:
    return json.loads(EXAMPLE.read_text())


@pytest.fixture(scope="module")
def policy(plain):
    return policy_from_plain(plain, str(EXAMPLE))


def eye_of(camera: Camera) -> np.ndarray:
    """The camera's position: the inverted view matrix's translation."""
    view, _ = camera_matrices(camera)
    return np.linalg.inv(np.array(view).reshape(4, 4).T)[:3, 3]


def ndc(camera: Camera, point) -> tuple[float, float]:
    """Normalised device coordinates of ``point`` (inside the image: both in (-1, 1))."""
    view, projection = camera_matrices(camera)
    clip = (np.array(projection).reshape(4, 4).T @ np.array(view).reshape(4, 4).T
            @ np.array([*point, 1.0]))
    assert clip[3] > 0, f"{point} is behind the camera"
    return clip[0] / clip[3], clip[1] / clip[3]


def corners(centre, half):
    """The 8 corners of the box of half-extents ``half`` around ``centre``."""
    return [tuple(c + s * h for c, s, h in zip(centre, signs, half))
            for signs in itertools.product((-1, 1), repeat=3)]


def in_image(camera: Camera, points) -> bool:
    return all(abs(x) < 1 and abs(y) < 1 for x, y in (ndc(camera, q) for q in points))


def visible_poses(plain: dict, path, name: str) -> list[tuple[float, float, float]]:
    """Where ``name`` stands, not hidden, in the nodes of ``path``."""
    nodes = {n["id"]: n for n in plain["nodes"]}
    out = []
    for node_id in path.nodes:
        state = nodes[node_id]["state"]
        flags = dict(map(tuple, state["flags"]))
        for obj, pose in state["objects"]:
            if obj == name and flags.get(f"hidden:{name}") is not True:
                out.append(tuple(pose[:3]))
    return out


@pytest.mark.parametrize("branch, drawer, can_z", [(0, "upper_drawer", 0.457),
                                                   (1, "lower_drawer", 0.227)])
def test_find_the_can_is_seen_from_the_robots_side(policy, plain, branch, drawer, can_z):
    path = branch_path(policy, branch)
    camera = default_camera(policy, path=path)
    eye = eye_of(camera)
    # In front of the cabinet, behind the robot (at the origin, facing +x) and above it.
    assert eye[0] < CABINET_FRONT_X and eye[0] < 0.0 and eye[2] > 0.5
    assert np.allclose(eye, camera.eye, atol=1e-5)
    assert -40.0 <= camera.pitch <= -30.0
    cans = visible_poses(plain, path, "can")
    assert cans and all(abs(z - can_z) < 0.005 for _, _, z in cans)
    points = [q for c in cans for q in corners(c, CAN_HALF)]
    for name in ("upper_drawer", "lower_drawer"):
        points += [q for c in visible_poses(plain, path, name) for q in corners(c, DRAWER_HALF)]
    points.append((0.0, 0.0, 0.0))  # the robot's base
    assert in_image(camera, points)
    # Not tiny: the opened drawer spans over a tenth of the image's width (0.2 in NDC).
    xs = [ndc(camera, q)[0] for c in visible_poses(plain, path, drawer)
          for q in corners(c, DRAWER_HALF)]
    assert max(xs) - min(xs) > 0.2


def test_what_the_find_the_can_branch_touches(policy):
    world = load_replay_world(policy.scene)
    try:
        touched = branch_touches(world, policy, branch_path(policy, 0))
    finally:
        world.close()
    assert touched.moved_names == {"upper_drawer", "can"}
    # The closed upper drawer (z 0.365..0.395, y -0.18..0.17) sits 5 mm above the middle shelf
    # and 2 cm inside the side panels; the top panel is 17 cm above it, the lower drawer 20 cm
    # below, the floor a metre.
    assert {"side_left", "side_right", "middle_shelf"} <= touched.near_names
    assert not {"top_panel", "lower_drawer", "floor", "pedestal"} & touched.near_names
    (lx, _, lz), (hx, _, _) = touched.box
    # The can's placeholder (z = -0.8, under the floor) is not in it; the cabinet's back is.
    assert lz > -0.3 and hx >= 0.938 + 0.2 - 1e-3 and lx < 0.0


def test_default_camera_is_deterministic(policy):
    path = branch_path(policy, 1)
    assert default_camera(policy, path=path) == default_camera(policy, path=path)


def _turned(plain: dict, angle: float) -> dict:
    """The policy with the whole world (robot base, bodies, object poses) turned by ``angle``
    about the z axis through the robot's base (the origin)."""
    c, s = math.cos(angle), math.sin(angle)
    qz = (0.0, 0.0, math.sin(angle / 2), math.cos(angle / 2))

    def turn(pose):
        x, y, z, bx, by, bz, bw = pose
        ax, ay, az, aw = qz
        return [c * x - s * y, s * x + c * y, z,
                aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz]

    out = copy.deepcopy(plain)
    for body in out["scene"]["bodies"]:
        body["pose"] = turn(body["pose"])
    out["scene"]["robot"]["base_pose"] = turn(out["scene"]["robot"]["base_pose"])
    for node in out["nodes"]:
        node["state"]["objects"] = [[n, turn(p)] for n, p in node["state"]["objects"]]
    return out


def test_a_branch_to_the_side_moves_the_camera_there(policy, plain):
    """The same branch, the world turned a quarter to the left: the cabinet stands at +y, its
    front at y = 0.738, and the camera follows it, turned a quarter too."""
    turned = policy_from_plain(_turned(plain, math.pi / 2), "turned")
    before = default_camera(policy, path=branch_path(policy, 0))
    after = default_camera(turned, path=branch_path(turned, 0))
    tx, ty, tz = before.target
    assert after.target == pytest.approx((-ty, tx, tz), abs=1e-4)
    assert after.target[1] > 0.2
    assert (after.yaw - before.yaw) % 360.0 == pytest.approx(90.0, abs=1e-3)
    assert after.distance == pytest.approx(before.distance, abs=1e-4)
    eye = eye_of(after)
    assert eye[1] < CABINET_FRONT_X and eye[1] < 0.0
    can = visible_poses(_turned(plain, math.pi / 2), branch_path(turned, 0), "can")[0]
    assert can[1] > 0.5 and in_image(after, corners(can, CAN_HALF))


def test_camera_for_a_box_far_to_the_side():
    """A box 2 m to the left of a robot facing +y: the camera looks at it, from behind the
    robot (y < 2 - 0.2), along +y turned 30 degrees left (PyBullet yaw 90 + 30 - 90 = 30), and
    the box's farthest-out corner is at FILL of the image's half-size."""
    box = ((-0.2, 1.8, 0.0), (0.2, 2.2, 0.4))
    camera = camera_for_box(box, math.pi / 2, pitch=-35.0, width=320, height=240)
    assert camera.yaw == pytest.approx(30.0)
    assert -0.2 < camera.target[0] < 0.2 and 1.8 < camera.target[1] < 2.2
    eye = eye_of(camera)
    assert eye[1] < 1.8 and eye[2] > 0.4
    coords = [ndc(camera, corner) for corner in itertools.product(*zip(*box))]
    biggest = max(max(abs(x), abs(y)) for x, y in coords)
    assert biggest == pytest.approx(FILL, abs=1e-6)
    xs, ys = [x for x, _ in coords], [y for _, y in coords]
    assert abs(min(xs) + max(xs)) < 0.05 and abs(min(ys) + max(ys)) < 0.05  # centred


def red_pixels(png: Path) -> int:
    from PIL import Image

    with Image.open(png) as image:
        rgb = np.asarray(image.convert("RGB"), dtype=int)
    r, g, b = (rgb[..., k] for k in range(3))
    return int(np.sum((r > 150) & (g < 90) & (b < 90)))


def test_the_can_shows_and_its_placeholder_does_not(plain, tmp_path):
    """Branch 0 drawn with the default camera: the can, once revealed, is in the last frame;
    while it is hidden, its placeholder (moved here in front of the robot, in view) is not
    drawn."""
    moved = copy.deepcopy(plain)
    state = moved["nodes"][0]["state"]
    state["objects"] = [[n, [0.45, -0.1, 0.3, 0, 0, 0, 1] if n == "can" else p]
                        for n, p in state["objects"]]
    policy = policy_from_plain(moved, "moved")
    camera = default_camera(policy, 160, 120, path=branch_path(policy, 0))
    assert in_image(camera, corners((0.45, -0.1, 0.3), CAN_HALF))
    result = render_branch(policy, tmp_path / "f.png", branch=0, camera=camera, max_frames=3)
    first, last = (Path(f) for f in (result.files[0], result.files[-1]))
    assert red_pixels(first) == 0
    assert red_pixels(last) >= 4


def _stamp(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120, check=False)


def test_stamp_render_frames_the_branch_and_takes_a_camera(tmp_path):
    from PIL import Image

    run = _stamp("render", str(EXAMPLE), "--out", str(tmp_path / "b.gif"), "--size", "96x72",
                 "--max-frames", "3")
    assert run.returncode == 0, run.stderr
    assert "branch 0 (n0 -found-> n1 -ok-> n3): 3 frames" in run.stdout
    with Image.open(tmp_path / "b.gif") as gif:
        assert gif.size == (96, 72) and gif.n_frames == 3
    default = _stamp("render", str(EXAMPLE), "--out", str(tmp_path / "d.png"),
                     "--max-frames", "1", "--size", "96x72")
    top = _stamp("render", str(EXAMPLE), "--out", str(tmp_path / "t.png"), "--max-frames", "1",
                 "--size", "96x72", "--camera", "0", "-89", "3")
    assert default.returncode == 0 and top.returncode == 0, default.stderr + top.stderr
    assert (tmp_path / "d_0000.png").read_bytes() != (tmp_path / "t_0000.png").read_bytes()
