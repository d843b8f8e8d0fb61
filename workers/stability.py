"""Does a structure of boxes stand? Run the physics on it and measure how far each box moves.

The worlds of :mod:`workers.world` are never stepped (their bodies have no meaningful mass), so a
stability check builds its own PyBullet DIRECT client for each call, loads the movable boxes
(planks) with a wood-like mass and friction and the supports (a table top, ...) as static bodies,
runs gravity for ``duration`` seconds at a fixed 240 Hz step, and disconnects. The caller's
clients are never touched, and the result depends on the inputs alone: the same inputs give the
same numbers (one fresh client, bodies created in input order, deterministic overlapping pairs).

A plank's *displacement* is the largest distance of its centre from its starting position at any
step of the run (not only at the end: a plank that slides and is stopped, or rocks and comes
back, has moved). Stricter than the final distance, which is reported too.

Friction: Bullet combines the coefficients of the two bodies of a contact by multiplying them, so
every body gets ``sqrt(friction)`` and every pair (plank on plank, plank on table) has
``friction``.

Bullet's defaults do not hold a stack of thin planks still, so a check departs from them
(measured on the Keva structures of ``domains/keva``, 24 planks of 6.4 mm, a displacement of
more than 5 mm counting as a fall):

- every box is grown by :data:`SKIN` (0.01 mm) on each side, so that boxes placed face to face
  overlap: Bullet's box-box collision finds no contact between two boxes a rounding error apart
  (on a table top at z = 0.72 m, tower-24 had 120 of its 184 contact points at the first step;
  its top planks fell for three steps and bounced back 6 mm);
- :data:`SOLVER_ITERATIONS` 150 (default 50) and :data:`CONTACT_ERP` 1 (default 0.2): with the
  defaults the solver does not carry the weight of a 24-plank column in one step, the planks sink
  a few millimetres into each other, rock, and twisted-tower-24 falls (270 mm); with 100
  iterations it still rocks by up to 3.6 mm, with 150 by 1.4 mm.

With these, every prefix of every Keva structure moves less than 1.5 mm, wherever the table is
(twisted-tower-24 on 12 random table tops: 0.7-1.2 mm; tower-24: 0.6 mm); at a 4 times finer
step they move less than 0.5 mm, at 4 times the cost. One 24-plank check takes about 0.7-1.5 s
(240 steps of one 24-body island; measured on a loaded 2-core machine).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import pybullet as p

from common.concrete_state import Pose
from common.scene import Box
from workers.world import set_contact_breaking_threshold

DENSITY = 600.0
"""kg/m³: dry wood (a Keva plank of 11.4 x 1.9 x 0.64 cm weighs 8.3 g)."""
FRICTION = 0.5
"""Coulomb friction coefficient of every contact pair (wood on wood)."""
TIMESTEP = 1.0 / 240.0
"""Seconds per physics step (Bullet's default rate)."""
DURATION = 1.0
"""Seconds of simulated time a check runs."""
TOLERANCE = 0.005
"""Metres a plank may move before it counts as not standing (:func:`settles`)."""
GRAVITY = 9.81
"""m/s², along -z of the world frame the poses are given in."""
SOLVER_ITERATIONS = 150
"""Sequential-impulse iterations per step (Bullet's default is 50)."""
CONTACT_ERP = 1.0
"""Fraction of a contact's penetration corrected per step (Bullet's default is 0.2)."""
CONTACT_BREAKING_THRESHOLD = 0.02
"""Bullet's default contact breaking threshold (m), which the physics needs to keep the contacts
of a stack from one step to the next. Bullet keeps it in one process-wide global, which the
collision worlds of :mod:`workers.world` set to 1 mm: with theirs in force, twisted-tower-24's
first 13 planks moved 89 mm instead of 0.4. A check sets this one and puts theirs back."""
SKIN = 1e-5
"""Metres every box is grown by on each side in the simulation, so that boxes placed touching
overlap (see the module docstring)."""


class BoxBody(NamedTuple):
    """A named box at a world pose: a plank (movable) or a support (static)."""

    name: str
    box: Box
    pose: Pose


@dataclass(frozen=True)
class PlankMotion:
    """How one plank moved during the run.

    ``displacement``: the largest distance (m) of its centre from its start at any step;
    ``final_displacement``: that distance at the end; ``rotation``: the largest angle (rad) its
    orientation turned from the start at any step.
    """

    name: str
    displacement: float
    final_displacement: float
    rotation: float


@dataclass(frozen=True)
class Settling:
    """What :func:`simulate` saw: one :class:`PlankMotion` per plank, in input order, after
    ``steps`` steps of ``timestep`` s."""

    planks: tuple[PlankMotion, ...]
    steps: int
    timestep: float

    def displacement(self, name: str) -> float:
        """The displacement of plank ``name`` (``KeyError`` if there is none)."""
        for motion in self.planks:
            if motion.name == name:
                return motion.displacement
        raise KeyError(name)

    def moved(self, tolerance: float = TOLERANCE) -> list[str]:
        """Names of the planks whose displacement exceeds ``tolerance`` m, in input order."""
        return [m.name for m in self.planks if m.displacement > tolerance]


def _as_box(box: Box | Sequence[float]) -> Box:
    return box if isinstance(box, Box) else Box(tuple(box))  # type: ignore[arg-type]


def _create_box(client: int, body: BoxBody, mass: float, friction: float) -> int:
    half = [h + SKIN for h in _as_box(body.box).half_extents]
    shape = p.createCollisionShape(p.GEOM_BOX, halfExtents=half, physicsClientId=client)
    bid = p.createMultiBody(baseMass=mass, baseCollisionShapeIndex=shape,
                            basePosition=list(body.pose.position),
                            baseOrientation=list(body.pose.orientation), physicsClientId=client)
    p.changeDynamics(bid, -1, lateralFriction=friction, restitution=0.0, rollingFriction=0.0,
                     spinningFriction=0.0, physicsClientId=client)
    if mass > 0:
        p.changeDynamics(bid, -1, activationState=p.ACTIVATION_STATE_DISABLE_SLEEPING,
                         physicsClientId=client)
    return bid


def _angle(q0: Sequence[float], q1: Sequence[float]) -> float:
    """Angle (rad) of the rotation between two unit quaternions."""
    dot = abs(sum(a * b for a, b in zip(q0, q1)))
    return 2.0 * math.acos(min(1.0, dot))


def simulate(
    planks: Sequence[BoxBody | tuple[str, Box, Pose]],
    supports: Sequence[BoxBody | tuple[str, Box, Pose]],
    *,
    duration: float = DURATION,
    timestep: float = TIMESTEP,
    density: float = DENSITY,
    friction: float = FRICTION,
) -> Settling:
    """Let ``planks`` (movable boxes, ``density`` kg/m³) fall under gravity for ``duration`` s
    among the static ``supports`` and report how far each moved (see the module docstring).

    Names must be unique across planks and supports; poses are world poses, z up.
    """
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration must be a positive number of seconds, not {duration!r}")
    if not (math.isfinite(timestep) and 0 < timestep <= duration):
        raise ValueError(f"timestep must be in (0, duration], not {timestep!r}")
    planks = [BoxBody(*b) for b in planks]
    supports = [BoxBody(*b) for b in supports]
    names = [b.name for b in (*planks, *supports)]
    if len(set(names)) != len(names):
        raise ValueError(f"body names must be unique, got {names}")
    client = p.connect(p.DIRECT)
    previous = set_contact_breaking_threshold(CONTACT_BREAKING_THRESHOLD, client)
    try:
        p.setPhysicsEngineParameter(fixedTimeStep=timestep, numSubSteps=0,
                                    numSolverIterations=SOLVER_ITERATIONS, contactERP=CONTACT_ERP,
                                    deterministicOverlappingPairs=1, physicsClientId=client)
        p.setGravity(0.0, 0.0, -GRAVITY, physicsClientId=client)
        body_friction = math.sqrt(friction)
        for support in supports:
            _create_box(client, support, 0.0, body_friction)
        ids = []
        for plank in planks:
            half = _as_box(plank.box).half_extents
            mass = density * 8.0 * half[0] * half[1] * half[2]
            ids.append(_create_box(client, plank, mass, body_friction))
        starts = [b.pose for b in planks]
        peak = [0.0] * len(planks)
        turn = [0.0] * len(planks)
        distance = [0.0] * len(planks)
        steps = round(duration / timestep)
        get_pose, step = p.getBasePositionAndOrientation, p.stepSimulation
        for _ in range(steps):
            step(physicsClientId=client)
            for k, bid in enumerate(ids):
                pos, orn = get_pose(bid, physicsClientId=client)
                distance[k] = math.dist(pos, starts[k].position)
                peak[k] = max(peak[k], distance[k])
                turn[k] = max(turn[k], _angle(orn, starts[k].orientation))
    finally:
        set_contact_breaking_threshold(previous, client)
        p.disconnect(physicsClientId=client)
    motions = tuple(PlankMotion(b.name, peak[k], distance[k], turn[k])
                    for k, b in enumerate(planks))
    return Settling(motions, steps, timestep)


def settles(
    planks: Sequence[BoxBody | tuple[str, Box, Pose]],
    supports: Sequence[BoxBody | tuple[str, Box, Pose]],
    *,
    tolerance: float = TOLERANCE,
    duration: float = DURATION,
    timestep: float = TIMESTEP,
    density: float = DENSITY,
    friction: float = FRICTION,
) -> list[str]:
    """The planks that do not settle: those :func:`simulate` sees move more than ``tolerance``
    m (input order). Empty when the structure stands."""
    result = simulate(planks, supports, duration=duration, timestep=timestep, density=density,
                      friction=friction)
    return result.moved(tolerance)
