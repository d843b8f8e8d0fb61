"""The resource part of ``stamp validate``: what an edge uses of each of the scene's resources
(a UAV's battery, :class:`common.scene.Resource`), checked from the file alone.

For every refined edge and every resource, the level in the node's state must be a number; the
trajectory, then each outcome's own motion, uses what :meth:`~common.scene.Resource.used` says;
the level must never go below 0 (it only falls during a motion, so checking at the end of each
piece is checking all along it); and every child's stated level must be what the replay leaves:
the capacity after an action that refills, the node's level less what was used otherwise
(within :data:`RESOURCE_TOL`).
"""

from __future__ import annotations

from common.policy_file import PolicyEdge, PolicyNode
from common.scene import Resource, Scene

RESOURCE_TOL = 1e-3
"""How far (in the resource's units) a stated level may be from the replayed one."""


def _level(state, resource: Resource) -> float | None:
    value = state.flag(resource.flag)
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else None


def resource_errors(scene: Scene, node: PolicyNode, edge: PolicyEdge,
                    children: dict[int, PolicyNode]) -> list[str]:
    """Errors of ``edge`` (refined, from ``node``'s state) for every resource of ``scene``."""
    errors: list[str] = []
    robot = scene.robot
    trajectory = [q for segment in edge.segments for q in segment.path]
    for r in scene.resources:
        level = _level(node.state, r)
        if level is None:
            errors.append(f"the node's state has no {r.flag} level")
            continue
        if level > r.capacity + RESOURCE_TOL:
            errors.append(f"{r.flag} {level:.6g} is above the capacity {r.capacity:.6g}")
        after = level - r.used(robot, trajectory)
        if after < -RESOURCE_TOL:
            errors.append(f"{r.flag} runs out along the trajectory ({level:.6g} at the start, "
                          f"{after:.6g} at the end)")
            continue
        for o in edge.outcomes:
            end = after - r.used(robot, [q for segment in o.segments for q in segment.path])
            if end < -RESOURCE_TOL:
                errors.append(f"outcome {o.name}: {r.flag} runs out along its motion "
                              f"({end:.6g} at the end)")
                continue
            expected = r.capacity if edge.action.schema in r.refill else end
            child = children[o.child]
            if child.state is None:
                continue  # the replay reports a refined edge's child without a state
            stated = _level(child.state, r)
            if stated is None or abs(stated - expected) > RESOURCE_TOL:
                errors.append(f"outcome {o.name}: child n{child.id}: {r.flag} is stated "
                              f"{'missing' if stated is None else f'{stated:.6g}'}, the replay "
                              f"leaves {expected:.6g}")
    return errors
