"""The policy file ``stamp-policy/2``: a refined policy tree as self-contained JSON.

A program with PyBullet and the file alone can replay and check the policy (``workers.validate``
does, ``stamp validate`` runs it). The format is documented in ``docs/policy-format.md``; this
module is its reader and writer and holds no geometry (no PyBullet: ``common/`` never imports it).

In short: the file holds the scene (bodies and robot, as :meth:`common.scene.Scene.to_plain`
writes them), the goal (abstract atoms and geometric conditions a replayed leaf state must meet)
and the policy as nodes. A node is either a leaf (``goal``, ``dead_end``, ``cutoff`` or
``open``: the policy goes on below it but nothing below it is in the file) or has an edge: the
ground action, whether it is refined, its values and joint-space trajectory (segments), and its
outcomes, each with a probability, an abstract effect, the motion only it makes (a drift) and a
child node. Nodes may be shared (a
DAG, the design's merged equal nodes); cycles are refused.

:func:`read_policy` checks the structure (types, required fields, references) and raises
:class:`PolicyFormatError` naming the file and the field (``nodes[3].edge.outcomes[1].child``).
It does not check what only a replay can (collisions, continuity) nor whether probabilities sum
to 1: that is validation, reported by ``workers.validate`` as errors of the policy.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any, Literal

from common.concrete_state import ConcreteState, HeldObject, Pose
from common.files import write_atomically
from common.problem import Goal, GoalCondition
from common.text import printable
from common.refinement import (
    ActionConcretization,
    ActionRef,
    Effect,
    RefinementJob,
    RefinementResult,
    Segment,
    Value,
)
from common.scene import Resource, Scene, Stability, body_from_plain, robot_from_plain

FORMAT = "stamp-policy/2"
"""The ``format`` field of every file this module writes."""
FORMAT_V1 = "stamp-policy/1"
"""The previous version, still read: no outcome motions, no resources, and a base yaw that
interpolates linearly (version 2 turns it the shorter way, :mod:`common.straight_motion`)."""
READABLE_FORMATS = (FORMAT, FORMAT_V1)

LeafKind = Literal["goal", "dead_end", "cutoff", "open"]
LEAF_KINDS: tuple[str, ...] = ("goal", "dead_end", "cutoff", "open")

CONVENTIONS = {
    "units": "metres, radians",
    "quaternion": "x, y, z, w",
    "pose": "[px, py, pz, qx, qy, qz, qw]",
    "configuration": "base coordinates (mobile: x, y, yaw; flying: x, y, z, yaw), then the "
    "scene robot's active_joints in order",
    "interpolation": "straight (coordinate-wise linear) between consecutive waypoints; a "
    "base yaw turns the shorter way, wrapping at +-pi",
    "grasp": "pose of the held object in the end-effector (robot.ee_link) frame",
}
"""Informational block written into every file (readers ignore it)."""


class PolicyFormatError(ValueError):
    """A policy file that cannot be read: unreadable, not JSON, or a field of the wrong shape.

    ``source`` names the file, ``field`` the JSON path of the offending field (``None`` when the
    file as a whole is the problem).
    """

    def __init__(self, source: str, field_path: str | None, message: str) -> None:
        self.source = source
        self.field = field_path
        self.message = message
        where = f"{source}: {field_path}" if field_path else source
        super().__init__(printable(f"{where}: {message}"))


# -- the model ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PolicyOutcome:
    """One outcome of an edge: name, probability, abstract effect, and the child node's id."""

    name: str
    probability: float
    effect: Effect
    child: int
    segments: tuple[Segment, ...] = ()
    """The motion only this outcome makes after the edge's trajectory (a drift), or none."""


@dataclass(frozen=True)
class PolicyEdge:
    """The action taken at a node. ``refined`` edges have values and a trajectory (``segments``,
    starting at the node's configuration); an unrefined edge has neither yet."""

    action: ActionRef
    refined: bool
    values: tuple[tuple[str, Value], ...]
    segments: tuple[Segment, ...]
    outcomes: tuple[PolicyOutcome, ...]


