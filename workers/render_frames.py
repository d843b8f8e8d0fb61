"""The frames of a branch that ``stamp render`` draws, and what they load.

A :class:`Frame` is a configuration and what the gripper holds (with what rides on it);
:func:`branch_path` picks RTL path ``N`` of a policy file (depth first, file order), and
``_frames`` walks it: every node of the branch is a frame, then the trajectory's straight
motions cut into steps. Hidden objects (flag ``hidden:NAME`` true: a placeholder pose) are
stowed out of sight.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from common.concrete_state import ConcreteState, HeldObject, Pose, riders_of
from common.policy_file import FilePath, PolicyFile, iter_paths
from common.refinement import Segment
from common.straight_motion import deltas, lerp
from workers.replay import ReplayWorld


class RenderError(ValueError):
    """The branch cannot be drawn (no such branch, nothing refined on it, unwritable output)."""


def hidden_names(state: ConcreteState) -> frozenset[str]:
    """The objects whose pose in ``state`` is a placeholder (flag ``hidden:NAME`` true)."""
    return frozenset(name[len("hidden:"):] for name, value in state.flags
                     if name.startswith("hidden:") and value is True)


STOWED = Pose((0.0, 0.0, -1000.0))
"""Where a hidden object goes while drawing: far out of any view."""


def load_visible(world: ReplayWorld, state: ConcreteState) -> None:
    """Load ``state``, hidden objects out of sight: their poses are placeholders, which may be
    in view (Keva's planks wait on the floor behind the robot)."""
    world.load_state(state)
    held = state.held.name if state.held is not None else None
    for name in sorted(hidden_names(state)):
        if name in world.bodies and name != held:
            world.place(name, STOWED)


@dataclass(frozen=True)
class Frame:
    """A state to draw: configuration vector, held object and what rides on it (each with its
    pose in the held object's frame); free objects stay as placed."""

    config: tuple[float, ...]
    held: HeldObject | None
    carried: tuple[tuple[str, Pose], ...] = ()


def branch_path(policy: PolicyFile, branch: int) -> FilePath:
    """RTL path ``branch`` (depth first, file order, from 0); :class:`RenderError` if none."""
    if branch < 0:
        raise RenderError("branch numbers start at 0")
    path = next(itertools.islice(iter_paths(policy), branch, None), None)
    if path is None:
        count = sum(1 for _ in itertools.islice(iter_paths(policy), branch + 1))
        raise RenderError(f"the policy has {count} branch(es); there is no branch {branch}")
    return path


def branch_frames(world: ReplayWorld, policy: PolicyFile, path: FilePath, step: float
                  ) -> Iterator[tuple[Frame, bool]]:
    """(frame, is a node or segment boundary) along the path; loads node states as it goes.
    An outcome's own motion (a drift) is drawn after the trajectory, for the outcome the path
    follows."""
    index = policy.index
    for node_id, outcome in zip(path.nodes[:-1], path.outcomes):
        node = index[node_id]
        edge = node.edge
        if edge is None or not edge.refined or node.state is None:
            return
        followed = next((o for o in edge.outcomes if o.name == outcome), None)
        segments = edge.segments + (followed.segments if followed else ())
        for frame, motion in segment_frames(world, node.state, segments, step):
            yield frame, motion is None or motion[2] == motion[3]


Motion = tuple[tuple[float, ...], tuple[float, ...], int, int]
"""A frame's place in its straight motion ``a -> b``: step ``s`` of ``n``."""


def segment_frames(world: ReplayWorld, state: ConcreteState, segments: Sequence[Segment],
                   step: float) -> Iterator[tuple[Frame, Motion | None]]:
    """The frames of ``segments`` from ``state`` (loaded first): each segment's first
    waypoint (motion ``None``), then its straight motions cut so that no coordinate moves more
    than ``step`` between two frames. The world moves as the trajectory does between frames: a
    released object (and what rides on it) stays where the gripper let go of it."""
    wrapped = world.scene.robot.wrapped
    load_visible(world, state)
    resting = dict(state.resting)
    held = state.held
    carried = state.carried()
    for segment in segments:
        if held is not None and segment.held is None:  # release where the gripper is
            world.set_config(segment.path[0])
            world.carry(held, carried)
        if segment.held != held:
            carried = () if segment.held is None else riders_of(resting, segment.held.name)
        held = segment.held
        yield Frame(segment.path[0], held, carried), None
        for a, b in itertools.pairwise(segment.path):
            delta = deltas(a, b, wrapped)
            n = max(1, math.ceil(max((abs(d) for d in delta), default=0.0) / step))
            for s in range(1, n + 1):
                yield Frame(tuple(lerp(a, delta, s / n, wrapped)), held, carried), (a, b, s, n)
