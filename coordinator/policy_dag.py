"""The refined policy as a DAG over (abstract state, concrete state) nodes.

Every node has a concrete state: the DAG holds exactly what refinement has reached, so its size
is linear in the refined actions, never in the number of RTL paths. A node is

- ``refined``: the action it takes is concretized (:class:`RefinedEdge`); it has one child per
  named outcome of the action;
- ``frontier``: the plan acts here but the action is not refined yet; below it the policy tree is
  the plan unrolled (``coordinator.plan_eval``), not stored;
- ``replanning``: failure facts were added to its abstract state and the solver is replanning
  from it;
- ``failed``: given up on: its refinement crashed workers too often (a poison job); below it
  the plan still counts towards the goal probability, never towards coverage;
- a leaf: ``goal``, ``dead_end`` (the plan has no action: the goal is out of reach) or
  ``cutoff`` (the horizon or the depth bound ran out).

**Merging equal nodes** (the design's section 5): a child is looked up by its *arrival key*, the
abstract state the outcome leads to, the canonical key of its concrete state, its depth and
the steps left; an outcome arriving at an existing key links to that node, so its subtree is
refined once for every parent. Depth is part of the key, which keeps the graph acyclic (every edge
goes one level down), so reach probabilities flow down in depth order. Failure facts added to a node later change its abstract state, not its
arrival key: a second arrival at the same place meets the facts already learned.

**Coverage** is the probability that an execution of the policy stays on refined edges until it
reaches a goal leaf: 1 at a goal leaf, the outcome-weighted sum over children at a refined node,
0 anywhere else. Refined edges are never removed and refinement only turns frontier nodes into
refined ones, so coverage never decreases.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Literal

from common.concrete_state import ConcreteState
from common.outcome_match import MatchedOutcome
from common.refinement import ActionConcretization

NodeKind = Literal["refined", "frontier", "replanning", "failed", "goal", "dead_end", "cutoff"]
LEAF_KINDS = ("goal", "dead_end", "cutoff")


@dataclass(eq=False, slots=True)
class RefinedEdge:
    """A node's concretized action: the concretization and a child per named outcome."""

    concretization: ActionConcretization
    children: tuple[tuple[MatchedOutcome, DagNode], ...]
    job_id: str


@dataclass(eq=False, slots=True)
class DagNode:
    """One node (see the module docstring). ``plan_id`` names the PRG node whose plan governs the
    node; ``lease`` the job refining from it, if any; ``failures`` counts refinements from it that
    failed without teaching the abstraction anything."""

    id: int
    abstract: int
    concrete: ConcreteState
    depth: int
    steps_left: int | None
    plan_id: int
    kind: NodeKind
    action: int | None = None
    edge: RefinedEdge | None = None
    lease: str | None = None
    failures: int = 0
    attempts: int = 0
    estimate: tuple[float, int] | None = None
    """While replanning after new facts: the goal probability and path count the node had
    before them (what the snapshot shows until the new plan is grafted)."""
    crashed_on: list[str] = field(default_factory=list)
    """The workers whose executor a refinement from here crashed, once per crash."""
    reason: str | None = None
    """Why a ``failed`` node was given up on."""


ArrivalKey = tuple[int, tuple, int, int | None]
"""Abstract state, the concrete state's canonical key, depth, steps left."""


@dataclass(frozen=True)
class DagTotals:
    """The DAG's aggregates (see :meth:`PolicyDag.totals`); ``reach[node.id]`` is a node's reach
    probability (a view of the DAG's own list: read it before the DAG changes)."""

    coverage: float
    goal_probability: float
    refined_paths: int
    total_paths: int
    reach: Sequence[float]


FrontierValue = Callable[[DagNode], tuple[float, int]]
"""``(goal probability, RTL path count)`` of the unrolled plan below a frontier or replanning
node."""

OPEN_KINDS = ("frontier", "replanning", "failed")
"""Kinds whose value comes from the plan below them (:data:`FrontierValue`)."""


