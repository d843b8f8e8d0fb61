"""Wire types of RTL-path refinement: the job a worker receives and the result it answers with.

Vocabulary (the design's section 2):

- a **ground abstract action** (:class:`ActionRef`) is a schema name and its symbolic arguments,
  e.g. ``pick(can3, grasp_g1, traj_t1)``; continuous arguments (grasps, poses, trajectories) are
  symbols here and get values only when the action is *refined*;
- an action is **refined** (concretized) from a concrete state when a refiner has chosen values
  for its continuous arguments, a joint-space trajectory that is collision-free and starts at the
  state's robot configuration, and the concrete successor state of **every** abstract outcome of
  the action (:class:`ActionConcretization`); a path is refined when each of its actions is,
  each from the successor state of the outcome the path follows at the step before;
- when no refinement is found, the reason is a set of ground abstract facts
  (:class:`RefinementFailure`, e.g. ``(obstructs traj_t1 can7)``) that the coordinator adds to the
  abstract state before replanning.

A :class:`RefinementJob` holds everything a stateless worker needs (problem key, scene, start
state, the steps with their chosen outcomes, seed, budget); a :class:`RefinementResult` is the
answer. Both travel as msgpack dicts carrying :data:`PROTOCOL_VERSION` in a ``"v"`` field;
readers refuse other versions. Delivery semantics: a job may run more than once (a lease expires,
a worker dies); results are merged idempotently by ``(job_id, attempt)``.

Plain data only: no PyBullet, no OMPL (``common/`` never imports them).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import msgpack

from common.concrete_state import ConcreteState, HeldObject, Pose
from common.scene import Scene

PROTOCOL_VERSION = 2
"""Version of the job/result wire form; a reader refuses any other. 2: every step carries the
action's named outcomes."""

Config = tuple[float, ...]
Value = tuple[float, ...] | str
"""A continuous value chosen for a symbolic argument: numbers (a pose is 7: position then
quaternion x, y, z, w; a configuration is a vector) or a label (e.g. a grasp family)."""


def _value(v: object) -> Value:
    """A value in its canonical form: a string, or a tuple of floats (a lone number becomes a
    1-tuple)."""
    if isinstance(v, str):
        return v
    if isinstance(v, int | float):
        return (float(v),)
    return tuple(float(x) for x in v)  # type: ignore[union-attr]


class WireFormatError(ValueError):
    """A job or result payload is malformed or of another protocol version."""


@dataclass(frozen=True)
class ActionRef:
    """A ground abstract action: schema name and symbolic arguments, in the schema's order."""

    schema: str
    args: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "args", tuple(str(a) for a in self.args))

    @property
    def name(self) -> str:
        """``(schema arg1 ... argn)``, the PDDL spelling (as ``GroundAction.name`` writes it)."""
        return "(" + " ".join((self.schema, *self.args)) + ")"

    def to_plain(self) -> dict:
        return {"schema": self.schema, "args": list(self.args)}

    @classmethod
    def from_plain(cls, data: Mapping) -> ActionRef:
        return cls(str(data["schema"]), tuple(data["args"]))


@dataclass(frozen=True)
class Effect:
    """The abstract change of one outcome: ground atoms added and deleted (``"(holding can3)"``).

    It identifies the outcome with the grounded PPDDL outcome of the same change.
    """

    add: tuple[str, ...] = ()
    delete: tuple[str, ...] = ()

    def apply(self, atoms: Sequence[str]) -> tuple[str, ...]:
        """Atoms after the change (deletes first, then adds, as PPDDL does), sorted."""
        remaining = set(atoms) - set(self.delete)
        return tuple(sorted(remaining | set(self.add)))

    def to_plain(self) -> dict:
        return {"add": list(self.add), "delete": list(self.delete)}

    @classmethod
    def from_plain(cls, data: Mapping) -> Effect:
        return cls(tuple(data.get("add", ())), tuple(data.get("delete", ())))


@dataclass(frozen=True)
class GroundOutcome:
    """One abstract outcome of a ground action: a name unique within the action, its probability
    and its abstract effect (e.g. ``ok`` 0.8 and ``crushed`` 0.2 for a pick of a delicate can)."""

    name: str
    probability: float
    effect: Effect = Effect()


