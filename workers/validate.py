"""Validate a policy file by replaying it: ``stamp validate``.

:func:`validate_policy` replays every refined edge of the file in a fresh PyBullet world built
from the file alone (:mod:`workers.replay`, not the refiners' code) and checks:

- **probabilities**: the outcome probabilities of every edge are in (0, 1] and sum to 1;
- **continuity**: an edge's trajectory starts at its node's configuration, each segment starts
  where the previous one ended, and every outcome's child state starts where the trajectory ends
  (max-norm gap at most :data:`CONFIG_TOL`); waypoints are within the joint limits;
- **collision-freedom at fine resolution**: every straight motion between waypoints is replayed in
  steps of at most :data:`MAX_JOINT_STEP` (0.01 rad per joint and yaw; :data:`MAX_TRANSLATION_STEP`
  per base translation coordinate) and every state checked, the held object included;
- **attachments**: the held object moves with the gripper (it is placed at ``ee * grasp`` at every
  state); a grasp between segments finds the object where the gripper is
  (:data:`ATTACH_POSITION_TOL`, :data:`ATTACH_ANGLE_TOL`); a release leaves it there; every child
  state's held object and free object poses agree with the replay, except for **revealed**
  objects: an object whose flag ``hidden:<name>`` is true in the node's state (its pose there is a
  placeholder: where it is, is not known yet) and that the edge never holds may have another pose
  in a child (an outcome that observes it, e.g. a drawer found to hold a can); the replay then
  puts it there and checks that it penetrates nothing (scene bodies, the robot at the
  trajectory's end, the held object);
- **goal leaves**: a leaf marked ``goal`` has a concrete state meeting the file's goal conditions
  and, when the file gives its abstract atoms, holds the goal atoms.

An edge's check depends only on its node's state and the edge, so each edge is replayed once
even when many RTL paths (of a DAG) share it; errors name the first path (depth first, file
order) through the node. ``covered_probability`` is the total probability of the RTL paths whose
every edge is refined and valid and whose leaf is a valid goal leaf; ``paths_checked`` counts the
RTL paths whose every edge is refined (and so was replayed). The file is ``valid`` when nothing
is in error; unrefined parts are not errors, they only do not count as covered.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from common.concrete_state import ConcreteState, HeldObject, Pose
from common.policy_file import FilePath, PolicyEdge, PolicyFile, PolicyNode, read_policy
from workers.replay import ReplayWorld, load_replay_world

log = logging.getLogger(__name__)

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
PROBABILITY_TOL = 1e-6
"""How far from 1 an edge's outcome probabilities may sum."""
HIDDEN_FLAG = "hidden:{name}"
"""Flag of an object whose pose is not known yet (see the module docstring: revealed objects)."""


@dataclass(frozen=True)
class ValidationReport:
    """What ``stamp validate`` prints (see the module docstring)."""

    valid: bool
    covered_probability: float
    paths_checked: int
    errors: tuple[str, ...]

    def to_plain(self) -> dict:
        return {
            "valid": self.valid,
            "covered_probability": self.covered_probability,
            "paths_checked": self.paths_checked,
            "errors": list(self.errors),
        }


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


