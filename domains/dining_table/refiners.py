"""The dining-table refiners (the geometric side; loaded by workers only).

``make_refiners(world, params)`` is registered in the ``stamp.refiners`` group as
``dining_table``. Every action is the manipulation toolkit's:

- **drive(from, to)**: ``workers.manip.drive``: the arm tucked (with the item in the hand, if
  any), the base driven to the place's base pose (``scene.PLACES``);
- **carry(from, to, n)**, **carry3**, **carry4**: the same drive with the arm kept as it holds
  the tray (the items on it ride along, collision-checked with it). A loaded carry's
  ``fell_...`` outcomes flag the fallen items ``broken:<item>``; nothing more happens to them
  (the abstract state is a dead end), so they are left where the tray has them;
- **pick(item, counter)**, **take-from-tray(item, n, m)**, **pick-tray(place)**: the toolkit's
  pick (box grasps for plates and the tray, cylinder grasps for glasses); an item picked off the
  tray rests on it no more, and what rests on a picked tray rides along;
- **put-on-tray(item, n, m)**: the toolkit's place at the tray's free slots in their order
  (``scene.TRAY_SLOTS``), the item resting on the tray from then on;
- **set(item)**: the toolkit's place at the item's setting;
- **place-tray(place)**: the toolkit's place of the tray at its spot on the counter or the table,
  turned as the base is there (so the arm puts it down as it picked it up).

There are no open predicates: a candidate that fails is a failure without facts.
"""

from __future__ import annotations

import itertools
import random
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, replace
from typing import Any

from common.concrete_state import ConcreteState, Pose
from common.pick_place import PickPlaceParams, Region
from common.refinement import ActionConcretization, ActionRef, Segment
from common.scene import Shape, yaw_quaternion
from domains.dining_table.scene import (
    BROKEN_FLAG,
    PLACES,
    TRAY_SLOTS,
    Layout,
    item_on_tray,
)
from workers.concretize import Failure
from workers.manip import pick_place
from workers.manip.arm import Arm
from workers.manip.drive import drive
from workers.manip.pick_place import toolkit_action, toolkit_candidates
from workers.manip.placements import target_placements
from workers.refiner import ActionRefiner, Outcomes, RefineContext, concretization
from workers.world import World

PLACE_CLEARANCE = 0.002
"""Metres above its surface an item or the tray is released at."""
TRIES_PER_TARGET = 3
"""Placements aimed at one target (a tray slot) before the next is tried."""
DRIVE_TRIES = 4
"""Drives planned (each with its own seed) before a drive or carry gives up."""


@dataclass(frozen=True, eq=False)
class _Setting:
    arm: Arm
    layout: Layout
    library: Mapping[str, ActionRefiner]


def tray_target(layout: Layout, place: str) -> Pose:
    """The tray's pose on ``place``, turned as the base is there (half a turn at the table)."""
    pose = layout.tray_pose(place)
    return Pose(pose.position, yaw_quaternion(PLACES[place][2]))


def _toolkit(setting: _Setting, inner: ActionRef, state: ConcreteState, action: ActionRef,
             expected: Outcomes, ctx: RefineContext) -> Iterator[ActionConcretization | Failure]:
    """The toolkit's candidates for ``inner``, as concretizations of ``action``."""
    for c in toolkit_candidates(setting.library[inner.schema], inner, state, ctx):
        if isinstance(c, Failure):
            yield c
            continue
        yield concretization(action, c.values, c.segments, {"ok": c.outcome("ok").state},
                             expected)


def _drive(setting: _Setting, state: ConcreteState, action: ActionRef, expected: Outcomes,
           ctx: RefineContext) -> Iterator[ActionConcretization | Failure]:
    """drive and carry (module docstring)."""
    arm = setting.arm
    goal = PLACES[action.args[1]]
    loaded = action.schema != "drive"
    tuck = {"tuck": arm.vector(state)[3:]} if loaded else {}
    rng = random.Random(ctx.seed)
    for _ in range(DRIVE_TRIES):
        if ctx.expired():
            return
        path = drive(arm, state, goal, rng, ctx, **tuck)
        if isinstance(path, str):
            yield Failure((), path)
            continue
        arrived = replace(state, robot=arm.config(path[-1]))
        successors = {}
        for outcome in expected:
            # ``fell_glass1_plate2``: item names have no underscore (``scene.ITEMS``).
            fallen = [] if outcome.name == "ok" else outcome.name[len("fell_"):].split("_")
            flags = dict(arrived.flags) | {BROKEN_FLAG.format(item=i): True for i in fallen}
            successors[outcome.name] = replace(arrived, flags=tuple(flags.items()))
        yield concretization(action, (), (Segment(tuple(path), state.held),), successors,
                             expected)


def make_refiners(world: World, params: Mapping[str, Any]) -> dict[str, ActionRefiner]:
    """The refiners of every dining-table action for ``world`` (see the module docstring)."""
    layout = Layout.from_plain(params["layout"])
    unused = Region("unused", (0.0, 0.0), (0.0, 0.0), 0.0)
    pp_params = PickPlaceParams(regions=(unused,), default_region="unused",
                                approach_distance=0.06, lift_height=0.06,
                                place_clearance=PLACE_CLEARANCE)

    def placements(action: ActionRef, state: ConcreteState, shape: Shape,
                   rng: random.Random) -> Iterator[Pose]:
        obj, target, _ = action.args
        if target == "tray_slots":
            tray = state.object_pose("tray")
            streams = [target_placements(tray.compose(item_on_tray(obj, k)), rng,
                                         clearance=PLACE_CLEARANCE)
                       for k in range(len(TRAY_SLOTS))]
            return itertools.chain.from_iterable(
                itertools.islice(stream, TRIES_PER_TARGET) for stream in streams)
        pose = layout.setting_pose(obj) if target == "setting" else tray_target(layout, target)
        return target_placements(pose, rng, clearance=PLACE_CLEARANCE)

    library = pick_place.make_refiners(
        world, pp_params.to_plain(), placements=placements,
        rests_on=lambda action: "tray" if action.args[1] == "tray_slots" else None)
    setting = _Setting(Arm.of(world), layout, library)

    def toolkit(schema: str, obj_of, target_of=lambda action: ""):
        def generate(state, action, outcomes, ctx):
            inner = toolkit_action(schema, obj_of(action), target_of(action))
            return _toolkit(setting, inner, state, action, outcomes, ctx)
        return generate

    first = lambda action: action.args[0]  # noqa: E731
    refiners = {
        "pick": toolkit("pick", first),
        "take-from-tray": toolkit("pick", first),
        "pick-tray": toolkit("pick", lambda action: "tray"),
        "put-on-tray": toolkit("place", first, lambda action: "tray_slots"),
        "set": toolkit("place", first, lambda action: "setting"),
        "place-tray": toolkit("place", lambda action: "tray", first),
    }
    moves = {name: (lambda state, action, outcomes, ctx:
                    _drive(setting, state, action, outcomes, ctx))
             for name in ("drive", "carry", "carry3", "carry4")}
    return {name: ActionRefiner(name, fn) for name, fn in (refiners | moves).items()}