@dataclass(frozen=True)
class Segment:
    """A piece of trajectory during which the attachment does not change.

    ``path`` is a list of configuration vectors (see :mod:`common.scene`: base coordinates, then
    the active joints), consecutive ones joined by straight (coordinate-wise linear) motions.
    ``held`` is the object in the gripper along the whole segment (it moves with the end
    effector by its grasp transform), or ``None``. Between two segments the robot stands still and
    grasps or releases: the first configuration of a segment equals the last of the previous one.
    """

    path: tuple[Config, ...]
    held: HeldObject | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", tuple([tuple(map(float, q)) for q in self.path]))

    def to_plain(self) -> dict:
        held = None if self.held is None else [self.held.name, self.held.grasp.to_list()]
        return {"held": held, "path": [list(q) for q in self.path]}

    @classmethod
    def from_plain(cls, data: Mapping) -> Segment:
        held = data["held"]
        return cls(
            tuple(tuple(q) for q in data["path"]),
            None if held is None else HeldObject(str(held[0]), Pose.from_list(held[1])),
        )


@dataclass(frozen=True)
class OutcomeState:
    """The concrete successor of one abstract outcome of a refined action.

    ``segments`` is the motion only this outcome makes after the action's trajectory (a UAV
    that drifts to a neighbouring location: the drift, planned collision-free), starting where
    the trajectory ends; ``state`` then starts where it ends. Usually empty: the outcomes differ
    in what they change, not in where the robot goes.
    """

    name: str
    probability: float
    effect: Effect
    state: ConcreteState
    segments: tuple[Segment, ...] = ()

    def to_plain(self) -> dict:
        data = {
            "name": self.name,
            "probability": self.probability,
            "effect": self.effect.to_plain(),
            "state": self.state.to_plain(),
        }
        if self.segments:
            data["segments"] = [s.to_plain() for s in self.segments]
        return data

    @classmethod
    def from_plain(cls, data: Mapping) -> OutcomeState:
        return cls(
            str(data["name"]),
            float(data["probability"]),
            Effect.from_plain(data["effect"]),
            ConcreteState.from_plain(data["state"]),
            tuple(Segment.from_plain(s) for s in data.get("segments", ())),
        )


@dataclass(frozen=True)
class ActionConcretization:
    """A refined action (see the module docstring for what "refined" means).

    ``values`` maps symbolic arguments (and named extras such as a grasp family) to the values
    chosen for them; ``segments`` is the joint-space trajectory, starting at the robot
    configuration of the state the action was refined from; ``outcomes`` holds the concrete
    successor state of every abstract outcome, each starting where the trajectory ends.
    """

    action: ActionRef
    values: tuple[tuple[str, Value], ...]
    segments: tuple[Segment, ...]
    outcomes: tuple[OutcomeState, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "values", tuple((str(k), _value(v)) for k, v in self.values))
        names = [o.name for o in self.outcomes]
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate outcome names {names} for {self.action.name}")

    @property
    def trajectory(self) -> tuple[Config, ...]:
        """All waypoints, segment after segment (a segment's first repeats the previous last)."""
        return tuple(q for segment in self.segments for q in segment.path)

    def outcome(self, name: str) -> OutcomeState:
        """The successor of outcome ``name``; ``KeyError`` if the action has no such outcome."""
        for o in self.outcomes:
            if o.name == name:
                return o
        raise KeyError(f"{self.action.name} has no outcome {name!r}")

    def value(self, name: str) -> Value:
        """The value chosen for symbol ``name``; ``KeyError`` if none."""
        for key, v in self.values:
            if key == name:
                return v
        raise KeyError(name)

    def to_plain(self) -> dict:
        return {
            "action": self.action.to_plain(),
            "values": [[k, v if isinstance(v, str) else list(v)] for k, v in self.values],
            "segments": [s.to_plain() for s in self.segments],
            "outcomes": [o.to_plain() for o in self.outcomes],
        }

    @classmethod
    def from_plain(cls, data: Mapping) -> ActionConcretization:
        return cls(
            ActionRef.from_plain(data["action"]),
            tuple((str(k), v if isinstance(v, str) else tuple(v)) for k, v in data["values"]),
            tuple(Segment.from_plain(s) for s in data["segments"]),
            tuple(OutcomeState.from_plain(o) for o in data["outcomes"]),
        )


