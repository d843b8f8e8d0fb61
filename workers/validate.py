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
- **attachments**: states hold and place movable bodies of the scene only; the held object
  moves with the gripper (it is placed at ``ee * grasp`` at every
  state); a grasp between segments finds the object where the gripper is
  (:data:`ATTACH_POSITION_TOL`, :data:`ATTACH_ANGLE_TOL`); a release leaves it there; every child
  state's held object and free object poses agree with the replay, except for **revealed**
  objects: an object whose flag ``hidden:<name>`` is true in the node's state (its pose there is a
  placeholder: where it is, is not known yet) and that the edge never holds may have another pose
  in a child (an outcome that observes it, e.g. a drawer found to hold a can); the replay then
  puts it there and checks that it penetrates nothing (scene bodies, the robot at the
  trajectory's end, the held object);
- **resources** (a UAV's battery, :mod:`workers.resource_check`): every edge uses what its
  motions use, no level goes below 0, and every child states the level the replay leaves;
- **stability** (a structure of planks, :mod:`workers.stability_check`): when the scene asks for
  it, after every release the boxes resting on or under the released one stand through a second
  of gravity (none moves more than the tolerance, 5 mm);
- **goal leaves**: a leaf marked ``goal`` has a concrete state meeting the file's goal conditions
  and, when the file gives its abstract atoms, holds the goal atoms.

The constants named here are in :mod:`workers.edge_replay`, which replays the edges. An edge's
check depends only on its node's state and the edge, so each edge is replayed once even when many
RTL paths (of a DAG) share it, and edges can be replayed in parallel (``jobs``) with the same
result; errors name the first path (depth first, file order) through the node. ``covered_probability`` is the total probability of the RTL paths whose
every edge is refined and valid and whose leaf is a valid goal leaf; ``paths_checked`` counts the
RTL paths whose every edge is refined (and so was replayed). The file is ``valid`` when nothing
is in error; unrefined parts are not errors, they only do not count as covered.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

from common.policy_file import FilePath, PolicyEdge, PolicyFile, PolicyNode, read_policy
from workers.replay_pool import check_edges
from workers.resource_check import resource_errors
from workers.stability_check import stability_errors

PROBABILITY_TOL = 1e-6
"""How far from 1 an edge's outcome probabilities may sum."""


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


def validate_policy(policy: PolicyFile, *, max_time: float = math.inf, jobs: int = 1
                    ) -> ValidationReport:
    """Replay and check ``policy`` (see the module docstring) within ``max_time`` seconds, the
    edges spread over ``jobs`` processes (:func:`workers.replay_pool.check_edges`)."""
    deadline = time.monotonic() + max_time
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
    replayed = check_edges(policy, [
        n for n in sorted(first)
        if index[n].edge is not None and index[n].edge.refined and index[n].state is not None
    ], deadline=deadline, jobs=jobs)
    settled: dict = {}
    for node_id in sorted(first):
        node = index[node_id]
        edge = node.edge
        if edge is None:
            if node.leaf == "goal":
                goal_ok[node_id] = _check_goal(policy, node, lambda m, n=node_id: report(n, m))
            continue
        probabilities = [o.probability for o in edge.outcomes]
        total = math.fsum(probabilities)
        ok = True
        if any(not 0.0 < q <= 1.0 for q in probabilities):
            report(node_id, f"outcome probabilities {probabilities} are not all in (0, 1]", edge)
            ok = False
        elif abs(total - 1.0) > PROBABILITY_TOL:
            report(node_id, f"outcome probabilities {probabilities} sum to {total:.6g}, not 1",
                   edge)
            ok = False
        names = [o.name for o in edge.outcomes]
        if len(set(names)) != len(names):
            report(node_id, f"outcome names {names} are not unique", edge)
            ok = False
        if edge.refined and node.state is None:
            report(node_id, "a refined edge at a node without a concrete state", edge)
            ok = False
        for message in replayed.get(node_id, ()):
            report(node_id, message, edge)
            ok = False
        if edge.refined and node.state is not None and policy.scene.resources:
            children = {o.child: index[o.child] for o in edge.outcomes}
            for message in resource_errors(policy.scene, node, edge, children):
                report(node_id, message, edge)
                ok = False
        if edge.refined and node.state is not None and policy.scene.stability is not None:
            children = {o.child: index[o.child] for o in edge.outcomes}
            for message in stability_errors(policy.scene, node, edge, children, settled):
                report(node_id, message, edge)
                ok = False
        edge_ok[node_id] = ok and edge.refined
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


def validate_file(path: str | Path, *, max_time: float = math.inf, jobs: int = 1
                  ) -> ValidationReport:
    """Read (``PolicyFormatError`` if malformed) and validate a policy file."""
    return validate_policy(read_policy(path), max_time=max_time, jobs=jobs)
