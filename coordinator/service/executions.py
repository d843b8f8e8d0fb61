"""Executions: a robot acting on a policy while it is still being refined.

An :class:`Execution` follows one problem's policy from its root: it starts once the problem's
coverage reaches its ``start_at``, then at each node hands out the refined action there (its
trajectory and its outcomes, in the policy file's node form), and moves to the child of the
outcome the robot reports. At a node that is not refined yet it says so and waits. While an
execution is at a node, its problem refines only what lies below the nodes its executions are
at (:attr:`coordinator.solve_state.SolveState.focus`): the branches no robot can reach any more
wait, unless an execution asks for the whole policy (``whole_policy``).

``start_at`` is a fraction of the goal probability (the most the policy can ever cover: 0.9 in
aircraft inspection, where the sensor may miss a fault every time): 0.6 starts once 60% of what
can be covered is. An execution closed (``DELETE``), or not heard from for
:data:`IDLE_S`, no longer holds its problem's refinement to its branch.

The live policy is read in the scheduler's thread (the routes call through
:meth:`coordinator.service.runtime.Service`); once the problem has ended, from its final
policy (the solve's DAG kept by the execution, or the stored policy file).
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from typing import Any

from common.policy_file import PolicyFile, PolicyNode, node_to_plain
from coordinator.policy_export import policy_node
from coordinator.solve_state import SolveState
from coordinator.solve_types import COVERAGE_TOL

LEAVES = ("goal", "dead_end", "cutoff")
IDLE_S = 300.0
"""Seconds an execution may go without a request before its focus lapses (a robot that has
gone away must not hold the refinement of the rest of the policy back)."""


class ExecutionError(ValueError):
    """A request the execution cannot take in its state (the HTTP layer answers 409)."""


@dataclass
class Execution:
    """One robot's run through a problem's policy (see the module docstring)."""

    id: str
    problem: str
    start_at: float
    whole_policy: bool
    created_at: float = field(default_factory=time.time)
    node: int | None = None
    """The DAG node the robot is at (``None`` before it starts)."""
    status: str = "waiting"
    """``waiting`` (for coverage, or for its node to be refined), ``acting``, ``done``."""
    leaf: str | None = None
    coverage_at_start: float | None = None
    history: list[dict[str, Any]] = field(default_factory=list)
    waits: list[dict[str, Any]] = field(default_factory=list)
    waiting_since: float | None = None
    waiting_for: str | None = None
    touched: float = field(default_factory=time.time)
    """When a request last came for it."""
    state: SolveState | None = None
    policy: PolicyFile | None = None
    lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    def to_plain(self) -> dict[str, Any]:
        return {"id": self.id, "problem": self.problem, "start_at": self.start_at,
                "whole_policy": self.whole_policy, "status": self.status, "node": self.node,
                "leaf": self.leaf, "reached_goal": None if self.status != "done"
                else self.leaf == "goal", "coverage_at_start": self.coverage_at_start,
                "history": list(self.history), "waits": list(self.waits),
                "created_at": self.created_at}


class Executions:
    """The service's executions, by id, under one lock (see the module docstring)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._by_id: dict[str, Execution] = {}
        self._count = 0

    def open(self, problem: str, start_at: float, whole_policy: bool,
             state: SolveState | None, policy: PolicyFile | None) -> Execution:
        with self._lock:
            self._count += 1
            execution = Execution(f"e{self._count}", problem, start_at, whole_policy,
                                  state=state, policy=policy)
            self._by_id[execution.id] = execution
            return execution

    def get(self, eid: str) -> Execution | None:
        with self._lock:
            return self._by_id.get(eid)

    def of_problem(self, problem: str) -> list[Execution]:
        with self._lock:
            return [e for e in self._by_id.values() if e.problem == problem]


def focus_of(executions: list[Execution]) -> frozenset[int] | None:
    """The focus their problem's solve should have: the nodes of the executions at one, or
    ``None`` (refine everything) when none is or one asks for the whole policy. Executions that
    are done or idle for :data:`IDLE_S` do not count."""
    now = time.time()
    live = [e for e in executions if e.status != "done" and now - e.touched < IDLE_S]
    if not live or any(e.whole_policy for e in live):
        return None
    nodes = frozenset(e.node for e in live if e.node is not None)
    return nodes or None


def _node(execution: Execution, node_id: int) -> PolicyNode:
    if execution.policy is not None:
        return execution.policy.index[node_id]
    assert execution.state is not None and execution.state.dag is not None
    return policy_node(execution.state, execution.state.dag.nodes[node_id])


def _root(execution: Execution) -> int | None:
    if execution.policy is not None:
        return execution.policy.root
    dag = execution.state.dag if execution.state is not None else None
    return None if dag is None else dag.root.id


