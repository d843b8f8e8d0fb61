"""The ``stamp validate`` and ``stamp render`` sub-commands (policy files).

Both read the file with :mod:`common.policy_file` first (a malformed file is exit code 2 with a
message naming the file and the field, never a traceback), then import the worker-side code
(``workers.validate`` / ``workers.render``, which need PyBullet) inside the command function:
the coordinator never imports PyBullet at module level, and a missing ``worker`` extra is a
readable error too.

Exit codes: 0 valid (validate) or drawn (render); 1 invalid (validate); 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from cli.arguments import non_negative_int, positive_float

EXIT_VALID, EXIT_INVALID, EXIT_BAD_INPUT = 0, 1, 2


def _read(path: str):
    """The policy file at ``path``, or ``None`` after printing why it cannot be read."""
    from common.policy_file import PolicyFormatError, read_policy

    try:
        return read_policy(path)
    except PolicyFormatError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return None


def _worker_import_error(command: str, exc: ImportError) -> int:
    print(
        f"error: stamp {command} needs the worker extra (PyBullet): pip install 'stamp[worker]' "
        f"({exc})",
        file=sys.stderr,
    )
    return EXIT_BAD_INPUT


def _cmd_validate(args: argparse.Namespace) -> int:
    """Replay every refined RTL path of a policy file and print what holds."""
    policy = _read(args.policy_file)
    if policy is None:
        return EXIT_BAD_INPUT
    try:
        from workers.quiet_import import import_pybullet

        import_pybullet()
        from workers.replay import SceneLoadError
        from workers.validate import validate_policy
    except ImportError as exc:
        return _worker_import_error("validate", exc)
    try:
        report = validate_policy(policy, max_time=args.time_limit, jobs=args.jobs)
    except SceneLoadError as exc:
        print(f"error: {args.policy_file}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    if args.json:
        print(json.dumps(report.to_plain()))
    else:
        print(f"valid                {str(report.valid).lower()}")
        print(f"covered_probability  {report.covered_probability:.6g}")
        print(f"paths_checked        {report.paths_checked}")
        print(f"errors               {len(report.errors)}")
        for error in report.errors:
            print(f"  {error}")
    return EXIT_VALID if report.valid else EXIT_INVALID


def _cmd_render(args: argparse.Namespace) -> int:
    """Draw one branch of a policy file as PNG frames or a GIF."""
    policy = _read(args.policy_file)
    if policy is None:
        return EXIT_BAD_INPUT
    try:
        from workers.quiet_import import import_pybullet

        import_pybullet()
        from workers.render import render_branch
        from workers.render_camera import Camera, default_camera
        from workers.render_frames import RenderError, branch_path
        from workers.replay import SceneLoadError
    except ImportError as exc:
        return _worker_import_error("render", exc)
    width, height = args.size
    try:
        camera = default_camera(policy, width, height, branch_path(policy, args.branch))
        if args.camera is not None:
            yaw, pitch, distance = args.camera
            camera = Camera(camera.target, distance, yaw, pitch, width, height, camera.fov)
        result = render_branch(
            policy, args.out, branch=args.branch, camera=camera, max_frames=args.max_frames,
            fps=args.fps,
        )
    except (RenderError, SceneLoadError) as exc:
        print(f"error: {args.policy_file}: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    print(f"branch {result.branch} ({result.path}): {result.frames} frames -> "
          f"{result.files[0] if len(result.files) == 1 else args.out}")
    return EXIT_VALID


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT, got '{text}'") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise argparse.ArgumentTypeError("width and height must be in 16..4096")
    return w, h




def _positive_int(text: str) -> int:
    value = non_negative_int(text)
    if value == 0:
        raise argparse.ArgumentTypeError("must be at least 1")
    return value


def add_policy_commands(subparsers) -> None:
    """Add ``validate`` and ``render`` to the ``stamp`` parser's sub-commands."""
    validate = subparsers.add_parser(
        "validate",
        help="replay and check every refined RTL path of a policy file",
        description="Re-execute every refined RTL path in a fresh PyBullet world from the policy "
        "file alone; check continuity, collision-freedom at 0.01 rad per joint step, "
        "attachments, outcome probabilities and goal leaves. Exit code 0 valid, 1 invalid, "
        "2 unreadable.",
    )
    validate.add_argument("policy_file", metavar="POLICY_FILE", help="a stamp-policy/2 JSON file")
    validate.add_argument("--json", action="store_true", help="print one JSON object")
    validate.add_argument("--time-limit", type=positive_float, default=math.inf, metavar="S",
                          help="stop replaying after S seconds (the file is then invalid)")
    validate.add_argument("--jobs", type=_positive_int, default=os.cpu_count() or 1, metavar="N",
                          help="replay edges in N processes (default: the cores, "
                          "%(default)s here; small files use one)")
    validate.set_defaults(run=_cmd_validate)

    render = subparsers.add_parser(
        "render",
        help="draw a branch's execution as PNG frames or a GIF",
        description="Replay one RTL path of a policy file and draw it with PyBullet's software "
        "renderer. --out NAME.gif writes a GIF, NAME.png numbered frames NAME_0000.png..., "
        "anything else a directory of frames.",
    )
    render.add_argument("policy_file", metavar="POLICY_FILE", help="a stamp-policy/2 JSON file")
    render.add_argument("--out", required=True, metavar="FILE", help="output .gif, .png or directory")
    render.add_argument("--branch", type=non_negative_int, default=0, metavar="N",
                        help="the N-th RTL path, depth first in file order (default 0)")
    render.add_argument("--size", type=_size, default=(320, 240), metavar="WxH",
                        help="image size in pixels (default 320x240)")
    render.add_argument("--max-frames", type=_positive_int, default=90, metavar="N",
                        help="at most N frames (default 90)")
    render.add_argument("--fps", type=positive_float, default=15.0, help="GIF frame rate (default 15)")
    render.add_argument("--camera", type=float, nargs=3, default=None,
                        metavar=("YAW", "PITCH", "DISTANCE"),
                        help="camera yaw and pitch (degrees) and distance (m) around the scene")
    render.set_defaults(run=_cmd_render)
