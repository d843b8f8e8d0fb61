"""Merging a worker's answer into the refined DAG, and choosing where the next job starts.

:func:`merge_result` applies one answer to the DAG and says what it taught (a failed try, new
failure facts at a node); the solve state acts on that (counts, replans). :func:`choose` picks
the frontier node the next job refines from. Both are free of the loop: no dispatching, no
clocks, no solver calls.

A job owns its start node and the nodes its own merge creates; when a step arrives at a node that
existed before (an equal node reached another way), that node keeps its own life (it may be
leased to another job), so the merge stops there, and so do the job's failure facts.
"""

from __future__ import annotations

import heapq
import random
from collections.abc import Callable, Iterable
from dataclasses import dataclass

from common.refinement import RefinementJob, RefinementResult
from coordinator.abstract_model import AbstractModel
from coordinator.plan_eval import PathStepRef
from coordinator.policy_dag import DagNode, NodeKind, PolicyDag

Classify = Callable[[int, int, int | None, int], tuple[NodeKind, int | None]]


@dataclass
class Lease:
    """A job in flight: the node it refines from and the path it follows."""

    job: RefinementJob
    node: DagNode
    path: list[PathStepRef]


@dataclass(frozen=True)
class Merged:
    """What one answer did.

    - ``unusable``: why the answer could not be merged at all (``None``: it could);
    - ``refined_actions``: steps merged as refined edges;
    - ``failed``: the answer did not refine its whole path;
    - ``failed_try``: the node whose failure counter the answer raises (a failure that taught
      nothing, or an unusable answer), if any;
    - ``facts_at``: the frontier node the failure facts were reported at (the next node the
      merge reached, still a frontier node it owns), with the facts, when there are facts to
      learn there.
    """

    unusable: str | None = None
    refined_actions: int = 0
    failed: bool = False
    failed_try: DagNode | None = None
    facts_at: tuple[DagNode, tuple[str, ...]] | None = None


def malformed(model: AbstractModel, result: RefinementResult, lease: Lease) -> str | None:
    """Why a worker's answer cannot be merged as it stands (``None``: it can): each
    concretization must be of its step's action and name exactly the outcomes the abstract
    model expects, a ``refined`` answer must concretize every step, and a failure depth must
    match the prefix it comes with."""
    concs = result.concretizations
    if len(concs) > len(lease.path):
        return f"{len(concs)} concretizations for {len(lease.path)} steps"
    if result.refined and len(concs) != len(lease.path):
        return f"refined, but {len(concs)} concretizations for {len(lease.path)} steps"
    failure = result.failure
    if not result.refined and failure is not None and failure.depth is not None and (
        failure.depth != len(concs)
    ):
        return f"failure at depth {failure.depth} after {len(concs)} concretizations"
    state = lease.node.abstract
    for i, (conc, step) in enumerate(zip(concs, lease.path)):
        expected = model.action_ref(step.action)
        if conc.action != expected:
            return f"step {i}: a concretization of {conc.action.name}, not {expected.name}"
        outcomes = model.outcomes(state, step.action)
        names = sorted(o.name for o in outcomes)
        if sorted(o.name for o in conc.outcomes) != names:
            return (f"step {i}: outcomes {sorted(o.name for o in conc.outcomes)}, the model "
                    f"has {names}")
        state = next(o.successor for o in outcomes if o.name == step.outcome)
    return None


def merge_result(dag: PolicyDag, model: AbstractModel, lease: Lease, result: RefinementResult,
                 classify: Classify) -> Merged:
    """Merge ``result`` (the answer to ``lease``) into ``dag`` (see the module docstring)."""
    problem = malformed(model, result, lease)
    if problem is not None:
        return Merged(unusable=problem, failed=True, failed_try=lease.node)
    current: DagNode | None = lease.node
    merged = 0
    for conc, step in zip(result.concretizations, lease.path):
        if current is None or current.kind != "frontier" or current.action != step.action:
            current = None
            break
        outcomes = model.outcomes(current.abstract, current.action)
        before = len(dag.nodes)
        children = dag.refine(current, conc, outcomes, result.job_id, classify)
        merged += 1
        follow = next(c for o, c in zip(outcomes, children) if o.name == step.outcome)
        current = follow if follow.id >= before else None
    if result.refined:
        return Merged(refined_actions=merged)
    failure = result.failure
    depth = None if failure is None else failure.depth
    if depth is None or depth != merged or current is None or current.kind != "frontier":
        return Merged(refined_actions=merged, failed=True,
                      failed_try=lease.node if merged == 0 else None)
    facts = tuple(failure.facts) if failure is not None else ()
    if not facts:
        return Merged(refined_actions=merged, failed=True, failed_try=current)
    return Merged(refined_actions=merged, failed=True, facts_at=(current, facts))


class Candidates:
    """The frontier nodes one turn's jobs are taken from, in the order ``order`` hands them out:
    under ``"pc"`` the largest ``priority`` first (ties: the oldest node), from a heap, so that
    taking a few of many costs little; under ``"random"`` uniformly at random, from the nodes
    in id order (so that a seed gives the same choices)."""

    def __init__(self, nodes: Iterable[DagNode], order: str,
                 priority: Callable[[DagNode], float] | None = None) -> None:
        self.order = order
        if order == "random":
            self._nodes = sorted(nodes, key=lambda n: n.id)
        else:
            assert priority is not None, "p/c order needs priorities"
            self._heap = [(-priority(n), n.id, n) for n in nodes]
            heapq.heapify(self._heap)

    def __len__(self) -> int:
        return len(self._nodes) if self.order == "random" else len(self._heap)

    def take(self, rng: random.Random) -> DagNode:
        """The next node (there must be one)."""
        if self.order == "random":
            return self._nodes.pop(rng.randrange(len(self._nodes)))
        return heapq.heappop(self._heap)[2]


def choose(candidates: Candidates, rng: random.Random) -> DagNode | None:
    """Take the node the next job refines from out of ``candidates`` (see :class:`Candidates`);
    ``None`` when there is none left."""
    return candidates.take(rng) if len(candidates) else None