@dataclass(frozen=True)
class PathStep:
    """One action of an RTL path's unrefined suffix, the outcome the path follows after it, and
    every named outcome of the action (name, probability, abstract effect) as the coordinator's
    abstract model has them: the one source of truth a refiner gives a concrete successor for,
    name by name."""

    action: ActionRef
    outcome: str
    outcomes: tuple[GroundOutcome, ...]

    def __post_init__(self) -> None:
        object.__setattr__(self, "outcomes", tuple(self.outcomes))
        names = [o.name for o in self.outcomes]
        if self.outcome not in names:
            raise ValueError(f"{self.action.name} has outcomes {names}, not {self.outcome!r}")
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate outcome names {names} for {self.action.name}")

    def to_plain(self) -> dict:
        return {"action": self.action.to_plain(), "outcome": self.outcome,
                "outcomes": [{"name": o.name, "probability": o.probability,
                              "effect": o.effect.to_plain()} for o in self.outcomes]}

    @classmethod
    def from_plain(cls, data: Mapping) -> PathStep:
        return cls(ActionRef.from_plain(data["action"]), str(data["outcome"]), tuple(
            GroundOutcome(str(o["name"]), float(o["probability"]), Effect.from_plain(o["effect"]))
            for o in data["outcomes"]))


@dataclass(frozen=True)
class Budget:
    """How much a job may spend.

    - ``samples_per_action``: candidates (successes and failures alike) drawn from one action's
      refiner for one prefix before backtracking;
    - ``max_time``: seconds for the whole job;
    - ``motion_time``: seconds for one motion-planning call inside a candidate (capped by what is
      left of ``max_time``).
    """

    samples_per_action: int = 10
    max_time: float = 30.0
    motion_time: float = 1.0

    def __post_init__(self) -> None:
        if self.samples_per_action < 1:
            raise ValueError("samples_per_action must be at least 1")
        if not (self.max_time > 0 and self.motion_time > 0):
            raise ValueError("max_time and motion_time must be positive")


def _plain_params(params: Mapping[str, Any]) -> dict[str, Any]:
    """Params in their wire form: msgpack-able values only, sequences as lists (so a job built
    with tuples equals the same job read back from the wire)."""
    try:
        packed = msgpack.packb(dict(params), use_bin_type=True)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"job params must be plain msgpack data: {exc}") from None
    return msgpack.unpackb(packed, raw=False, strict_map_key=False)


