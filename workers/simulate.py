"""Simulated execution: a robot playing a policy's steps in a PyBullet replay world, at the
speed the real robot would move (``stamp execute --simulate``).

A **step** is a refined action at a node: the node's concrete state, the action's trajectory
(segments of configuration vectors joined by straight motions, :mod:`common.straight_motion`)
and then the motion only the observed outcome makes (a drift). :func:`play_step` loads the
state in a :class:`workers.replay.ReplayWorld` (hidden objects out of sight, as ``stamp
render`` draws them), moves the robot along the segments with the held object (and what rides
on it) carried, and paces the motion by the clock: it takes the trajectory's duration, scaled
by ``1 / speed``, sleeping as it goes.

**Duration.** A straight motion from ``a`` to ``b`` takes ``max_i |b_i - a_i| / v_i`` seconds
(:func:`motion_duration`): every coordinate moves linearly and the slowest one at its velocity
limit sets the pace. ``v`` is the configuration's vector of velocity limits
(:func:`velocity_limits`): a mobile base's :data:`MOBILE_BASE_SPEED_M_S` and
:data:`MOBILE_BASE_TURN_RAD_S`, a flying base's :data:`FLYING_BASE_SPEED_M_S` and
:data:`FLYING_BASE_TURN_RAD_S`, then each active joint's limit from the robot's URDF
(``getJointInfo``'s ``maxVelocity``; the Panda's joints 1-4 2.175 rad/s, 5-7 2.61 rad/s).
Grasping and releasing between segments take no time.

**Outcomes** are drawn by :func:`sample_outcome` from a caller's ``random.Random``, so a seed
fixes the branch an execution follows.
"""

from __future__ import annotations

import itertools
import logging
import math
import random
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass

import pybullet as p

from common.concrete_state import ConcreteState
from common.policy_file import PolicyEdge, PolicyFile, PolicyNode, PolicyOutcome
from common.problem import Goal
from common.refinement import ActionRef, Effect, Segment
from common.scene import RobotKind, Scene
from common.straight_motion import deltas
from workers.render_frames import Frame, segment_frames
from workers.replay import ReplayWorld

log = logging.getLogger(__name__)

MOBILE_BASE_SPEED_M_S = 0.5
"""How fast a mobile base drives (m/s, along x and along y)."""
MOBILE_BASE_TURN_RAD_S = 1.0
"""How fast a mobile base turns (rad/s)."""
FLYING_BASE_SPEED_M_S = 1.0
"""How fast a flying robot flies (m/s, along x, y and z)."""
FLYING_BASE_TURN_RAD_S = 1.0
"""How fast a flying robot turns about z (rad/s)."""
UNSPECIFIED_JOINT_VELOCITY = 1.0
"""The velocity limit (rad/s or m/s) of a joint whose URDF gives none (``maxVelocity`` 0)."""
POSE_STEP = 0.02
"""The largest move of any coordinate (rad or m) between two poses :func:`play_step` sets."""


def base_velocity_limits(kind: RobotKind) -> tuple[float, ...]:
    """The velocity limits of the base coordinates at the front of a configuration vector:
    none for a robot bolted to the world, (x, y, yaw) for a mobile one, (x, y, z, yaw) for a
    flying one."""
    if kind == "fixed":
        return ()
    if kind == "mobile":
        return (MOBILE_BASE_SPEED_M_S, MOBILE_BASE_SPEED_M_S, MOBILE_BASE_TURN_RAD_S)
    if kind == "flying":
        return (FLYING_BASE_SPEED_M_S,) * 3 + (FLYING_BASE_TURN_RAD_S,)
    raise ValueError(f"unknown robot kind {kind!r}")


def joint_velocity_limits(world: ReplayWorld) -> tuple[float, ...]:
    """Each active joint's velocity limit, read from the loaded URDF (``getJointInfo``'s
    ``maxVelocity``; :data:`UNSPECIFIED_JOINT_VELOCITY` where the URDF gives none)."""
    limits = []
    for joint in world.joints:
        info = p.getJointInfo(world.robot, joint, physicsClientId=world.client)
        velocity = float(info[11])
        if not velocity > 0.0:
            log.warning("joint %s has no velocity limit in its URDF: %g rad/s assumed",
                        info[1].decode(), UNSPECIFIED_JOINT_VELOCITY)
            velocity = UNSPECIFIED_JOINT_VELOCITY
        limits.append(velocity)
    return tuple(limits)


def velocity_limits(world: ReplayWorld) -> tuple[float, ...]:
    """The velocity limit of every coordinate of the world's configuration vectors: the
    base's (:func:`base_velocity_limits`), then the joints' (:func:`joint_velocity_limits`)."""
    return base_velocity_limits(world.scene.robot.kind) + joint_velocity_limits(world)


def check_speed(speed: float) -> float:
    """``speed`` if it is a finite positive factor; ``ValueError`` otherwise (0 would never
    end, infinity would not be a simulation of the robot's motion)."""
    if not (math.isfinite(speed) and speed > 0.0):
        raise ValueError(f"speed must be a finite number above 0, got {speed}")
    return speed


def motion_duration(a: Sequence[float], b: Sequence[float], limits: Sequence[float],
                    wrapped: Sequence[int] = ()) -> float:
    """Seconds (at speed 1) of the straight motion from ``a`` to ``b``: the longest time any
    coordinate needs at its velocity limit, ``max_i |delta_i| / limits_i`` (wrapped
    coordinates, a base's yaw, turning the shorter way)."""
    if not len(a) == len(b) == len(limits):
        raise ValueError(f"configurations of {len(a)} and {len(b)} values with {len(limits)} "
                         "velocity limits")
    return max((abs(d) / v for d, v in zip(deltas(a, b, wrapped), limits)), default=0.0)