@dataclass(frozen=True)
class PolicyNode:
    """A node: its concrete state (``None`` until the edge above it is refined), its abstract
    atoms (``None`` if the file does not give them), and either a ``leaf`` kind or an ``edge``."""

    id: int
    state: ConcreteState | None
    atoms: tuple[str, ...] | None
    leaf: LeafKind | None = None
    edge: PolicyEdge | None = None


@dataclass(frozen=True)
class PolicyFile:
    """A whole policy file (see the module docstring and ``docs/policy-format.md``)."""

    scene: Scene
    goal: Goal
    root: int
    nodes: tuple[PolicyNode, ...]
    problem: tuple[tuple[str, str], ...] = ()
    stats: tuple[tuple[str, Any], ...] = field(default=())
    format: str = FORMAT

    @property
    def wrapped(self) -> tuple[int, ...]:
        """The configuration coordinates that wrap at ``±pi`` in this file's straight motions
        (none in a version 1 file)."""
        return () if self.format == FORMAT_V1 else self.scene.robot.wrapped

    def node(self, node_id: int) -> PolicyNode:
        """The node with id ``node_id``; ``KeyError`` if none."""
        return self.index[node_id]

    @cached_property
    def index(self) -> dict[int, PolicyNode]:
        """Nodes by id (computed once; the file is immutable)."""
        return {n.id: n for n in self.nodes}


# -- paths ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class FilePath:
    """An RTL path of a policy file: node ids from the root, outcome names taken, probability."""

    nodes: tuple[int, ...]
    outcomes: tuple[str, ...]
    probability: float

    def label(self) -> str:
        """``n0 -ok-> n1 -ok-> n3``: how error messages name a path."""
        parts = [f"n{self.nodes[0]}"]
        for outcome, node in zip(self.outcomes, self.nodes[1:]):
            parts.append(f"-{outcome}-> n{node}")
        return " ".join(parts)


def iter_paths(policy: PolicyFile) -> Iterator[FilePath]:
    """Every RTL path, depth first, outcomes in file order (path ``N`` of ``stamp render``).

    Their number can be exponential in the depth of a DAG; take what you need lazily.
    """
    index = policy.index
    stack = [(policy.root, (policy.root,), (), 1.0)]
    while stack:
        node_id, nodes, outcomes, prob = stack.pop()
        edge = index[node_id].edge
        if edge is None:
            yield FilePath(nodes, outcomes, prob)
            continue
        for o in reversed(edge.outcomes):
            stack.append((o.child, nodes + (o.child,), outcomes + (o.name,), prob * o.probability))


# -- writing ----------------------------------------------------------------------------------------


def _value_to_plain(value: Value) -> Any:
    return value if isinstance(value, str) else list(value)


def _outcome_to_plain(o: PolicyOutcome) -> dict:
    data = {"name": o.name, "probability": o.probability, "effect": o.effect.to_plain(),
            "child": o.child}
    if o.segments:
        data["segments"] = [s.to_plain() for s in o.segments]
    return data


def node_to_plain(n: PolicyNode) -> dict:
    """The JSON object of one node, as the file has it (``nodes[i]``)."""
    edge = None
    if n.edge is not None:
        e = n.edge
        edge = {
            "action": e.action.to_plain(),
            "name": e.action.name,
            "refined": e.refined,
            "values": [[k, _value_to_plain(v)] for k, v in e.values],
            "segments": [s.to_plain() for s in e.segments],
            "outcomes": [_outcome_to_plain(o) for o in e.outcomes],
        }
    return {
        "id": n.id,
        "atoms": None if n.atoms is None else list(n.atoms),
        "state": None if n.state is None else n.state.to_plain(),
        "leaf": n.leaf,
        "edge": edge,
    }


