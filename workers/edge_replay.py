"""Replay one refined edge of a policy file from its node's state: the checks of
``stamp validate`` (:mod:`workers.validate`, whose docstring states them) that depend on one edge.

An edge's check needs only its node's state, the edge and its children, so edges are checked
independently (:mod:`workers.replay_pool` spreads them over processes). The module imports no
PyBullet itself: it works on a :class:`~workers.replay.ReplayWorld` it is given.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from common.concrete_state import ConcreteState, HeldObject, Pose, riders_of
from common.policy_file import PolicyEdge, PolicyNode
from common.scene import RobotSpec
from common.straight_motion import deltas, lerp

if TYPE_CHECKING:
    from workers.replay import ReplayWorld

MAX_JOINT_STEP = 0.01
"""Largest step (rad) of a joint or yaw coordinate between two replayed states."""
MAX_TRANSLATION_STEP = 0.005
"""Largest step (m) of a base translation coordinate between two replayed states."""
CONFIG_TOL = 1e-6
"""Largest gap (max-norm) between configurations that must coincide."""
ATTACH_POSITION_TOL = 1e-3
"""Metres an object may be from where the gripper has it (grasp, release, child states)."""
ATTACH_ANGLE_TOL = 1e-2
"""Radians an object may be rotated from where the gripper has it."""
HIDDEN_FLAG = "hidden:{name}"
"""Flag of an object whose pose is not known yet (see the module docstring: revealed objects)."""


def _pose_gap(a: Pose, b: Pose) -> tuple[float, float]:
    """(distance m, rotation angle rad) between two poses. Written here rather than taken from
    ``workers.ik.pose_error``: the validator shares no code with the refiners' stack."""
    dp = math.dist(a.position, b.position)
    dot = abs(sum(x * y for x, y in zip(a.orientation, b.orientation)))
    norm = math.sqrt(sum(x * x for x in a.orientation) * sum(x * x for x in b.orientation))
    return dp, 2.0 * math.acos(min(1.0, dot / norm)) if norm > 0 else math.pi


def _poses_agree(a: Pose, b: Pose) -> bool:
    dp, da = _pose_gap(a, b)
    return dp <= ATTACH_POSITION_TOL and da <= ATTACH_ANGLE_TOL


def _same_held(a: HeldObject | None, b: HeldObject | None) -> bool:
    if a is None or b is None:
        return a is b
    return a.name == b.name and _poses_agree(a.grasp, b.grasp)


def _gap(a: Sequence[float], b: Sequence[float]) -> float:
    if len(a) != len(b):
        return math.inf
    return max((abs(x - y) for x, y in zip(a, b)), default=0.0)


def replay_steps(spec: RobotSpec) -> tuple[float, ...]:
    """The largest step of each configuration coordinate between two replayed states."""
    base = ([MAX_TRANSLATION_STEP] * (spec.base_dims - 1) + [MAX_JOINT_STEP]
            if spec.base_dims else [])
    return tuple(base) + (MAX_JOINT_STEP,) * len(spec.active_joints)


def substeps(a: Sequence[float], b: Sequence[float], steps: Sequence[float],
             wrapped: Sequence[int] = ()) -> int:
    """Into how many steps the straight motion from ``a`` to ``b`` is cut (at least 1)."""
    return max(1, math.ceil(max(
        (abs(d) / s for d, s in zip(deltas(a, b, wrapped), steps)), default=0.0) - 1e-9))