class PolicyDag:
    """The refined DAG of one problem (see the module docstring).

    The aggregates are kept as the DAG changes, so that :meth:`totals` costs the open nodes
    only, not the whole DAG: every node's reach probability and number of root paths, and
    their sums over goal leaves and over all leaves. Refining a node adds its reach to its
    children's; a child that already existed (a merge) passes the increase on to everything
    below it, in depth order. Kinds change only through :meth:`set_kind` (and :meth:`refine`).
    """

    def __init__(self, root_abstract: int, root_concrete: ConcreteState, steps_left: int | None,
                 plan_id: int, kind: NodeKind, action: int | None) -> None:
        self.nodes: list[DagNode] = []
        self._index: dict[ArrivalKey, DagNode] = {}
        self._reach: list[float] = []
        self._paths: list[int] = []
        self._open: dict[int, DagNode] = {}
        self._frontier: dict[int, DagNode] = {}
        self._values: dict[int, tuple[float, int]] = {}
        self._goal_reach = 0.0
        self._goal_paths = 0
        self._leaf_paths = 0
        self.root = self._add(root_abstract, root_concrete, 0, steps_left, plan_id, kind, action)
        self._add_reach(self.root, 1.0, 1)
        self.merges = 0
        """Outcomes that arrived at an existing node (structure refined once, used twice)."""

    def _add(self, abstract: int, concrete: ConcreteState, depth: int, steps_left: int | None,
             plan_id: int, kind: NodeKind, action: int | None) -> DagNode:
        node = DagNode(len(self.nodes), abstract, concrete, depth, steps_left, plan_id, kind, action)
        self.nodes.append(node)
        self._reach.append(0.0)
        self._paths.append(0)
        self._index[(abstract, concrete.canonical_key(), depth, steps_left)] = node
        self._enter(node)
        return node

    def find(self, abstract: int, concrete: ConcreteState, depth: int,
             steps_left: int | None) -> DagNode | None:
        """The node with this arrival key, if any."""
        return self._index.get((abstract, concrete.canonical_key(), depth, steps_left))

    # -- kinds and the aggregates ----------------------------------------------------------------

    def set_kind(self, node: DagNode, kind: NodeKind) -> None:
        """Change ``node``'s kind (the aggregates follow)."""
        if kind == node.kind:
            return
        self._leave(node)
        node.kind = kind
        self._enter(node)

    def _enter(self, node: DagNode) -> None:
        if node.kind in OPEN_KINDS:
            self._open[node.id] = node
            if node.kind == "frontier":
                self._frontier[node.id] = node
        self._count(node, self._reach[node.id], self._paths[node.id])

    def _leave(self, node: DagNode) -> None:
        self._values.pop(node.id, None)
        self._open.pop(node.id, None)
        self._frontier.pop(node.id, None)
        self._count(node, -self._reach[node.id], -self._paths[node.id])

    def _count(self, node: DagNode, reach: float, paths: int) -> None:
        """Add a leaf's share of ``reach`` and ``paths`` to the sums (other kinds: nothing)."""
        if node.kind in LEAF_KINDS:
            self._leaf_paths += paths
            if node.kind == "goal":
                self._goal_reach += reach
                self._goal_paths += paths

    def _add_reach(self, start: DagNode, reach: float, paths: int) -> None:
        """``start`` is reached with ``reach`` more probability along ``paths`` more root paths:
        so is everything below it, in proportion (one pass in depth order)."""
        pending = {start.id: [reach, paths]}
        queue = [(start.depth, start.id)]
        while queue:
            _, node_id = heapq.heappop(queue)
            more_reach, more_paths = pending.pop(node_id)
            node = self.nodes[node_id]
            self._reach[node_id] += more_reach
            self._paths[node_id] += more_paths
            self._count(node, more_reach, more_paths)
            for outcome, child in node.edge.children if node.edge is not None else ():
                share = pending.get(child.id)
                if share is None:
                    pending[child.id] = [more_reach * outcome.probability, more_paths]
                    heapq.heappush(queue, (child.depth, child.id))
                else:
                    share[0] += more_reach * outcome.probability
                    share[1] += more_paths

    # -- growing ---------------------------------------------------------------------------------

    def refine(
        self,
        node: DagNode,
        concretization: ActionConcretization,
        outcomes: tuple[MatchedOutcome, ...],
        job_id: str,
        classify: Callable[[int, int, int | None, int], tuple[NodeKind, int | None]],
    ) -> list[DagNode]:
        """Attach a refined edge to frontier ``node``: one child per outcome, each an existing node
        with the same arrival key or a new one whose kind and action ``classify(abstract, depth,
        steps_left, plan_id)`` gives. Returns the children in outcome order."""
        if node.kind != "frontier" or node.edge is not None:
            raise ValueError(f"node {node.id} is {node.kind}, not an unrefined frontier node")
        steps_left = None if node.steps_left is None else node.steps_left - 1
        children = []
        for outcome in outcomes:
            state = concretization.outcome(outcome.name).state
            child = self.find(outcome.successor, state, node.depth + 1, steps_left)
            if child is None:
                kind, action = classify(outcome.successor, node.depth + 1, steps_left, node.plan_id)
                child = self._add(outcome.successor, state, node.depth + 1, steps_left,
                                  node.plan_id, kind, action)
            else:
                self.merges += 1
            children.append(child)
        node.edge = RefinedEdge(concretization, tuple(zip(outcomes, children)), job_id)
        self.set_kind(node, "refined")
        reach, paths = self._reach[node.id], self._paths[node.id]
        for outcome, child in zip(outcomes, children):
            self._add_reach(child, reach * outcome.probability, paths)
        return children

    def frontier(self) -> Iterator[DagNode]:
        """Nodes whose action waits for refinement, in no particular order (a live view: do
        not change kinds while iterating)."""
        return iter(self._frontier.values())

    def value(self, node: DagNode, frontier_value: FrontierValue) -> tuple[float, int]:
        """``frontier_value(node)`` of an open node, computed once and kept until the node's
        kind changes (the only way its plan, abstract state or estimate change)."""
        cached = self._values.get(node.id)
        if cached is None:
            cached = self._values[node.id] = frontier_value(node)
        return cached

    def totals(self, frontier_value: FrontierValue) -> DagTotals:
        """Coverage, goal probability of the current policy, refined and total RTL path counts,
        and every node's reach probability; ``frontier_value`` values the open nodes."""
        open_value, open_paths = 0.0, 0
        for node in self._open.values():
            probability, count = self.value(node, frontier_value)
            open_value += self._reach[node.id] * probability
            open_paths += self._paths[node.id] * count
        return DagTotals(self._goal_reach, self._goal_reach + open_value, self._goal_paths,
                         self._leaf_paths + open_paths, self._reach)

    def refined_edges(self) -> int:
        return sum(1 for n in self.nodes if n.edge is not None)