def trajectory_duration(segments: Sequence[Segment], limits: Sequence[float],
                        wrapped: Sequence[int] = (), speed: float = 1.0) -> float:
    """Seconds the robot takes along ``segments`` at ``speed`` times its velocity limits: the
    sum of :func:`motion_duration` over consecutive waypoints, divided by ``speed``
    (consecutive segments meet at a waypoint: no motion between them)."""
    check_speed(speed)
    total = 0.0
    for segment in segments:
        for a, b in itertools.pairwise(segment.path):
            total += motion_duration(a, b, limits, wrapped)
    return total / speed


def sample_outcome(outcomes: Sequence[Mapping], rng: random.Random) -> str:
    """The name of one of ``outcomes`` (dicts with ``name`` and ``probability``, as an ``act``
    step lists them), drawn with those probabilities by one ``rng.random()``: the first whose
    cumulative probability exceeds it (probabilities are scaled by their sum, so rounding
    never falls through; an outcome of probability 0 is never drawn)."""
    weights = [float(o["probability"]) for o in outcomes]
    if not weights or any(w < 0.0 or not math.isfinite(w) for w in weights) or sum(weights) <= 0:
        raise ValueError(f"cannot draw from outcome probabilities {weights}")
    draw = rng.random() * sum(weights)
    cumulative = 0.0
    for outcome, weight in zip(outcomes, weights):
        cumulative += weight
        if draw < cumulative:
            return str(outcome["name"])
    return str([o for o, w in zip(outcomes, weights) if w > 0][-1]["name"])


def step_poses(world: ReplayWorld, state: ConcreteState, segments: Sequence[Segment],
               limits: Sequence[float], step: float = POSE_STEP
               ) -> Iterator[tuple[Frame, float]]:
    """``(frame, t)`` along ``segments`` from ``state``: the poses to set, each with the time
    (s at speed 1, from the step's start) the robot is there; every straight motion is cut so
    no coordinate moves more than ``step`` between two frames.

    Loads ``state`` first and moves the world as the step does between frames: a released
    object stays where the gripper let go of it. The caller sets each frame's configuration and
    carries its held object (:func:`show`)."""
    wrapped = world.scene.robot.wrapped
    t = 0.0
    for frame, motion in segment_frames(world, state, segments, step):
        if motion is None:
            yield frame, t
            continue
        a, b, s, n = motion
        seconds = motion_duration(a, b, limits, wrapped)
        yield frame, t + seconds * s / n
        if s == n:
            t += seconds


def show(world: ReplayWorld, frame: Frame) -> None:
    """Put the robot at the frame's configuration, its held object (and riders) with it."""
    world.set_config(frame.config)
    if frame.held is not None:
        world.carry(frame.held, frame.carried)


def play_step(world: ReplayWorld, state: ConcreteState, segments: Sequence[Segment],
              limits: Sequence[float], *, speed: float = 1.0,
              clock: Callable[[], float] = time.monotonic,
              sleep: Callable[[float], None] = time.sleep) -> float:
    """Execute ``segments`` from ``state`` in ``world`` in (simulated) real time: each pose of
    :func:`step_poses` is set when the clock reaches its time divided by ``speed``, and the
    call returns once the whole :func:`trajectory_duration` has passed. Returns the seconds
    it took by ``clock`` (at least the duration; more when setting poses is slower than the
    motion, at large speeds)."""
    check_speed(speed)
    started = clock()
    end = 0.0
    for frame, t in step_poses(world, state, segments, limits):
        _sleep_until(started + t / speed, clock, sleep)
        show(world, frame)
        end = t
    _sleep_until(started + end / speed, clock, sleep)
    return clock() - started


def _sleep_until(moment: float, clock: Callable[[], float],
                 sleep: Callable[[float], None]) -> None:
    left = moment - clock()
    if left > 0.0:
        sleep(left)


# -- the run, for drawing ---------------------------------------------------------------------


@dataclass(frozen=True)
class ExecutedStep:
    """One step as executed: the node's state, the action, its trajectory, and the outcome
    observed (with its probability and its own motion)."""

    node: int
    state: ConcreteState
    action: ActionRef
    segments: tuple[Segment, ...]
    outcome: str
    probability: float
    outcome_segments: tuple[Segment, ...] = ()


def executed_policy(scene: Scene, steps: Sequence[ExecutedStep], final: ConcreteState | None,
                    leaf: str | None) -> PolicyFile:
    """The executed run as a policy file of one branch (node ``k`` is step ``k``; the last
    node the leaf where it ended, ``open`` when it did not end), so ``stamp render``'s
    :func:`workers.render.render_branch` draws it as branch 0."""
    nodes = []
    for k, s in enumerate(steps):
        outcome = PolicyOutcome(s.outcome, s.probability, Effect(), k + 1, s.outcome_segments)
        edge = PolicyEdge(s.action, True, (), s.segments, (outcome,))
        nodes.append(PolicyNode(k, s.state, None, edge=edge))
    kind = leaf if leaf in ("goal", "dead_end", "cutoff") else "open"
    nodes.append(PolicyNode(len(steps), final, None, leaf=kind))
    return PolicyFile(scene, Goal(), 0, tuple(nodes))
