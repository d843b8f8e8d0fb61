"""The plan refinement graph (PRG): the abstract models tried so far and why each was made.

A PRG node is an abstract model (the state a plan was computed from: the initial abstract state,
or a policy-tree node's state with the failure facts learned there) and the plan the solver
found for it; its policy tree is the part of the refined DAG (``coordinator.policy_dag``) whose
nodes it governs (``DagNode.plan_id``). A PRG edge from a parent model to a child records the
partial refinement that led there (the job, and the depth its refinement reached) and the
failure reason (the facts added, in words too); an exploration step makes a child whose edge
says which action it tried instead.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from coordinator.abstract_model import Plan


@dataclass(frozen=True)
class PrgEdge:
    """Why a model was made from its parent: the refinement job and depth that failed (or the
    exploration step), the facts added, and a human-readable reason."""

    parent: int
    job_id: str | None
    depth: int | None
    facts: tuple[str, ...]
    reason: str


@dataclass
class PrgNode:
    """A model: the PRG id, the DAG node it was planned at, its abstract state, its plan."""

    id: int
    dag_node: int
    state: int
    plan: Plan | None = None
    edge: PrgEdge | None = None


@dataclass
class PlanRefinementGraph:
    """All models of one problem, in the order they were made."""

    nodes: list[PrgNode] = field(default_factory=list)

    def add(self, dag_node: int, state: int, edge: PrgEdge | None = None) -> PrgNode:
        """A new model (its plan comes when the solver answers)."""
        node = PrgNode(len(self.nodes), dag_node, state, None, edge)
        self.nodes.append(node)
        return node

    def plan(self, node_id: int) -> Plan:
        plan = self.nodes[node_id].plan
        if plan is None:
            raise LookupError(f"PRG node {node_id} has no plan yet")
        return plan

    def __len__(self) -> int:
        return len(self.nodes)

    def to_plain(self) -> list[dict]:
        """The graph as JSON-able rows (for the policy file's stats and the HTTP API)."""
        rows = []
        for n in self.nodes:
            e = n.edge
            rows.append({
                "id": n.id,
                "dag_node": n.dag_node,
                "goal_probability": None if n.plan is None else n.plan.goal_probability,
                "parent": None if e is None else e.parent,
                "job_id": None if e is None else e.job_id,
                "depth": None if e is None else e.depth,
                "facts": [] if e is None else list(e.facts),
                "reason": "" if e is None else e.reason,
            })
        return rows