@dataclass(frozen=True)
class RefinementJob:
    """Refine an RTL path's unrefined suffix ``steps`` from concrete state ``start``.

    Everything a stateless worker needs is here, or named: ``scene_digest``
    (:meth:`~common.scene.Scene.digest`) names the world to build or reuse, and ``scene`` is
    that world, left out (``None``) when the worker is known to hold it already (its answers
    say which scenes it holds, :attr:`RefinementResult.scenes`); ``domain`` names the refiner
    library (resolved by the worker, see ``workers.world_cache``) and ``params`` is that
    library's problem-level plain data (e.g. slot positions; given as a mapping, kept as sorted
    ``(key, value)`` pairs in wire form); ``problem_key`` says which problem the job is for (logs,
    and the coordinator's worker preference); ``seed`` makes the job reproducible up to time
    budgets; ``(job_id, attempt)`` identifies the answer, and ``reply_to`` names the
    coordinator it goes to (``common.transport.Keys.result``; the worker pool sets it).
    """

    job_id: str
    problem_key: str
    domain: str
    scene: Scene | None
    start: ConcreteState
    steps: tuple[PathStep, ...]
    seed: int = 0
    budget: Budget = Budget()
    params: tuple[tuple[str, Any], ...] = ()
    attempt: int = 0
    scene_digest: str = ""
    reply_to: str = ""
    version: int = PROTOCOL_VERSION

    def __post_init__(self) -> None:
        if self.scene is not None:  # the scene decides (so replace(job, scene=...) stays true)
            object.__setattr__(self, "scene_digest", self.scene.digest())
        elif not self.scene_digest:
            raise ValueError("a job needs its scene or the scene's digest")
        object.__setattr__(self, "steps", tuple(self.steps))
        params = self.params if isinstance(self.params, Mapping) else dict(self.params)
        object.__setattr__(self, "params", tuple(sorted(_plain_params(params).items())))

    @property
    def params_dict(self) -> dict[str, Any]:
        """``params`` as a dict."""
        return dict(self.params)

    def to_plain(self, *, scene: bool = True) -> dict:
        return {
            "v": self.version,
            "kind": "refinement-job",
            "job_id": self.job_id,
            "attempt": self.attempt,
            "reply_to": self.reply_to,
            "problem_key": self.problem_key,
            "domain": self.domain,
            "params": _plain_params(self.params_dict),
            "scene_digest": self.scene_digest,
            "scene": None if self.scene is None or not scene else self.scene.to_plain(),
            "start": self.start.to_plain(),
            "steps": [s.to_plain() for s in self.steps],
            "seed": self.seed,
            "budget": {
                "samples_per_action": self.budget.samples_per_action,
                "max_time": self.budget.max_time,
                "motion_time": self.budget.motion_time,
            },
        }

    @classmethod
    def from_plain(cls, data: Mapping) -> RefinementJob:
        _check_version(data, "refinement-job")
        try:
            b = data["budget"]
            job = cls(
                job_id=str(data["job_id"]),
                problem_key=str(data["problem_key"]),
                domain=str(data["domain"]),
                scene=None if data["scene"] is None else Scene.from_plain(data["scene"]),
                scene_digest=str(data["scene_digest"]),
                start=ConcreteState.from_plain(data["start"]),
                steps=tuple(PathStep.from_plain(s) for s in data["steps"]),
                seed=int(data["seed"]),
                budget=Budget(int(b["samples_per_action"]), float(b["max_time"]),
                              float(b["motion_time"])),
                params=tuple(sorted(dict(data.get("params", {})).items())),
                attempt=int(data.get("attempt", 0)),
                reply_to=str(data["reply_to"]),
            )
        except WireFormatError:
            raise
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            raise WireFormatError(f"malformed refinement job: {exc!r}") from exc
        if job.scene_digest != str(data["scene_digest"]):
            raise WireFormatError(f"the job's scene has digest {job.scene_digest}, not the "
                                  f"{data['scene_digest']} it names")
        return job

    def without_scene(self) -> RefinementJob:
        """The same job naming its scene by digest only (for a worker that holds it)."""
        return replace(self, scene=None)

    def to_msgpack(self, *, reply_to: str | None = None, scene: bool = True) -> bytes:
        """The wire form; ``reply_to`` (if given) instead of the job's own, and without the
        scene (named by digest only) when ``scene`` is false: what :meth:`without_scene` would
        send, without building another job."""
        plain = self.to_plain(scene=scene)
        if reply_to is not None:
            plain["reply_to"] = reply_to
        return msgpack.packb(plain, use_bin_type=True)

    @classmethod
    def from_msgpack(cls, payload: bytes) -> RefinementJob:
        return cls.from_plain(_unpack(payload))


@dataclass(frozen=True)
class RefinementFailure:
    """Why a path could not be refined.

    ``depth`` is the index (in the job's steps) of the first action that could not be
    concretized in the best partial refinement found (``None``: the time ran out before any action
    ran out of candidates); ``facts`` are the ground abstract facts its refiner reported (e.g.
    ``(obstructs traj_t1 can7)``, possibly empty when the reason is not expressible in the
    abstract model); ``reason`` is for humans.
    """

    depth: int | None
    facts: tuple[str, ...] = ()
    reason: str = ""


Status = Literal["refined", "failed", "timeout", "missing-scene", "busy", "crashed"]


