"""Collision checking of robot configurations in a :class:`~workers.world.World`.

One check = set the configuration (and carry the held object along), ONE
``performCollisionDetection()``, then ``getContactPoints(bodyA=...)`` for the robot, its platform
and the held object. A contact counts as a collision when its signed distance ``contact[8]`` is
below ``-margin``: penetrations shallower than :data:`PENETRATION_MARGIN` (1 mm) are *touching*,
which is what an object resting on a table or a grasped object in the fingers does, up to Bullet's
numerical noise (~1e-5 m). What is checked is set by the world's collision filters (see
:mod:`workers.world`): robot vs obstacles, robot vs itself (minus the spec's disabled pairs),
held object vs obstacles and vs robot links other than the gripper's.

The result is exact for the configuration checked, not for the motion between two of them; motion
validity is checked at a stated resolution in :mod:`workers.motion`. A checker's
:attr:`~CollisionChecker.certify` proves many states of a motion free at once without PyBullet
(:mod:`workers.free_space`); motion checks use it for long motions, with the same answers.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import pybullet as p

from common.concrete_state import HeldObject, Pose
from workers.free_space import FreeSpaceCertificate, certificate, certify_for
from workers.motion_edges import CertifyFn
from workers.world import World, attach, make_config_setter

PENETRATION_MARGIN = 1e-3
"""Metres of penetration tolerated before two bodies are "in collision"."""


@dataclass(frozen=True)
class Contact:
    """A penetration found by :meth:`CollisionChecker.contacts`.

    Bodies are scene names (``"robot"`` for the robot and its platform); links are link names
    (``None`` for a body without a URDF). ``distance`` is the deepest (most negative) signed
    distance of the pair, in metres.
    """

    body_a: str
    link_a: str | None
    body_b: str
    link_b: str | None
    distance: float


class CollisionChecker:
    """``checker(q) -> bool``: is the robot at configuration vector ``q`` in collision?

    Built for one world and one attachment (``held``, and the ``carried`` objects riding on it,
    each with its pose in the held object's frame): attaching is done once here, since it
    changes collision filters. Bodies named in ``ignore`` are not obstacles for this checker (e.g.
    the object about to be grasped during the last centimetres of an approach). ``checks`` counts
    the calls. The checker owns no PyBullet state beyond what it sets on every call, so several
    checkers may share a world as long as each call is made by one of them at a time and the
    attachment of the last one built (or :func:`workers.world.attach`) is the one in force.
    """

    def __init__(
        self,
        world: World,
        held: HeldObject | None = None,
        *,
        margin: float = PENETRATION_MARGIN,
        ignore: Iterable[str] = (),
        carried: Sequence[tuple[str, Pose]] = (),
    ) -> None:
        self.world = world
        self.held = held
        self.carried = tuple(carried)
        self.margin = margin
        self._count = [0]
        attach(world, held, self.carried)
        self._set_config = make_config_setter(world)
        self._ignore = frozenset(world.bodies[n] for n in ignore)
        robot = world.robot
        self._queried = tuple(
            b
            for b in (
                robot.body,
                robot.platform,
                None if held is None else world.bodies[held.name],
                *(world.bodies[name] for name, _ in self.carried),
            )
            if b is not None
        )
        self._hold = self._make_hold(world, held, self.carried)
        self._check = self._make_check(collides=True)
        #: ``is_valid(q) == not checker(q)``: the validity function motion planners take.
        self.is_valid: Callable[[Sequence[float]], bool] = self._make_check(collides=False)

    @property
    def certificate(self) -> FreeSpaceCertificate | None:
        """Proofs that states are collision-free for this checker without PyBullet
        (:mod:`workers.free_space`, which keeps one per world and attachment); ``None`` for a
        robot or an attachment it cannot model."""
        return certificate(self.world, self.held, self.carried, self._ignore)

    @property
    def certify(self) -> CertifyFn | None:
        """The ``certify`` argument of the motion checks (:mod:`workers.motion_edges`): the
        certificate's :meth:`~workers.free_space.FreeSpaceCertificate.motion` once the process
        has offered enough states for building it to pay (:data:`workers.free_space.WARM_UP`),
        or ``None``."""
        return certify_for(self.world, self.held, self.carried, self._ignore)

    @staticmethod
    def _make_hold(world: World, held: HeldObject | None,
                   carried: Sequence[tuple[str, Pose]] = ()) -> Callable[[], None] | None:
        """A closure moving the held object to ``ee * grasp`` at the current configuration (and
        the carried ones with it)."""
        if held is None:
            return None
        robot = world.robot
        if robot.ee_link is None:
            raise ValueError("a robot without an end-effector link cannot hold objects")
        cid, body, ee, obj = world.client, robot.body, robot.ee_link, world.bodies[held.name]
        gpos, gorn = held.grasp.position, held.grasp.orientation
        link_state, multiply, reset = (
            p.getLinkState,
            p.multiplyTransforms,
            p.resetBasePositionAndOrientation,
        )

        riding = tuple((world.bodies[name], rel.position, rel.orientation)
                       for name, rel in carried)

        def hold() -> None:
            state = link_state(body, ee, computeForwardKinematics=1, physicsClientId=cid)
            pos, orn = multiply(state[4], state[5], gpos, gorn)
            reset(obj, pos, orn, physicsClientId=cid)
            for other, rpos, rorn in riding:
                cpos, corn = multiply(pos, orn, rpos, rorn)
                reset(other, cpos, corn, physicsClientId=cid)

        return hold

    def _make_check(self, collides: bool) -> Callable[[Sequence[float]], bool]:
        """The hot path as one closure over local names: ``q -> collides`` if ``collides``, else
        ``q -> not collides`` (its own closure, not a wrapper: one Python call per check).

        PyBullet's arguments are passed by position: keyword parsing costs more than the
        contact query itself when there are no contacts.
        """
        set_config, hold = self._set_config, self._hold
        cid, queried, ignore = self.world.client, self._queried, self._ignore
        threshold = -self.margin
        detect, contacts = p.performCollisionDetection, p.getContactPoints
        count = self._count
        hit, miss = collides, not collides
        any_body, any_link = -1, -2  # getContactPoints' "no filter" values

        def check(q: Sequence[float]) -> bool:
            count[0] += 1
            set_config(q)
            if hold is not None:
                hold()
            detect(cid)
            for body in queried:
                for c in contacts(body, any_body, any_link, any_link, cid):
                    if c[8] < threshold and (not ignore or c[2] not in ignore):
                        return hit
            return miss

        return check

    @property
    def checks(self) -> int:
        """Number of checks made so far (calls of the checker or of ``is_valid``)."""
        return self._count[0]

    def __call__(self, q: Sequence[float]) -> bool:
        """``True`` if configuration ``q`` is in collision (see module docstring)."""
        return self._check(q)

    def contacts(self, q: Sequence[float]) -> list[Contact]:
        """All colliding pairs at ``q`` (deepest distance per link pair), for failure reasons.

        Slower than a check (every contact is decoded); use it once a check has failed, e.g. to
        report ``(obstructs traj blue)`` for the movable objects a trajectory runs into.
        """
        self._set_config(q)
        if self._hold is not None:
            self._hold()
        cid = self.world.client
        p.performCollisionDetection(physicsClientId=cid)
        names = self.world.names
        link_names = {i: n for n, i in self.world.robot.link_index.items() if n != "base"}
        deepest: dict[tuple[int, int, int, int], float] = {}
        for body in self._queried:
            for c in p.getContactPoints(bodyA=body, physicsClientId=cid):
                if c[8] >= -self.margin or c[2] in self._ignore:
                    continue
                a, b = (c[1], c[3]), (c[2], c[4])
                key = (*min(a, b), *max(a, b))
                deepest[key] = min(deepest.get(key, 0.0), c[8])
        robot = self.world.robot.body

        def link(body: int, index: int) -> str | None:
            if body == robot:
                return link_names.get(index)
            return None if index == -1 else str(index)

        return [
            Contact(names.get(ba, str(ba)), link(ba, la), names.get(bb, str(bb)), link(bb, lb), d)
            for (ba, la, bb, lb), d in sorted(deepest.items())
        ]

    def colliding_bodies(self, q: Sequence[float]) -> frozenset[str]:
        """Names of the obstacles (bodies other than the held and carried objects) in collision
        at ``q``."""
        moving = {"robot", *(name for name, _ in self.carried)}
        if self.held is not None:
            moving.add(self.held.name)
        return frozenset(
            name
            for c in self.contacts(q)
            for name in (c.body_a, c.body_b)
            if name not in moving
        )


def bodies_penetrated(world: World, name: str, pose: Pose, *, robot: bool = False) -> list[str]:
    """The scene bodies (and ``"robot"`` with ``robot=True``) that body ``name`` would penetrate
    by more than :data:`PENETRATION_MARGIN` at ``pose``; the body is left there (callers put the
    world in the state they need before every piece of work)."""
    cid = world.client
    body = world.bodies[name]
    p.resetBasePositionAndOrientation(body, pose.position, pose.orientation, physicsClientId=cid)
    others = list(world.bodies.items()) + ([("robot", world.robot.body)] if robot else [])
    hit = []
    for other_name, other in others:
        if other == body:
            continue
        points = p.getClosestPoints(body, other, 0.0, physicsClientId=cid)
        if any(c[8] < -PENETRATION_MARGIN for c in points):
            hit.append(other_name)
    return hit
