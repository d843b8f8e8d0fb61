"""Configuration-space motion planning with OMPL 2.x (nanobind bindings).

:func:`plan_motion` plans a collision-free path between two configuration vectors; the geometry
comes in as a callable ``is_valid(q) -> bool`` (a :class:`workers.collision.CollisionChecker`'s
``is_valid`` in practice, a lambda in unit tests), so nothing here imports PyBullet.

Contracts:

- **Edge resolution.** A straight motion ``a -> b`` is valid when ``b`` and the
  ``n - 1`` evenly spaced states strictly between ``a`` and ``b`` are valid, with
  ``n = ceil(max_i |b_i - a_i| / resolution_i)``: no coordinate moves more than its resolution
  between two checked states (a max-norm step, unlike OMPL's default L2 fraction of the space
  extent). The defaults are :data:`JOINT_RESOLUTION` (0.05 rad, joints and yaw) and
  :data:`TRANSLATION_RESOLUTION` (0.02 m, base translation); see :func:`default_resolution`.
  States are checked in bisection order, so colliding edges fail early, and a state already
  found valid in the call (an endpoint, a tree vertex) is not checked again as a motion's end.
  The same rule is what :func:`path_is_valid` / :func:`interpolate` apply to a returned path
  (all in :mod:`workers.motion_edges`).
- **Coordinates.** Every coordinate is a bounded real, except the ``wrapped`` ones (a base
  yaw): angles in ``[-pi, pi]`` that turn the shorter way round, as :mod:`common.straight_motion`
  defines a straight motion (the policy file's definition too). With wrapped coordinates the
  OMPL space is a compound of a real-vector space (the others, bounded) and one SO(2) per
  wrapped coordinate, whose interpolation is that same shorter turn.
- **Direct path first, then one via point.** If the straight motion start -> goal is valid the
  planner is not called (``MotionResult.planner == "direct"``), as caelan's ``birrt`` does;
  else up to ``via_tries`` paths through one via point are tried
  (:func:`workers.motion_shortcuts.via_point_path`, ``planner == "via"``) before the planner.
- **Simplification.** A planner's path is shortened by
  :func:`workers.motion_shortcuts.shortcut_path`: vertex to vertex, each new motion checked
  whole, so the result keeps the resolution contract. OMPL's ``simplify()`` does not (its
  shortcuts cut motions at interpolated points and keep the remainders unchecked), and its
  vertex-only ``reduceVertices`` draws random pairs, often more checks than the planning; it is
  kept for spaces with wrapped coordinates, where the greedy shortcut's fewer vertices leave a
  base's yaw fewer places to be spread evenly (``workers.manip.drive``).
- **Budget.** ``max_time`` (seconds) bounds the whole call: planning, then simplification in
  what is left of it (capped by ``simplify_time``).
- **Seeds.** ``seed`` makes a call reproducible: OMPL's RNGs draw their seeds from one process-wide
  seed generator, which :func:`plan_motion` re-seeds before creating the planner, so every RNG
  it owns is seeded from ``seed`` alone (the via points come from a ``random.Random(seed)``).
  OMPL logs an error when re-seeded after its first RNG exists; that message is silenced here.
  Because the generator is process-wide, two threads must not plan at once (``solve()`` holds
  the GIL anyway; run planners in processes, as workers do).
- **Cancellation.** ``cancel`` (a ``threading.Event``) is polled by the planner's termination
  condition (a Python callable, called between planner iterations), between via-point draws and
  by the simplifier: setting it from another thread stops the call within one iteration (the
  callbacks release the GIL between Python bytecodes, so the other thread gets to run).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

from common.straight_motion import wrap_angle
from workers import ompl_support
from workers.motion_edges import (
    CertifyFn,
    Config,
    ValidityFn,
    interpolate,
    motion_is_valid,
    path_is_valid,
    segment_count,
    segments_are_valid,
)
from workers.motion_shortcuts import VIA_TRIES, shortcut_path, via_point_path

__all__ = [
    "DEFAULT_SIMPLIFY_TIME", "JOINT_RESOLUTION", "TRANSLATION_RESOLUTION", "VIA_TRIES",
    "MotionResult", "default_resolution", "interpolate", "motion_is_valid", "path_is_valid",
    "plan_motion", "segment_count", "segments_are_valid",
]

ob, og, ou = ompl_support.ob, ompl_support.og, ompl_support.ou

log = logging.getLogger(__name__)

Limits = Sequence[tuple[float, float]]
Status = Literal["solved", "timeout", "cancelled", "invalid_start", "invalid_goal", "out_of_bounds"]

JOINT_RESOLUTION = 0.05
"""Default edge-checking step for a joint or a yaw coordinate, in radians."""
TRANSLATION_RESOLUTION = 0.02
"""Default edge-checking step for a base translation coordinate, in metres."""
DEFAULT_SIMPLIFY_TIME = 0.1
"""Default cap on path simplification, seconds (it usually converges well before)."""


def default_resolution(base_dims: int, n_joints: int) -> tuple[float, ...]:
    """Per-coordinate resolution for a configuration vector ``(base..., joints...)``.

    Base layouts are those of :mod:`common.scene`: 3 = (x, y, yaw), 4 = (x, y, z, yaw).
    """
    base = {
        0: (),
        3: (TRANSLATION_RESOLUTION,) * 2 + (JOINT_RESOLUTION,),
        4: (TRANSLATION_RESOLUTION,) * 3 + (JOINT_RESOLUTION,),
    }[base_dims]
    return base + (JOINT_RESOLUTION,) * n_joints


@dataclass(frozen=True)
class MotionResult:
    """Outcome of one :func:`plan_motion` call.

    ``path`` is the (simplified) list of waypoints from start to goal, empty unless ``solved``;
    consecutive waypoints are joined by straight motions valid at the call's resolution.
    ``checks`` counts validity checks made by the call; times are wall-clock seconds.
    """

    status: Status
    path: tuple[Config, ...]
    planner: str
    planning_time: float
    simplify_time: float
    checks: int

    @property
    def solved(self) -> bool:
        """Whether a collision-free path was found."""
        return self.status == "solved"


# -- planning ---------------------------------------------------------------------------------


class _Counter:
    """Wraps the validity function to count calls (the count is part of the result)."""

    __slots__ = ("fn", "n")

    def __init__(self, fn: ValidityFn) -> None:
        self.fn = fn
        self.n = 0

    def __call__(self, q: Sequence[float]) -> bool:
        self.n += 1
        return self.fn(q)


class _MaxNormMotionValidator(ob.MotionValidator):
    """OMPL motion validator implementing the module's resolution contract.

    ``known`` holds the states (as tuples) found valid so far in the call; a motion ending at
    one does not check its end again (RRTConnect's goal tree ends its motions at tree vertices).
    Holds only Python callables, numbers and that set, never an OMPL object, so no reference
    cycle through C++ keeps it (or the world behind ``is_valid``) alive after the call.
    """

    def __init__(self, si, access: _StateAccess, is_valid: ValidityFn,
                 resolution: Sequence[float], known: set[Config],
                 certify: CertifyFn | None = None) -> None:
        super().__init__(si)
        self.read = access.read
        self.wrapped = access.wrapped
        self.is_valid = is_valid
        self.resolution = resolution
        self.known = known
        self.certify = certify

    def checkMotion(self, s1, s2, *_):  # noqa: N802 (OMPL's name)
        end = tuple(self.read(s2))
        known = end in self.known
        if not motion_is_valid(self.read(s1), end, self.is_valid, self.resolution, self.wrapped,
                               end_valid=known, certify=self.certify):
            return False
        if not known:
            self.known.add(end)
        return True


class _StateAccess:
    """The OMPL space of a configuration vector, and how its states read and write: a
    real-vector space alone, or (with wrapped coordinates) a compound of a real-vector space for
    the others and one SO(2) per wrapped coordinate. Holds no OMPL object."""

    def __init__(self, dim: int, wrapped: Sequence[int]) -> None:
        self.dim = dim
        self.wrapped = tuple(wrapped)
        self.real = tuple(i for i in range(dim) if i not in self.wrapped)

    def space(self, limits: Limits):
        real = ob.RealVectorStateSpace(len(self.real))
        bounds = ob.RealVectorBounds(len(self.real))
        for k, i in enumerate(self.real):
            bounds.setLow(k, limits[i][0])
            bounds.setHigh(k, limits[i][1])
        real.setBounds(bounds)
        if not self.wrapped:
            return real
        space = ob.CompoundStateSpace()
        space.addSubspace(real, 1.0)
        for _ in self.wrapped:
            space.addSubspace(ob.SO2StateSpace(), 1.0)
        return space

    def read(self, s) -> list[float]:
        if not self.wrapped:
            return [s[i] for i in range(self.dim)]
        q = [0.0] * self.dim
        rv = s[0]
        for k, i in enumerate(self.real):
            q[i] = rv[k]
        for k, i in enumerate(self.wrapped):
            q[i] = s[1 + k].value
        return q

    def write(self, s, q: Sequence[float]) -> None:
        if not self.wrapped:
            for i in range(self.dim):
                s[i] = q[i]
            return
        rv = s[0]
        for k, i in enumerate(self.real):
            rv[k] = q[i]
        for k, i in enumerate(self.wrapped):
            value = wrap_angle(q[i])
            s[1 + k].value = -value if value == math.pi else value  # OMPL's SO(2) is [-pi, pi)


THREADED_PLANNERS = frozenset({"PRM", "PRMstar", "LazyPRM", "LazyPRMstar", "SPARS", "SPARStwo"})
"""Planners that call the validity checker from a thread of their own. ``solve()`` keeps the GIL,
so that thread waits for it forever: these are refused (measured: PRM deadlocks)."""


def _stop_simplify(deadline: float, cap: float,
                   cancel: threading.Event | None) -> Callable[[], bool]:
    """The simplifier's stop condition: the call's deadline, its own cap, or ``cancel``."""
    end = min(deadline, cap)
    return lambda: time.perf_counter() >= end or (cancel is not None and cancel.is_set())


def _simplify_in_ompl(simplifier, path, stop: Callable[[], bool]) -> None:
    """Shorten ``path`` in place with OMPL's vertex-to-vertex operations only (for spaces with
    wrapped coordinates, whose callers re-spread the yaws of the vertices this keeps).

    ``reduceVertices`` and ``collapseCloseVertices`` only ever add edges between existing
    vertices, each checked whole by the motion validator, so the result keeps the resolution
    contract. A fixed number of rounds keeps seeded calls reproducible.
    """
    if stop():
        return
    more = simplifier.reduceVertices(path)
    if not stop():
        simplifier.collapseCloseVertices(path)
    rounds = 0
    while more and rounds < 5 and not stop():
        more = simplifier.reduceVertices(path)
        rounds += 1


def plan_motion(
    start: Sequence[float],
    goal: Sequence[float],
    is_valid: ValidityFn,
    limits: Limits,
    *,
    max_time: float,
    seed: int,
    planner: str = "RRTConnect",
    resolution: Sequence[float] | None = None,
    simplify: bool = True,
    simplify_time: float = DEFAULT_SIMPLIFY_TIME,
    try_direct: bool = True,
    via_tries: int = VIA_TRIES,
    cheap_resolution: Sequence[float] | None = None,
    cancel: threading.Event | None = None,
    planner_params: Mapping[str, str] | None = None,
    wrapped: Sequence[int] = (),
    certify: CertifyFn | None = None,
) -> MotionResult:
    """Plan a valid path from ``start`` to ``goal`` within ``max_time`` seconds.

    ``limits`` bounds each coordinate; ``resolution`` is the per-coordinate edge step (default:
    :data:`JOINT_RESOLUTION` everywhere; pass :func:`default_resolution` for a robot with a base).
    ``planner`` is the name of an ``ompl.geometric`` planner (``"RRTConnect"``, ``"RRT"``,
    ``"BITstar"``, ``"KPIECE1"``, ...; not the :data:`THREADED_PLANNERS`) and ``planner_params``
    its OMPL parameters (e.g. ``{"range": "0.5"}``); ``wrapped`` the indices of coordinates that
    are wrapping angles (``RobotSpec.wrapped``). ``try_direct`` and ``via_tries`` (0: none)
    control the cheap searches tried before the planner, and ``cheap_resolution`` (default
    ``resolution``) the resolution they check at: a caller that re-checks planned paths at a
    finer resolution gets direct and via paths checked at that one at once (a colliding
    candidate is still refused after a few checks in bisection order). ``certify`` (a checker's
    :attr:`~workers.collision.CollisionChecker.certify`) spares checks of long motions without
    changing any answer (:mod:`workers.motion_edges`). See the module docstring for the
    resolution, seed, budget and cancellation contracts.
    """
    t0 = time.perf_counter()
    deadline = t0 + max_time
    dim = len(limits)
    res = tuple(resolution) if resolution is not None else (JOINT_RESOLUTION,) * dim
    cheap = res if cheap_resolution is None else tuple(cheap_resolution)
    if len(start) != dim or len(goal) != dim or len(res) != dim or len(cheap) != dim:
        raise ValueError(f"start, goal and resolutions must have {dim} coordinates")
    if planner in THREADED_PLANNERS:
        raise ValueError(f"planner {planner} runs its own threads and deadlocks on the GIL")
    if not hasattr(og, planner):
        raise ValueError(f"unknown OMPL geometric planner {planner!r}")
    counter = _Counter(is_valid)
    start, goal = tuple(map(float, start)), tuple(map(float, goal))

    def result(status: Status, path=(), name=planner, t_plan=None, t_simp=0.0) -> MotionResult:
        t_plan = time.perf_counter() - t0 if t_plan is None else t_plan
        return MotionResult(status, tuple(path), name, t_plan, t_simp, counter.n)

    for q in (start, goal):
        if any(not lo - 1e-9 <= v <= hi + 1e-9 for v, (lo, hi) in zip(q, limits)):
            return result("out_of_bounds")
    if not counter(start):
        return result("invalid_start")
    if not counter(goal):
        return result("invalid_goal")
    if try_direct and motion_is_valid(start, goal, counter, cheap, wrapped, end_valid=True,
                                      certify=certify):
        return result("solved", (start, goal), "direct")

    def stop() -> bool:
        return time.perf_counter() >= deadline or (cancel is not None and cancel.is_set())

    if via_tries > 0:
        via = via_point_path(start, goal, counter, limits, cheap, seed=seed, tries=via_tries,
                             wrapped=wrapped, stop=stop, certify=certify)
        if via is not None:
            return result("solved", via, "via")

    ompl_support.reseed(seed)
    access = _StateAccess(dim, wrapped)
    space = access.space(limits)
    si = ob.SpaceInformation(space)
    read = access.read
    known: set[Config] = {start, goal}

    def state_is_valid(s) -> bool:
        q = tuple(read(s))
        if q in known:
            return True
        if counter(q):
            known.add(q)
            return True
        return False

    si.setStateValidityChecker(state_is_valid)
    validator = _MaxNormMotionValidator(si, access, counter, res, known, certify)
    si.setMotionValidator(validator)
    si.setup()
    pdef = ob.ProblemDefinition(si)
    s_start, s_goal = space.allocState(), space.allocState()
    access.write(s_start, start)
    access.write(s_goal, goal)
    pdef.setStartAndGoalStates(s_start, s_goal)
    algo = getattr(og, planner)(si)
    for key, value in (planner_params or {}).items():
        if not algo.params().setParam(key, str(value)):
            raise ValueError(f"planner {planner} has no parameter {key!r}")
    algo.setProblemDefinition(pdef)
    algo.setup()
    ptc = ob.PlannerTerminationCondition(stop)
    algo.solve(ptc)
    t_plan = time.perf_counter() - t0
    if not pdef.hasExactSolution():
        status: Status = "cancelled" if cancel is not None and cancel.is_set() else "timeout"
        return result(status, (), planner, t_plan)
    path = pdef.getSolutionPath()
    t_simp = 0.0
    if simplify and wrapped:
        t1 = time.perf_counter()
        _simplify_in_ompl(og.PathSimplifier(si), path, _stop_simplify(deadline, t1 + simplify_time,
                                                                      cancel))
        t_simp = time.perf_counter() - t1
    waypoints = [tuple(read(s)) for s in path.getStates()]
    # OMPL paths start and end at copies of our states; keep the exact caller values.
    waypoints[0], waypoints[-1] = start, goal
    if simplify and not wrapped:
        t1 = time.perf_counter()
        # The straight motion start -> goal is known to fail when it was tried.
        refused = {(0, len(waypoints) - 1)} if try_direct else ()
        waypoints = shortcut_path(
            waypoints, counter, res, stop=_stop_simplify(deadline, t1 + simplify_time, cancel),
            known_invalid=refused, certify=certify)
        t_simp = time.perf_counter() - t1
    return result("solved", waypoints, planner, t_plan, t_simp)