@dataclass(frozen=True)
class RefinementResult:
    """The answer to a :class:`RefinementJob`.

    - ``refined``: ``concretizations`` has one entry per step; step ``i + 1`` starts from the
      successor of the outcome step ``i`` follows;
    - ``failed`` / ``timeout``: ``concretizations`` is the refined prefix that led to
      ``failure.depth`` (so ``len(concretizations) == failure.depth`` when the depth is known);
    - ``missing-scene``: the job named a scene by digest that the worker does not hold (it was
      not run; send it again with its scene);
    - ``busy``: the worker holds another job (of this or another coordinator); it was not run;
    - ``crashed``: the refinement killed the worker's executor (a segfault, an abort); the
      worker goes on with a fresh one (``workers.executor``).

    ``samples_per_depth`` counts the candidates drawn at each step, ``time_s`` the wall-clock
    time, ``scenes`` the digests of the scenes the worker holds after the job.
    """

    job_id: str
    attempt: int
    status: Status
    concretizations: tuple[ActionConcretization, ...]
    failure: RefinementFailure | None = None
    samples_per_depth: tuple[int, ...] = field(default=())
    time_s: float = 0.0
    scenes: tuple[str, ...] = ()
    version: int = PROTOCOL_VERSION

    @property
    def refined(self) -> bool:
        """Whether every step was concretized."""
        return self.status == "refined"

    def to_plain(self) -> dict:
        f = self.failure
        return {
            "v": self.version,
            "kind": "refinement-result",
            "job_id": self.job_id,
            "attempt": self.attempt,
            "status": self.status,
            "concretizations": [c.to_plain() for c in self.concretizations],
            "failure": None if f is None else {
                "depth": f.depth, "facts": list(f.facts), "reason": f.reason
            },
            "samples_per_depth": list(self.samples_per_depth),
            "time_s": self.time_s,
            "scenes": list(self.scenes),
        }

    @classmethod
    def from_plain(cls, data: Mapping) -> RefinementResult:
        _check_version(data, "refinement-result")
        try:
            f = data["failure"]
            status = data["status"]
            if status not in ("refined", "failed", "timeout", "missing-scene", "busy",
                              "crashed"):
                raise WireFormatError(f"unknown refinement status {status!r}")
            return cls(
                job_id=str(data["job_id"]),
                attempt=int(data["attempt"]),
                status=status,
                concretizations=tuple(
                    ActionConcretization.from_plain(c) for c in data["concretizations"]
                ),
                failure=None if f is None else RefinementFailure(
                    f["depth"], tuple(f["facts"]), str(f["reason"])
                ),
                samples_per_depth=tuple(int(n) for n in data["samples_per_depth"]),
                time_s=float(data["time_s"]),
                scenes=tuple(str(d) for d in data.get("scenes", ())),
            )
        except WireFormatError:
            raise
        except (KeyError, TypeError, IndexError, ValueError) as exc:
            raise WireFormatError(f"malformed refinement result: {exc!r}") from exc

    def to_msgpack(self) -> bytes:
        return msgpack.packb(self.to_plain(), use_bin_type=True)

    @classmethod
    def from_msgpack(cls, payload: bytes) -> RefinementResult:
        return cls.from_plain(_unpack(payload))


def _unpack(payload: bytes) -> Mapping:
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=False)
    except (msgpack.UnpackException, ValueError) as exc:
        raise WireFormatError(f"not a msgpack payload: {exc}") from exc
    if not isinstance(data, Mapping):
        raise WireFormatError("a payload must be a msgpack map")
    return data


def _check_version(data: Mapping, kind: str) -> None:
    if data.get("v") != PROTOCOL_VERSION:
        raise WireFormatError(
            f"unsupported {kind} protocol version {data.get('v')!r} (this side speaks "
            f"{PROTOCOL_VERSION})"
        )
    if data.get("kind", kind) != kind:
        raise WireFormatError(f"expected a {kind}, got a {data.get('kind')!r}")


def probabilities_sum_to_one(probabilities: Sequence[float], tol: float = 1e-6) -> bool:
    """Whether outcome probabilities are each in (0, 1] and sum to 1 within ``tol``."""
    return all(0.0 < p <= 1.0 for p in probabilities) and math.isclose(
        math.fsum(probabilities), 1.0, abs_tol=tol
    )