def policy_to_plain(policy: PolicyFile) -> dict:
    """The JSON object of ``policy`` (see ``docs/policy-format.md``)."""
    nodes = [node_to_plain(n) for n in policy.nodes]
    return {
        "format": FORMAT,
        "problem": dict(policy.problem),
        "conventions": CONVENTIONS,
        "scene": policy.scene.to_plain(),
        "goal": policy.goal.to_plain(),
        "root": policy.root,
        "nodes": nodes,
        "stats": dict(policy.stats),
    }


def write_policy(policy: PolicyFile, path: str | Path) -> None:
    """Write ``policy`` as JSON to ``path``, atomically (floats written exactly: Python's
    shortest repr); ``OSError`` if it cannot be written."""
    text = json.dumps(policy_to_plain(policy), indent=1, allow_nan=False)
    write_atomically(path, (text + "\n").encode())


# -- reading ----------------------------------------------------------------------------------------


class _Fields:
    """Typed access to a JSON value with the field path kept for error messages."""

    def __init__(self, source: str, path: str, value: Any) -> None:
        self.source, self.path, self.value = source, path, value

    def fail(self, message: str, sub: str | None = None) -> PolicyFormatError:
        return PolicyFormatError(self.source, self._join(sub) if sub else self.path, message)

    def _join(self, key: str | int) -> str:
        if isinstance(key, int):
            return f"{self.path}[{key}]"
        return f"{self.path}.{key}" if self.path else key

    def get(self, key: str, *, optional: bool = False) -> _Fields:
        if not isinstance(self.value, Mapping):
            raise self.fail("must be an object")
        if key not in self.value:
            if optional:
                return _Fields(self.source, self._join(key), None)
            raise self.fail("missing field", key)
        return _Fields(self.source, self._join(key), self.value[key])

    def items(self) -> list[_Fields]:
        if not isinstance(self.value, list):
            raise self.fail("must be a list")
        return [_Fields(self.source, self._join(i), v) for i, v in enumerate(self.value)]

    def string(self) -> str:
        if not isinstance(self.value, str):
            raise self.fail("must be a string")
        return self.value

    def integer(self) -> int:
        if isinstance(self.value, bool) or not isinstance(self.value, int):
            raise self.fail("must be an integer")
        return self.value

    def number(self) -> float:
        if isinstance(self.value, bool) or not isinstance(self.value, int | float):
            raise self.fail("must be a number")
        if not math.isfinite(self.value):
            raise self.fail("must be finite")
        return float(self.value)

    def boolean(self) -> bool:
        if not isinstance(self.value, bool):
            raise self.fail("must be true or false")
        return self.value

    def numbers(self, length: int | None = None) -> tuple[float, ...]:
        values = tuple(f.number() for f in self.items())
        if length is not None and len(values) != length:
            raise self.fail(f"must hold {length} numbers, not {len(values)}")
        return values

    def strings(self) -> tuple[str, ...]:
        return tuple(f.string() for f in self.items())

    def convert(self, fn):
        """``fn(value)``, its exceptions turned into a format error at this field."""
        try:
            return fn(self.value)
        except (KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            detail = f"missing {exc}" if isinstance(exc, KeyError) else str(exc)
            raise self.fail(f"malformed ({detail})") from None


def _read_scene(f: _Fields) -> Scene:
    """The scene, each body and the robot read on their own, so an error names which."""
    bodies = tuple(b.convert(body_from_plain) for b in f.get("bodies").items())
    robot = f.get("robot").convert(robot_from_plain)
    metadata = f.get("metadata", optional=True)
    listed = f.get("resources", optional=True)
    resources = () if listed.value is None else tuple(
        r.convert(Resource.from_plain) for r in listed.items())
    check = f.get("stability", optional=True)
    stability = None if check.value is None else check.convert(Stability.from_plain)
    return f.convert(lambda _: Scene(bodies, robot, tuple(
        (str(k), str(v)) for k, v in (metadata.value or ())), resources, stability))


def _read_goal(f: _Fields) -> Goal:
    atoms = f.get("atoms").strings()
    conditions = []
    for c in f.get("conditions").items():
        kind = c.get("type").string()
        if kind == "in_region":
            conditions.append(
                GoalCondition(
                    "in_region",
                    object=c.get("object").string(),
                    low=c.get("low").numbers(3),  # type: ignore[arg-type]
                    high=c.get("high").numbers(3),  # type: ignore[arg-type]
                )
            )
        elif kind == "held":
            conditions.append(GoalCondition("held", object=c.get("object").string()))
        elif kind == "hand_empty":
            conditions.append(GoalCondition("hand_empty"))
        elif kind == "flag":
            conditions.append(
                GoalCondition("flag", name=c.get("name").string(), value=c.get("value").value)
            )
        else:
            raise c.fail(f"unknown goal condition type {kind!r}", "type")
    return Goal(atoms, tuple(conditions))


def _read_held(f: _Fields) -> HeldObject | None:
    if f.value is None:
        return None
    parts = f.items()
    if len(parts) != 2:
        raise f.fail("must be null or [object name, grasp pose]")
    return HeldObject(parts[0].string(), Pose.from_list(parts[1].numbers(7)))


def _read_segments(f: _Fields) -> tuple[Segment, ...]:
    segments = []
    for s in f.items():
        path = tuple(q.numbers() for q in s.get("path").items())
        if not path:
            raise s.fail("a segment needs at least one waypoint", "path")
        segments.append(Segment(path, _read_held(s.get("held"))))
    return tuple(segments)


def _read_edge(f: _Fields) -> PolicyEdge:
    action = f.get("action")
    ref = ActionRef(action.get("schema").string(), action.get("args").strings())
    values: list[tuple[str, Value]] = []
    for v in f.get("values").items():
        pair = v.items()
        if len(pair) != 2:
            raise v.fail("must be [name, value]")
        raw = pair[1]
        values.append((pair[0].string(), raw.string() if isinstance(raw.value, str) else raw.numbers()))
    segments = _read_segments(f.get("segments"))
    outcomes = []
    for o in f.get("outcomes").items():
        effect = o.get("effect")
        drift = o.get("segments", optional=True)
        outcomes.append(
            PolicyOutcome(
                o.get("name").string(),
                o.get("probability").number(),
                Effect(effect.get("add").strings(), effect.get("delete").strings()),
                o.get("child").integer(),
                () if drift.value is None else _read_segments(drift),
            )
        )
    if not outcomes:
        raise f.fail("an edge needs at least one outcome", "outcomes")
    refined = f.get("refined").boolean()
    if refined and not segments:
        raise f.fail("a refined edge needs a trajectory", "segments")
    return PolicyEdge(ref, refined, tuple(values), tuple(segments), tuple(outcomes))


def _read_node(f: _Fields) -> PolicyNode:
    node_id = f.get("id").integer()
    atoms_f = f.get("atoms", optional=True)
    atoms = None if atoms_f.value is None else atoms_f.strings()
    state_f = f.get("state")
    state = None if state_f.value is None else state_f.convert(ConcreteState.from_plain)
    leaf_f = f.get("leaf")
    leaf = None if leaf_f.value is None else leaf_f.string()
    if leaf is not None and leaf not in LEAF_KINDS:
        raise leaf_f.fail(f"must be null or one of {', '.join(LEAF_KINDS)}")
    edge_f = f.get("edge")
    edge = None if edge_f.value is None else _read_edge(edge_f)
    if (leaf is None) == (edge is None):
        raise f.fail("a node has either a leaf kind or an edge, not both nor neither")
    return PolicyNode(node_id, state, atoms, leaf, edge)  # type: ignore[arg-type]


def _check_graph(source: str, root: int, nodes: Sequence[PolicyNode]) -> None:
    """Unique ids, known children, root present, no cycles (the policy is a DAG)."""
    position = {}
    for i, n in enumerate(nodes):
        if n.id in position:
            raise PolicyFormatError(source, f"nodes[{i}].id", f"duplicate node id {n.id}")
        position[n.id] = i
    if root not in position:
        raise PolicyFormatError(source, "root", f"no node has id {root}")
    for n in nodes:
        for j, o in enumerate(n.edge.outcomes if n.edge else ()):
            if o.child not in position:
                raise PolicyFormatError(
                    source, f"nodes[{position[n.id]}].edge.outcomes[{j}].child",
                    f"no node has id {o.child}",
                )
    # Cycle check by iterative DFS colouring.
    index = {n.id: n for n in nodes}
    colour: dict[int, int] = {}
    for start in index:
        if start in colour:
            continue
        stack = [(start, 0)]
        colour[start] = 1
        while stack:
            node_id, k = stack.pop()
            edge = index[node_id].edge
            children = [o.child for o in edge.outcomes] if edge else []
            if k < len(children):
                stack.append((node_id, k + 1))
                child = children[k]
                if colour.get(child) == 1:
                    raise PolicyFormatError(
                        source, f"nodes[{position[node_id]}].edge",
                        f"cycle through node {child}: a policy is a tree or a DAG",
                    )
                if child not in colour:
                    colour[child] = 1
                    stack.append((child, 0))
            else:
                colour[node_id] = 2


def _check_dimensions(source: str, scene: Scene, nodes: Sequence[PolicyNode]) -> None:
    """Every node's robot configuration and every waypoint has the robot's dimension."""
    robot = scene.robot
    for i, n in enumerate(nodes):
        if n.state is not None:
            try:
                size = len(robot.vector_from_config(n.state.robot))
            except ValueError as exc:
                raise PolicyFormatError(source, f"nodes[{i}].state.robot", str(exc)) from None
            if size != robot.dimension:
                raise PolicyFormatError(
                    source, f"nodes[{i}].state.robot",
                    f"{size} values, but the robot {robot.name!r} has {robot.dimension}")
        pieces = [(f"nodes[{i}].edge.segments", n.edge.segments)] if n.edge else []
        for m, o in enumerate(n.edge.outcomes if n.edge else ()):
            pieces.append((f"nodes[{i}].edge.outcomes[{m}].segments", o.segments))
        for where, segments in pieces:
            for j, segment in enumerate(segments):
                for k, q in enumerate(segment.path):
                    if len(q) != robot.dimension:
                        raise PolicyFormatError(
                            source, f"{where}[{j}].path[{k}]",
                            f"{len(q)} values, but the robot {robot.name!r} has "
                            f"{robot.dimension}")


def _first_non_finite(data: Any) -> str | None:
    """The field path of the first number in ``data`` that is not finite (NaN, infinite),
    or ``None`` (walked without recursion: a file may be nested deeply)."""
    stack: list[tuple[str, Any]] = [("", data)]
    while stack:
        path, value = stack.pop()
        if isinstance(value, float) and not math.isfinite(value):
            return path or "(the file)"
        if isinstance(value, dict):
            stack.extend((f"{path}.{k}" if path else str(k), v) for k, v in value.items())
        elif isinstance(value, list):
            stack.extend((f"{path}[{i}]", v) for i, v in enumerate(value))
    return None


def policy_from_plain(data: Any, source: str = "<policy>") -> PolicyFile:
    """Read the JSON object of a policy file; :class:`PolicyFormatError` names the bad field."""
    top = _Fields(source, "", data)
    if not isinstance(data, Mapping):
        raise PolicyFormatError(source, None, "a policy file is a JSON object")
    bad = _first_non_finite(data)
    if bad is not None:
        raise PolicyFormatError(source, bad, "every number must be finite (not NaN or "
                                             "infinite)")
    fmt = data.get("format")
    if fmt not in READABLE_FORMATS:
        raise PolicyFormatError(source, "format", f"expected {FORMAT!r} (or {FORMAT_V1!r}), "
                                                  f"got {fmt!r}")
    scene = _read_scene(top.get("scene"))
    goal = _read_goal(top.get("goal"))
    root = top.get("root").integer()
    nodes = tuple(_read_node(n) for n in top.get("nodes").items())
    _check_graph(source, root, nodes)
    _check_dimensions(source, scene, nodes)
    problem_f = top.get("problem", optional=True)
    problem = problem_f.value or {}
    if not isinstance(problem, Mapping):
        raise problem_f.fail("must be an object")
    stats_f = top.get("stats", optional=True)
    stats = stats_f.value or {}
    if not isinstance(stats, Mapping):
        raise stats_f.fail("must be an object")
    return PolicyFile(
        scene,
        goal,
        root,
        nodes,
        tuple((str(k), str(v)) for k, v in problem.items()),
        tuple(stats.items()),
        fmt,
    )


def read_policy(path: str | Path) -> PolicyFile:
    """Read and structurally check a policy file (see :func:`policy_from_plain`)."""
    source = str(path)
    try:
        text = Path(path).read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise PolicyFormatError(source, None, f"cannot read the file ({exc})") from None
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PolicyFormatError(
            source, None, f"not JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}"
        ) from None
    except RecursionError:
        raise PolicyFormatError(source, None, "not a policy file: its JSON is nested too "
                                              "deeply") from None
    return policy_from_plain(data, source)


# -- building from a refinement -------------------------------------------------------------------


def policy_from_path(
    job: RefinementJob,
    result: RefinementResult,
    *,
    goal: Goal,
    root_atoms: Sequence[str] | None = None,
    leaf: LeafKind = "goal",
) -> PolicyFile:
    """The policy file of one refined RTL path (the coordinator writes whole trees; this is
    the single-path case, used by tests, examples and ``stamp render`` demos).

    Nodes: the job's start state, then for each refined step one child per outcome; the child of
    the outcome the path follows carries on, the others are ``open`` leaves (their states are
    known, nothing below them is refined). The last followed child is a ``leaf`` leaf when the
    whole path is refined, else ``open``. With ``root_atoms``, every node's abstract atoms are
    the root's with the outcome effects applied along the way.
    """
    nodes: list[PolicyNode] = []
    atoms = None if root_atoms is None else tuple(sorted(root_atoms))
    current_id, current_state, current_atoms = 0, job.start, atoms
    next_id = 1
    pending: list[PolicyNode] = []
    for step, conc in zip(job.steps, result.concretizations):
        outcome_nodes = []
        follow = None
        for o in conc.outcomes:
            child_atoms = None if current_atoms is None else o.effect.apply(current_atoms)
            outcome_nodes.append((o, next_id, child_atoms))
            if o.name == step.outcome:
                follow = (next_id, o.state, child_atoms)
            next_id += 1
        if follow is None:
            raise ValueError(f"{conc.action.name} has no outcome {step.outcome!r}")
        edge = _edge_of(conc, [(o, child) for o, child, _ in outcome_nodes])
        nodes.append(PolicyNode(current_id, current_state, current_atoms, None, edge))
        for o, child, child_atoms in outcome_nodes:
            if o.name != step.outcome:
                pending.append(PolicyNode(child, o.state, child_atoms, "open"))
        current_id, current_state, current_atoms = follow
    final_leaf: LeafKind = leaf if result.refined else "open"
    nodes.append(PolicyNode(current_id, current_state, current_atoms, final_leaf))
    nodes.extend(pending)
    nodes.sort(key=lambda n: n.id)
    problem = (("key", job.problem_key), ("domain", job.domain), ("job_id", job.job_id))
    return PolicyFile(job.scene, goal, 0, tuple(nodes), problem)


def _edge_of(conc: ActionConcretization, children: Sequence[tuple[Any, int]]) -> PolicyEdge:
    return PolicyEdge(
        conc.action,
        True,
        conc.values,
        conc.segments,
        tuple(PolicyOutcome(o.name, o.probability, o.effect, child, o.segments)
              for o, child in children),
    )
