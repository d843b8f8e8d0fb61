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
every node of the branch is also a frame, so grasps and releases show. Hidden objects (a flag
``hidden:NAME`` true: their pose is a placeholder) are not drawn.

The default camera (:func:`workers.render_camera.default_camera`) frames what the branch
touches from behind the robot's right shoulder; the frames come from :mod:`workers.render_frames`.
"""

from __future__ import annotations

import logging
import struct
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pybullet as p

from common.policy_file import PolicyFile
from workers.render_camera import Camera, camera_matrices, default_camera
from workers.render_frames import Frame, RenderError, branch_frames, branch_path
from workers.replay import ReplayWorld, load_replay_world

log = logging.getLogger(__name__)
def _render(world: ReplayWorld, frame: Frame, camera: Camera) -> bytes:
    world.set_config(frame.config)
    if frame.held is not None:
        world.carry(frame.held, frame.carried)
    view, projection = camera_matrices(camera)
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
    # One palette for every frame, taken from a few of them side by side, and no dithering:
    # consecutive frames then differ only where something moves, which keeps the file small
    # (a third of the size of frames quantised one by one with dithering).
    picks = sorted({round(k * (len(frames) - 1) / (GIF_SAMPLES - 1)) for k in range(GIF_SAMPLES)})
    mosaic = Image.new("RGB", (camera.width, camera.height * len(picks)))
    for row, k in enumerate(picks):
        mosaic.paste(frames[k], (0, row * camera.height))
    palette = mosaic.quantize(colors=GIF_COLORS, method=Image.Quantize.MEDIANCUT)
    frames = [f.quantize(palette=palette, dither=Image.Dither.NONE) for f in frames]
    frames[0].save(path, save_all=True, append_images=frames[1:], loop=0,
                   duration=max(20, int(1000 / fps)), optimize=False)


GIF_COLORS = 128
"""Colours of a GIF's palette, shared by all its frames."""


GIF_SAMPLES = 6
"""Frames, evenly spaced, the palette is taken from."""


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
    world = load_replay_world(policy.scene)
    try:
        camera = camera or default_camera(policy, path=path, world=world)
        # Two passes: the first (no drawing) to choose the frames, the second draws them as the
        # replay reaches them (the replay moves objects as it goes).
        frames = list(branch_frames(world, policy, path, step))
        if not frames:
            raise RenderError(f"branch {branch} ({path.label()}) has no refined action to draw")
        keep = _subsample(frames, max_frames)
        images = [
            _render(world, frame, camera)
            for i, (frame, _) in enumerate(branch_frames(world, policy, path, step))
            if i in keep
        ]
    finally:
        world.close()
    target = Path(out)
    files = _write(target, images, camera, fps)
    log.info("branch %d (%s): %d frames -> %s", branch, path.label(), len(images), target)
    return RenderResult(branch, path.label(), len(images), tuple(str(f) for f in files))


def _subsample(frames: list[tuple[Frame, bool]], max_frames: int) -> set[int]:
    """Indices to draw, ``max_frames`` of them at most: the last frame and the first boundaries
    (up to half the cap), the rest evenly spaced among the other frames."""
    if len(frames) <= max_frames:
        return set(range(len(frames)))
    boundaries = [i for i, (_, b) in enumerate(frames) if b]
    keep = set(boundaries[: max_frames // 2]) | {len(frames) - 1}
    room = max_frames - len(keep)
    others = [i for i in range(len(frames)) if i not in keep]
    keep |= {others[int((k + 0.5) * len(others) / room)] for k in range(room)}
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
