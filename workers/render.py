"""Draw a branch of a policy file: ``stamp render``.

:func:`render_branch` replays one RTL path of the file (path ``N`` in the depth-first, file order
of :func:`common.policy_file.iter_paths`) in a replay world (:mod:`workers.replay`, the file
alone) and renders it with PyBullet's software renderer (``p.ER_TINY_RENDERER``: headless, no
OpenGL context needed). The branch is drawn up to its first unrefined edge.

Output by the name of ``out``:

- ``*.gif``: one animated GIF (needs Pillow);
- ``*.png``: numbered frames beside it, ``name_0000.png``, ``name_0001.png``... (no Pillow
  needed: PNG is written with ``zlib``);
- anything else: a directory of ``frame_0000.png``...

Frames are spaced evenly along the trajectory (in joint space) and capped at ``max_frames``;
every node of the branch is also a frame, so grasps and releases show.
"""

from __future__ import annotations

import itertools
import logging
import math
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p

from common.concrete_state import HeldObject
from common.policy_file import FilePath, PolicyFile, iter_paths
from common.straight_motion import deltas, lerp
from workers.replay import ReplayWorld, load_replay_world

log = logging.getLogger(__name__)


class RenderError(ValueError):
    """The branch cannot be drawn (no such branch, nothing refined on it, unwritable output)."""


@dataclass(frozen=True)
class Camera:
    """A camera looking at ``target`` from ``distance`` m at ``yaw``/``pitch`` degrees."""

    target: tuple[float, float, float] = (0.45, 0.0, 0.1)
    distance: float = 1.6
    yaw: float = 50.0
    pitch: float = -35.0
    width: int = 320
    height: int = 240
    fov: float = 50.0


def default_camera(policy: PolicyFile, width: int = 320, height: int = 240,
                   path: FilePath | None = None) -> Camera:
    """A camera on the robot's base and the movable bodies' initial positions, and on where a
    mobile or flying robot's base goes along ``path``."""
    robot = policy.scene.robot
    points = [robot.base_pose.position]
    points += [b.pose.position for b in policy.scene.bodies if b.movable]
    if path is not None and robot.base_dims:
        index = policy.index
        for node_id in path.nodes[:-1]:
            edge = index[node_id].edge
            for segment in (edge.segments + tuple(s for o in edge.outcomes for s in o.segments)
                            if edge is not None else ()):
                for q in segment.path:
                    base = robot.base_from_vector(q)
                    if base is not None:
                        points.append(base[0])
    cx = sum(q[0] for q in points) / len(points)
    cy = sum(q[1] for q in points) / len(points)
    cz = 0.1 if not robot.base_dims else sum(q[2] for q in points) / len(points)
    spread = max(math.dist((cx, cy), q[:2]) for q in points)
    # A base that travels is seen from higher up, over what stands around it (walls).
    pitch = -35.0 if not robot.base_dims else -60.0
    return Camera((cx, cy, cz), max(1.2, 2.2 * spread + 0.6), pitch=pitch, width=width,
                  height=height)


@dataclass(frozen=True)
class Frame:
    """A state to draw: configuration vector and held object (free objects stay as placed)."""

    config: tuple[float, ...]
    held: HeldObject | None


def branch_path(policy: PolicyFile, branch: int) -> FilePath:
    """RTL path ``branch`` (depth first, file order, from 0); :class:`RenderError` if none."""
    if branch < 0:
        raise RenderError("branch numbers start at 0")
    path = next(itertools.islice(iter_paths(policy), branch, None), None)
    if path is None:
        count = sum(1 for _ in itertools.islice(iter_paths(policy), branch + 1))
        raise RenderError(f"the policy has {count} branch(es); there is no branch {branch}")
    return path


def _frames(world: ReplayWorld, policy: PolicyFile, path: FilePath, step: float
            ) -> Iterator[tuple[Frame, bool]]:
    """(frame, is a node or segment boundary) along the path; loads node states as it goes.
    An outcome's own motion (a drift) is drawn after the trajectory, for the outcome the path
    follows."""
    index = policy.index
    wrapped = policy.wrapped
    for node_id, outcome in zip(path.nodes[:-1], path.outcomes):
        node = index[node_id]
        edge = node.edge
        if edge is None or not edge.refined or node.state is None:
            return
        world.load_state(node.state)
        held = node.state.held
        followed = next((o for o in edge.outcomes if o.name == outcome), None)
        for segment in edge.segments + (followed.segments if followed else ()):
            if held is not None and segment.held is None:  # release where the gripper is
                world.set_config(segment.path[0])
                world.carry(held)
            held = segment.held
            pts = segment.path
            yield Frame(pts[0], held), True
            for a, b in itertools.pairwise(pts):
                delta = deltas(a, b, wrapped)
                n = max(1, math.ceil(max(abs(d) for d in delta) / step))
                for s in range(1, n + 1):
                    yield Frame(tuple(lerp(a, delta, s / n, wrapped)), held), s == n