class _EdgeReplay:
    """Replays one edge from its node's state; collects its errors."""

    def __init__(self, world: ReplayWorld, steps: tuple[float, ...], deadline: float) -> None:
        self.world = world
        self.steps = steps
        self.deadline = deadline
        self.spec = world.scene.robot

    def run(self, state: ConcreteState, edge: PolicyEdge, children: dict[int, PolicyNode]
            ) -> list[str]:
        world = self.world
        world.load_state(state)
        free = dict(state.objects)
        movable = set(world.scene.movable_names)
        for body in world.scene.bodies:
            if body.movable and body.name not in free and (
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
                error = self._attachment(held, segment.held, free, movable, where)
                if error:
                    return [error]
            held = segment.held
            for i, q in enumerate(segment.path):
                bad = [
                    j for j, (v, (lo, hi)) in enumerate(zip(q, world.joint_limits))
                    if not lo - 1e-9 <= v <= hi + 1e-9
                ]
                if len(q) != len(world.joint_limits):
                    dims = len(world.joint_limits)
                    return [f"{where} waypoint {i} has {len(q)} coordinates, the robot {dims}"]
                if bad:
                    return [f"{where} waypoint {i} is outside the limits of coordinate {bad[0]}"]
            error = self._replay(segment.path, held, where)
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
            errors += [f"outcome {o.name}: child n{child.id}: {e}"
                       for e in self._child(child.state, q_prev, held, free, hidden)]
        return errors

    def _attachment(self, held, new, free, movable, where) -> str | None:
        world = self.world
        if held is not None and new is not None:
            return (f"{where} holds {new.name} with another grasp than the previous segment's "
                    f"{held.name} (no release in between)")
        if held is not None:  # release: the object stays where the gripper had it
            free[held.name] = world.held_pose(held)
            world.place(held.name, free[held.name])
            return None
        assert new is not None
        if new.name not in movable:
            return f"{where} holds {new.name}, which is not a movable body of the scene"
        if new.name not in free:
            return f"{where} grasps {new.name}, which is not free"
        dp, da = _pose_gap(free.pop(new.name), world.held_pose(new))
        if dp > ATTACH_POSITION_TOL or da > ATTACH_ANGLE_TOL:
            return (f"{where} grasps {new.name} {dp * 1000:.1f} mm / {da:.3f} rad away from "
                    "where the object is")
        return None

    def _replay(self, path, held: HeldObject | None, where: str) -> str | None:
        world = self.world
        for i, (a, b) in enumerate(zip(path, path[1:] or path)):
            n = max(1, math.ceil(max(
                (abs(y - x) / s for x, y, s in zip(a, b, self.steps)), default=0.0) - 1e-9))
            for s in range(0 if i == 0 else 1, n + 1):
                if time.perf_counter() > self.deadline:
                    return "validation ran out of time"
                t = s / n
                q = [x + (y - x) * t for x, y in zip(a, b)]
                world.set_config(q)
                if held is not None:
                    world.place(held.name, world.held_pose(held))
                hits = world.penetrations(held, first_only=True)
                if hits:
                    at = f"waypoint {i}" if s == 0 else (
                        f"waypoint {i + 1}" if s == n else
                        f"between waypoints {i} and {i + 1} (t={t:.3f})")
                    return f"{where}, {at}: collision: {hits[0].describe()}"
        return None

    def _child(self, child: ConcreteState, q_end, held, free, hidden) -> list[str]:
        errors = []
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


def _first_paths(policy: PolicyFile) -> dict[int, FilePath]:
    """The first RTL-path prefix (depth first, file order) reaching each reachable node."""
    index = policy.index
    first: dict[int, FilePath] = {}
    stack = [FilePath((policy.root,), (), 1.0)]
    while stack:
        prefix = stack.pop()
        node_id = prefix.nodes[-1]
        if node_id in first:
            continue
        first[node_id] = prefix
        edge = index[node_id].edge
        for o in reversed(edge.outcomes if edge else ()):
            if o.child not in first:
                stack.append(FilePath(prefix.nodes + (o.child,), prefix.outcomes + (o.name,),
                                      prefix.probability * o.probability))
    return first


def _bottom_up(policy: PolicyFile, reachable: set[int]) -> list[int]:
    """Reachable node ids, children before parents."""
    index = policy.index
    order: list[int] = []
    seen: set[int] = set()
    for start in sorted(reachable):
        stack = [(start, False)]
        while stack:
            node_id, expanded = stack.pop()
            if expanded:
                order.append(node_id)
                continue
            if node_id in seen:
                continue
            seen.add(node_id)
            stack.append((node_id, True))
            edge = index[node_id].edge
            for o in edge.outcomes if edge else ():
                if o.child not in seen:
                    stack.append((o.child, False))
    return order


def validate_policy(policy: PolicyFile, *, max_time: float = math.inf) -> ValidationReport:
    """Replay and check ``policy`` (see the module docstring) within ``max_time`` seconds."""
    deadline = time.perf_counter() + max_time
    index = policy.index
    first = _first_paths(policy)
    errors: list[str] = []
    edge_ok: dict[int, bool] = {}
    goal_ok: dict[int, bool] = {}

    def report(node_id: int, message: str, edge: PolicyEdge | None = None) -> None:
        what = f"node n{node_id}" + (f", edge {edge.action.name}" if edge else "")
        errors.append(f"path {first[node_id].label()}: {what}: {message}")

    root = index[policy.root]
    if root.state is None:
        errors.append(f"path n{policy.root}: node n{policy.root}: the root has no concrete state")
    spec = policy.scene.robot
    steps = tuple(
        [MAX_TRANSLATION_STEP] * (spec.base_dims - 1) + [MAX_JOINT_STEP]
        if spec.base_dims else []
    ) + (MAX_JOINT_STEP,) * len(spec.active_joints)
    world = load_replay_world(policy.scene)
    try:
        replay = _EdgeReplay(world, steps, deadline)
        for node_id in sorted(first):
            node = index[node_id]
            edge = node.edge
            if edge is None:
                if node.leaf == "goal":
                    goal_ok[node_id] = _check_goal(
                        policy, node, lambda m, n=node_id: report(n, m)
                    )
                continue
            probabilities = [o.probability for o in edge.outcomes]
            total = math.fsum(probabilities)
            ok = True
            if any(not 0.0 < q <= 1.0 for q in probabilities) or abs(total - 1.0) > PROBABILITY_TOL:
                report(node_id, f"outcome probabilities {probabilities} sum to {total:.6g}, not 1",
                       edge)
                ok = False
            names = [o.name for o in edge.outcomes]
            if len(set(names)) != len(names):
                report(node_id, f"outcome names {names} are not unique", edge)
                ok = False
            if edge.refined:
                if node.state is None:
                    report(node_id, "a refined edge at a node without a concrete state", edge)
                    ok = False
                else:
                    children = {o.child: index[o.child] for o in edge.outcomes}
                    for message in replay.run(node.state, edge, children):
                        report(node_id, message, edge)
                        ok = False
            edge_ok[node_id] = ok and edge.refined
    finally:
        world.close()
    covered: dict[int, float] = {}
    checked: dict[int, int] = {}
    for node_id in _bottom_up(policy, set(first)):
        node = index[node_id]
        if node.edge is None:
            covered[node_id] = 1.0 if goal_ok.get(node_id) else 0.0
            checked[node_id] = 1
            continue
        outcomes = node.edge.outcomes
        refined = node.edge.refined
        checked[node_id] = sum(checked[o.child] for o in outcomes) if refined else 0
        covered[node_id] = (
            math.fsum(o.probability * covered[o.child] for o in outcomes)
            if edge_ok.get(node_id) else 0.0
        )
    return ValidationReport(
        valid=not errors,
        covered_probability=covered.get(policy.root, 0.0),
        paths_checked=checked.get(policy.root, 0),
        errors=tuple(errors),
    )


def _check_goal(policy: PolicyFile, node: PolicyNode, report) -> bool:
    """Check a goal leaf (errors through ``report``); whether it counts as covered.

    A leaf below an unrefined edge has no concrete state yet: not covered, and not an error (a
    refined edge whose child lacks a state is reported by the edge's replay).
    """
    ok = True
    if node.atoms is not None:
        missing = [a for a in policy.goal.atoms if a not in set(node.atoms)]
        if missing:
            report(f"goal leaf lacks the goal atoms {missing}")
            ok = False
    if node.state is None:
        return False
    for condition in policy.goal.conditions:
        if not condition.holds(node.state):
            report(f"goal leaf does not satisfy the goal condition: {condition.describe()}")
            ok = False
    return ok


def validate_file(path: str | Path, *, max_time: float = math.inf) -> ValidationReport:
    """Read (``PolicyFormatError`` if malformed) and validate a policy file."""
    return validate_policy(read_policy(path), max_time=max_time)
