"""The stability part of ``stamp validate``: what the robot builds must stand.

For a scene with a :class:`common.scene.Stability` check, every refined edge that releases an
object is checked in each child's state: every free movable box of the state is run for the
check's duration of gravity among the scene's fixed boxes (:func:`workers.stability.simulate`),
and none may move more than the check's tolerance. Everything is simulated, not only what
touches the released body, so that a plank let go of above its support falls onto it (and onto
the table if nothing is there). Hidden objects (flag ``hidden:<name>`` true: a placeholder pose)
are left out. Only boxes take part: other shapes are neither simulated nor supports. Equal
states are simulated once per file.
"""

from __future__ import annotations

from collections.abc import Mapping

from common.concrete_state import ConcreteState
from common.policy_file import PolicyEdge, PolicyNode
from common.scene import Box, Scene
from workers.stability import BoxBody, simulate

Cache = dict[tuple, list[tuple[str, float]]]
"""Moves found per simulated group (its bodies' canonical poses), shared by one file's edges."""


def released(node: PolicyNode, edge: PolicyEdge) -> str | None:
    """The object ``edge``'s trajectory ends having let go of, if any."""
    held = node.state.held.name if node.state is not None and node.state.held else None
    last = None
    for segment in edge.segments:
        if held is not None and segment.held is None:
            last = held
        held = segment.held.name if segment.held is not None else None
    return last if held is None else None


def bodies(scene: Scene, state: ConcreteState) -> tuple[list[BoxBody], list[BoxBody]]:
    """The free movable boxes of ``state`` that are not hidden, and the scene's fixed boxes."""
    shapes = {b.name: b.shape for b in scene.bodies}
    free = [BoxBody(name, shapes[name], pose) for name, pose in state.objects
            if isinstance(shapes.get(name), Box) and state.flag(f"hidden:{name}") is not True]
    supports = [BoxBody(b.name, b.shape, b.pose) for b in scene.bodies
                if not b.movable and isinstance(b.shape, Box)]
    return free, supports


def stability_errors(scene: Scene, node: PolicyNode, edge: PolicyEdge,
                     children: Mapping[int, PolicyNode], cache: Cache) -> list[str]:
    """Errors of ``edge`` (refined, from ``node``'s state): the bodies of its children's states
    that do not stand after its release."""
    check = scene.stability
    name = released(node, edge)
    if check is None or name is None:
        return []
    errors = []
    for outcome in edge.outcomes:
        child = children[outcome.child]
        if child.state is None:
            continue
        planks, supports = bodies(scene, child.state)
        if not planks:
            continue
        key = (check, tuple((b.name, b.pose.canonical_key()) for b in planks),
               tuple(b.name for b in supports))
        if key not in cache:
            settling = simulate(planks, supports, duration=check.duration_s)
            cache[key] = [(m.name, m.displacement) for m in settling.planks
                          if m.displacement > check.tolerance_m]
        errors += [f"outcome {outcome.name}: child n{child.id}: {body} moves "
                   f"{moved * 1000:.1f} mm in {check.duration_s:g} s of gravity after "
                   f"{name} is released (more than {check.tolerance_m * 1000:g} mm: the "
                   "structure does not stand)" for body, moved in cache[key]]
    return errors
