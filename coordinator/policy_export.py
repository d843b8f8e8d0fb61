"""The refined DAG of a solve as a ``stamp-policy/2`` file (``stamp solve --out``).

Every DAG node becomes a policy node with its concrete state and abstract atoms; a refined node
gets its edge (action, values, trajectory, and one outcome per named outcome with its probability,
abstract effect and child), leaves keep their kind, and a node whose action is not refined yet is
an ``open`` leaf (the policy goes on below it, nothing below it is in the file). Shared nodes stay
shared, so the file is as small as the DAG. ``stamp validate`` on the file reports the solve's
coverage as its ``covered_probability``.
"""

from __future__ import annotations

from common.policy_file import PolicyEdge, PolicyFile, PolicyNode, PolicyOutcome
from coordinator.policy_dag import DagNode
from coordinator.solve_state import SolveState

LEAF_OF_KIND = {"goal": "goal", "dead_end": "dead_end", "cutoff": "cutoff",
                "frontier": "open", "replanning": "open", "failed": "open"}


def policy_node(solve: SolveState, n: DagNode) -> PolicyNode:
    """DAG node ``n`` of ``solve`` as a policy-file node: its state and atoms, and its refined
    edge or its leaf kind (``open`` where its action is not refined yet)."""
    assert solve.model is not None
    atoms = tuple(sorted(solve.model.task.atoms_of(n.abstract)))
    if n.edge is None:
        return PolicyNode(n.id, n.concrete, atoms, LEAF_OF_KIND[n.kind])  # type: ignore[arg-type]
    conc = n.edge.concretization
    effects = {o.name: o.effect for o in solve.instance.outcomes(conc.action)}
    outcomes = tuple(
        PolicyOutcome(o.name, o.probability, effects[o.name], child.id,
                      conc.outcome(o.name).segments)
        for o, child in n.edge.children
    )
    edge = PolicyEdge(conc.action, True, conc.values, conc.segments, outcomes)
    return PolicyNode(n.id, n.concrete, atoms, None, edge)


def policy_file(solve: SolveState) -> PolicyFile:
    """The policy file of ``solve`` as it stands (see the module docstring); ``ValueError``
    before the root plan (there is no policy yet)."""
    if solve.dag is None or solve.model is None:
        raise ValueError(f"no policy yet (the solve is {solve.status})")
    nodes = [policy_node(solve, n) for n in solve.dag.nodes]
    summary = solve.summary()
    stats = tuple((k, summary[k]) for k in (
        "status", "coverage", "goal_probability", "refined_paths", "total_paths", "prg_nodes",
        "dag_nodes", "refined_actions", "time_s", "seed", "order"))
    problem = (("domain", solve.instance.domain), ("name", solve.instance.name),
               ("key", solve.instance.key))
    return PolicyFile(solve.instance.scene, solve.instance.goal, solve.dag.root.id, tuple(nodes),
                      problem, stats + (("prg", solve.prg.to_plain()),))