def _coverage(execution: Execution) -> tuple[float, float]:
    """The policy's coverage and goal probability."""
    if execution.policy is not None:
        stats = dict(execution.policy.stats)
        return float(stats.get("coverage", 0.0)), float(stats.get("goal_probability", 1.0))
    assert execution.state is not None
    snap = execution.state.snapshot()
    return snap.coverage, snap.goal_probability


def step(execution: Execution, now: float | None = None) -> dict[str, Any]:
    """What the robot does next: ``act`` (the node's refined action), ``done`` (a leaf), or
    ``waiting`` (coverage below ``start_at``, or the node not refined yet). Call it where the
    policy may be read (module docstring)."""
    now = time.time() if now is None else now
    if execution.status == "done":
        return _done(execution)
    if execution.node is None:
        coverage, goal = _coverage(execution)
        root = _root(execution)
        if root is None or goal <= 0.0 or coverage < execution.start_at * goal - COVERAGE_TOL:
            return _waiting(execution, root, now, "coverage", f"coverage {coverage:.3f} is "
                            f"below start_at {execution.start_at:g} of the goal probability "
                            f"{goal:.3f}")
        execution.node = root
        execution.coverage_at_start = coverage
    node = _node(execution, execution.node)
    if node.leaf in LEAVES:
        execution.status, execution.leaf = "done", node.leaf
        _end_wait(execution, now)
        return _done(execution)
    if node.edge is None or not node.edge.refined:
        return _waiting(execution, execution.node, now, "refinement",
                        f"node n{execution.node} is not refined yet")
    waited = _end_wait(execution, now)
    execution.status = "acting"
    plain = node_to_plain(node)
    edge = plain["edge"]
    return {"status": "act", "execution": execution.id, "node": execution.node,
            "action": {"name": edge["name"], **edge["action"]}, "segments": edge["segments"],
            "outcomes": [{"name": o["name"], "probability": o["probability"],
                          "segments": o.get("segments", [])} for o in edge["outcomes"]],
            "state": plain["state"], "waited_s": waited}


def close(execution: Execution, now: float | None = None) -> None:
    """End the execution where it is (the robot stops): ``done`` with leaf ``closed``."""
    now = time.time() if now is None else now
    _end_wait(execution, now)
    execution.status, execution.leaf = "done", execution.leaf or "closed"


def observe(execution: Execution, outcome: str, now: float | None = None) -> None:
    """Move ``execution`` along the outcome the robot observed; :class:`ExecutionError` when it
    has ended, is not at a refined action, or the action has no such outcome."""
    now = time.time() if now is None else now
    if execution.status == "done":
        raise ExecutionError(f"execution {execution.id} has ended ({execution.leaf})")
    if execution.node is None or execution.status != "acting":
        raise ExecutionError(f"execution {execution.id} has no action to observe yet (it is "
                             "waiting: ask for its next step)")
    node = _node(execution, execution.node)
    assert node.edge is not None
    names = [o.name for o in node.edge.outcomes]
    match = next((o for o in node.edge.outcomes if o.name == outcome), None)
    if match is None:
        raise ExecutionError(f"outcome {outcome!r} is not one the model predicts for "
                             f"{node.edge.action.name} at node n{node.id} (outcomes: "
                             f"{', '.join(names)})")
    execution.history.append({"node": node.id, "action": node.edge.action.name,
                              "outcome": outcome, "child": match.child, "t": now})
    execution.node = match.child
    execution.status = "waiting"


def _waiting(execution: Execution, node: int | None, now: float, kind: str, reason: str
             ) -> dict[str, Any]:
    """A ``waiting`` answer; the wait (for ``coverage`` to reach ``start_at``, or for the
    node's ``refinement``) starts now unless it runs already."""
    execution.status = "waiting"
    if execution.waiting_since is None:
        execution.waiting_since, execution.waiting_for = now, kind
    return {"status": "waiting", "execution": execution.id, "node": node, "for": kind,
            "reason": reason, "waited_s": now - execution.waiting_since}


def _end_wait(execution: Execution, now: float) -> float:
    """Close the running wait (recorded in ``waits``); how long it was."""
    if execution.waiting_since is None:
        return 0.0
    waited = now - execution.waiting_since
    execution.waits.append({"node": execution.node, "for": execution.waiting_for,
                            "waited_s": waited})
    execution.waiting_since = execution.waiting_for = None
    return waited


def _done(execution: Execution) -> dict[str, Any]:
    node = _node(execution, execution.node) if execution.node is not None else None
    return {"status": "done", "execution": execution.id, "node": execution.node,
            "leaf": execution.leaf, "reached_goal": execution.leaf == "goal",
            "state": None if node is None or node.state is None else node.state.to_plain()}