class EdgeReplay:
    """Replays one edge from its node's state; collects its errors."""

    def __init__(self, world: ReplayWorld, deadline: float, wrapped: Sequence[int] = ()
                 ) -> None:
        self.world = world
        self.steps = replay_steps(world.scene.robot)
        self.deadline = deadline
        self.spec = world.scene.robot
        self.wrapped = tuple(wrapped)
        self.movable = frozenset(world.scene.movable_names)
        self.bodies = frozenset(b.name for b in world.scene.bodies)

    def run(self, state: ConcreteState, edge: PolicyEdge, children: dict[int, PolicyNode]
            ) -> list[str]:
        world = self.world
        unknown = self._body_errors(state)
        if unknown:
            return [f"the node's state: {e}" for e in unknown]
        errors = self._resting_errors(state)
        if errors:
            return [f"the node's state: {e}" for e in errors]
        world.load_state(state)
        self.resting = dict(state.resting)
        carried = state.carried()
        riding = {name for name, _ in carried}
        free = dict(state.objects)
        for body in world.scene.bodies:
            if body.movable and body.name not in free and body.name not in riding and (
                state.held is None or state.held.name != body.name
            ):
                free[body.name] = body.pose
        hidden = {n for n in free if state.flag(HIDDEN_FLAG.format(name=n)) is True}
        hidden -= {s.held.name for s in edge.segments if s.held is not None}
        held = state.held
        q_prev = self.spec.vector_from_config(state.robot)
        for k, segment in enumerate(edge.segments):
            where = f"segment {k}"
            first = segment.path[0]
            gap = _gap(first, q_prev)
            if gap > CONFIG_TOL:
                before = "the node's configuration" if k == 0 else f"the end of segment {k - 1}"
                return [f"{where} starts {gap:.4g} away from {before} (a gap in the trajectory)"]
            world.set_config(first)
            if not _same_held(held, segment.held):
                error = self._attachment(held, segment.held, free, where, carried)
                if error:
                    return [error]
                carried = (() if segment.held is None
                           else riders_of(self.resting, segment.held.name))
            held = segment.held
            error = self._limits(segment.path, where) or self._replay(segment.path, held, where,
                                                                      carried)
            if error:
                return [error]
            q_prev = segment.path[-1]
        if held is not None:
            world.set_config(q_prev)
        errors = []
        for o in edge.outcomes:
            child = children[o.child]
            if child.state is None:
                errors.append(f"outcome {o.name}: child n{child.id} of a refined edge has no "
                              "concrete state")
                continue
            q_end = q_prev
            if o.segments:
                error = self._outcome_motion(o.segments, q_prev, held, carried)
                if error:
                    errors.append(f"outcome {o.name}: {error}")
                    continue
                q_end = o.segments[-1].path[-1]
            errors += [f"outcome {o.name}: child n{child.id}: {e}"
                       for e in self._child(child.state, q_end, held, free, hidden, carried)]
            if o.segments:  # the next outcome starts where the trajectory ended
                world.set_config(q_prev)
                if held is not None:
                    world.carry(held, carried)
        return errors

    def _limits(self, path, where: str) -> str | None:
        """Why a waypoint of ``path`` is of the wrong size or outside the limits, or ``None``."""
        limits = self.world.joint_limits
        for i, q in enumerate(path):
            if len(q) != len(limits):
                return f"{where} waypoint {i} has {len(q)} coordinates, the robot {len(limits)}"
            bad = [j for j, (v, (lo, hi)) in enumerate(zip(q, limits))
                   if not lo - 1e-9 <= v <= hi + 1e-9]
            if bad:
                return f"{where} waypoint {i} is outside the limits of coordinate {bad[0]}"
        return None

    def _outcome_motion(self, segments, q_start, held: HeldObject | None,
                        carried=()) -> str | None:
        """Replay the motion only one outcome makes (a drift) from the trajectory's end
        ``q_start``, the attachment unchanged; why it is not valid, or ``None``."""
        q_prev = q_start
        for k, segment in enumerate(segments):
            where = f"motion segment {k}"
            gap = _gap(segment.path[0], q_prev)
            if gap > CONFIG_TOL:
                return (f"{where} starts {gap:.4g} away from the end of the trajectory"
                        if k == 0 else f"{where} starts {gap:.4g} away from where the last ended")
            if not _same_held(held, segment.held):
                return f"{where} changes what the gripper holds (an outcome's motion cannot)"
            error = self._limits(segment.path, where) or self._replay(segment.path, held, where,
                                                                      carried)
            if error:
                return error
            q_prev = segment.path[-1]
        return None

    def _attachment(self, held, new, free, where, carried=()) -> str | None:
        world = self.world
        if held is not None and new is not None:
            return (f"{where} holds {new.name} with another grasp than the previous segment's "
                    f"{held.name} (no release in between)")
        if held is not None:  # release: the object, and what rides on it, stays where it is
            free[held.name] = world.held_pose(held)
            world.place(held.name, free[held.name])
            for name, rel in carried:
                free[name] = free[held.name].compose(rel)
                world.place(name, free[name])
            return None
        assert new is not None
        if new.name not in self.movable:
            return f"{where} holds {new.name}, which is not a movable body of the scene"
        if new.name not in free:
            return f"{where} grasps {new.name}, which is not free"
        dp, da = _pose_gap(free.pop(new.name), world.held_pose(new))
        if dp > ATTACH_POSITION_TOL or da > ATTACH_ANGLE_TOL:
            return (f"{where} grasps {new.name} {dp * 1000:.1f} mm / {da:.3f} rad away from "
                    "where the object is")
        for name, _ in riders_of(self.resting, new.name):  # they ride along from here
            free.pop(name, None)
        return None

    def _replay(self, path, held: HeldObject | None, where: str, carried=()) -> str | None:
        world = self.world
        wrapped = self.wrapped
        for i, (a, b) in enumerate(zip(path, path[1:] or path)):
            n = substeps(a, b, self.steps, wrapped)
            delta = deltas(a, b, wrapped)
            for s in range(0 if i == 0 else 1, n + 1):
                if time.monotonic() > self.deadline:
                    return "validation ran out of time"
                t = s / n
                q = lerp(a, delta, t, wrapped)
                world.set_config(q)
                if held is not None:
                    world.carry(held, carried)
                hits = world.penetrations(held, first_only=True,
                                          carried=[name for name, _ in carried])
                if hits:
                    at = f"waypoint {i}" if s == 0 else (
                        f"waypoint {i + 1}" if s == n else
                        f"between waypoints {i} and {i + 1} (t={t:.3f})")
                    return f"{where}, {at}: collision: {hits[0].describe()}"
        return None

    def _body_errors(self, state: ConcreteState) -> list[str]:
        """Why ``state`` names bodies it cannot: a held or free-standing object that is not a
        movable body of the scene (a fixed one, or none at all)."""
        def why(name: str) -> str:
            return ("not a movable body of the scene" if name in self.bodies
                    else "not a body of the scene")

        errors = []
        if state.held is not None and state.held.name not in self.movable:
            errors.append(f"it holds {state.held.name}, which is {why(state.held.name)}")
        errors += [f"it gives a free pose to {name}, which is {why(name)}"
                   for name, _ in state.objects if name not in self.movable]
        return errors

    def _resting_errors(self, state: ConcreteState) -> list[str]:
        """Why ``state``'s resting objects are not where their supports put them (both free:
        the stated poses must agree with the resting pose, 1 mm / 0.01 rad)."""
        free = dict(state.objects)
        errors = []
        for name, rest in state.resting:
            if name not in self.movable:
                errors.append(f"{name} rests on {rest.on} but is not a movable body")
            elif rest.on not in self.movable:
                errors.append(f"{name} rests on {rest.on}, which is not a movable body")
            elif name in free and rest.on in free:
                dp, da = _pose_gap(free[name], free[rest.on].compose(rest.pose))
                if dp > ATTACH_POSITION_TOL or da > ATTACH_ANGLE_TOL:
                    errors.append(f"{name} rests on {rest.on} but is stated {dp * 1000:.1f} mm "
                                  f"/ {da:.3f} rad away from where its resting pose puts it")
        return errors

    def _child(self, child: ConcreteState, q_end, held, free, hidden, carried=()) -> list[str]:
        errors = self._body_errors(child) + self._resting_errors(child)
        if errors:
            return errors
        stated = dict(child.carried())
        replayed = dict(carried)
        if set(stated) != set(replayed) or any(
                not _poses_agree(stated[n], replayed[n]) for n in stated):
            errors.append(f"the objects riding on the held one ({sorted(stated)}) disagree with "
                          f"the replay ({sorted(replayed)})")
        gap = _gap(self.spec.vector_from_config(child.robot), q_end)
        if gap > CONFIG_TOL:
            errors.append(f"its configuration is {gap:.4g} away from the trajectory's end")
        if not _same_held(child.held, held):
            have = "nothing" if held is None else held.name
            errors.append(f"its held object disagrees with the replay (the gripper holds {have})")
        child_free = dict(child.objects)
        for name, pose in free.items():
            stated = child_free.get(name)
            if stated is None:
                if child.held is None or child.held.name != name:
                    errors.append(f"{name} is free after the replay but has no pose in the state")
                continue
            dp, da = _pose_gap(stated, pose)
            if name in hidden and (dp > ATTACH_POSITION_TOL or da > ATTACH_ANGLE_TOL):
                errors += self._revealed(name, stated, pose)
            elif dp > ATTACH_POSITION_TOL or da > ATTACH_ANGLE_TOL:
                errors.append(f"{name} is stated {dp * 1000:.1f} mm / {da:.3f} rad away from "
                              "where the replay leaves it")
        for name in child_free:
            if name not in free:
                errors.append(f"{name} has a free pose in the state but is held in the replay")
        return errors

    def _revealed(self, name: str, stated: Pose, replayed: Pose) -> list[str]:
        """Errors of a hidden object that a child reveals at ``stated``: it must penetrate
        nothing where the trajectory leaves the world."""
        world = self.world
        world.place(name, stated)
        hits = world.body_penetrations(name)
        world.place(name, replayed)
        return [f"{name} is revealed in collision: {hits[0].describe()}"] if hits else []