def _render(world: ReplayWorld, frame: Frame, camera: Camera) -> bytes:
    world.set_config(frame.config)
    if frame.held is not None:
        world.carry(frame.held)
    view = p.computeViewMatrixFromYawPitchRoll(
        camera.target, camera.distance, camera.yaw, camera.pitch, 0.0, 2,
        physicsClientId=world.client,
    )
    # Clip planes that follow the distance: a hangar seen from 18 m must not lose its far half.
    projection = p.computeProjectionMatrixFOV(
        camera.fov, camera.width / camera.height, max(0.02, camera.distance / 200.0),
        3.0 * camera.distance + 5.0, physicsClientId=world.client
    )
    _, _, rgba, _, _ = p.getCameraImage(
        camera.width, camera.height, view, projection, renderer=p.ER_TINY_RENDERER,
        physicsClientId=world.client,
    )
    pixels = np.asarray(rgba, dtype=np.uint8).reshape(camera.height, camera.width, 4)
    return pixels[:, :, :3].tobytes()


def write_png(path: Path, rgb: bytes, width: int, height: int) -> None:
    """Write 8-bit RGB pixels (rows top to bottom) as a PNG file."""
    rows = b"".join(b"\x00" + rgb[y * width * 3 : (y + 1) * width * 3] for y in range(height))

    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(
            ">I", zlib.crc32(kind + data) & 0xFFFFFFFF
        )

    header = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(
        b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(rows, 6))
        + chunk(b"IEND", b"")
    )


def _write_gif(path: Path, images: list[bytes], camera: Camera, fps: float) -> None:
    try:
        from PIL import Image
    except ImportError:
        raise RenderError(
            "GIF output needs Pillow (pip install pillow); PNG frames (--out frames.png) do not"
        ) from None
    frames = [Image.frombytes("RGB", (camera.width, camera.height), im) for im in images]
    frames[0].save(path, save_all=True, append_images=frames[1:], loop=0,
                   duration=max(20, int(1000 / fps)), optimize=False)


@dataclass(frozen=True)
class RenderResult:
    """What :func:`render_branch` drew: the branch (its path label), frames, files written."""

    branch: int
    path: str
    frames: int
    files: tuple[str, ...]


def render_branch(
    policy: PolicyFile,
    out: str | Path,
    *,
    branch: int = 0,
    camera: Camera | None = None,
    max_frames: int = 90,
    fps: float = 15.0,
    step: float = 0.02,
) -> RenderResult:
    """Draw branch ``branch`` of ``policy`` to ``out`` (see the module docstring for formats).

    ``step`` is the joint-space spacing (rad, max-norm) of candidate frames before capping.
    """
    if max_frames < 1:
        raise RenderError("max_frames must be at least 1")
    path = branch_path(policy, branch)
    camera = camera or default_camera(policy, path=path)
    world = load_replay_world(policy.scene)
    try:
        # Two passes: the first (no drawing) to choose the frames, the second draws them as the
        # replay reaches them (the replay moves objects as it goes).
        frames = list(_frames(world, policy, path, step))
        if not frames:
            raise RenderError(f"branch {branch} ({path.label()}) has no refined action to draw")
        keep = _subsample(frames, max_frames)
        images = [
            _render(world, frame, camera)
            for i, (frame, _) in enumerate(_frames(world, policy, path, step))
            if i in keep
        ]
    finally:
        world.close()
    target = Path(out)
    files = _write(target, images, camera, fps)
    log.info("branch %d (%s): %d frames -> %s", branch, path.label(), len(images), target)
    return RenderResult(branch, path.label(), len(images), tuple(str(f) for f in files))


def _subsample(frames: list[tuple[Frame, bool]], max_frames: int) -> set[int]:
    """Indices to draw: boundaries first (up to the cap), the rest evenly spaced."""
    boundaries = [i for i, (_, b) in enumerate(frames) if b]
    if len(frames) <= max_frames:
        return set(range(len(frames)))
    keep = set(boundaries[: max_frames // 2])
    room = max_frames - len(keep)
    stride = len(frames) / max(1, room)
    keep |= {min(len(frames) - 1, int(k * stride)) for k in range(room)}
    keep.add(len(frames) - 1)
    return keep


def _write(target: Path, images: list[bytes], camera: Camera, fps: float) -> list[Path]:
    try:
        if target.suffix.lower() == ".gif":
            target.parent.mkdir(parents=True, exist_ok=True)
            _write_gif(target, images, camera, fps)
            return [target]
        if target.suffix.lower() == ".png":
            target.parent.mkdir(parents=True, exist_ok=True)
            names = [target.with_name(f"{target.stem}_{i:04d}.png") for i in range(len(images))]
        else:
            target.mkdir(parents=True, exist_ok=True)
            names = [target / f"frame_{i:04d}.png" for i in range(len(images))]
        for name, image in zip(names, images):
            write_png(name, image, camera.width, camera.height)
        return names
    except OSError as exc:
        raise RenderError(f"cannot write {target}: {exc}") from None
