"""Policy trees written out as PPDDL problems, for testing what the coordinator computes on a
tree against what plain enumeration of the same tree says.

A :class:`Tree` node is one action (its own schema, of a given generator domain size) whose
outcomes lead to subtrees; a leaf is ``"goal"`` or ``"dead"`` (no action applies). Every node has
exactly one applicable action, so the solver's plan is the tree itself, and the instance's named
outcomes (for the refiners) are the tree's branches.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass

from common.path_cost import CostModel
from common.problem import Goal, ProblemInstance, problem_key
from common.refinement import Effect, GroundOutcome
from tests.coordinator.toy import SCENE, state_of

Leaf = str
"""``"goal"`` or ``"dead"``."""


@dataclass(frozen=True)
class Tree:
    """An action of domain size ``size`` and its outcomes ``(weight, subtree)``; an outcome's
    probability is its weight over the sum of the weights."""

    size: int
    branches: tuple[tuple[int, Tree | Leaf], ...]


CHAIN = Tree(10, ((1, Tree(10, ((1, Tree(10, ((1, Tree(10, ((1, "goal"),))),))),))),))
"""Four actions of size 10 in a row, then the goal."""
SPLIT = Tree(1, ((9, CHAIN), (1, Tree(10, ((1, "goal"),)))))
"""An action of size 1: with 0.9 :data:`CHAIN` (5 actions to the goal in all), with 0.1 one
action of size 10 (2 in all)."""


def paths(tree: Tree | Leaf) -> Iterator[tuple[float, list[int], Leaf]]:
    """Every root-to-leaf path: (probability, domain sizes of its actions, leaf)."""
    if not isinstance(tree, Tree):
        yield 1.0, [], tree
        return
    total = sum(w for w, _ in tree.branches)
    for weight, sub in tree.branches:
        for p, sizes, leaf in paths(sub):
            yield weight / total * p, [tree.size, *sizes], leaf


def best_ratio(tree: Tree, model: CostModel) -> float:
    """The largest ``p / c`` of a goal-ending path, by enumeration (0 without one)."""
    return max((p / model.of(sizes) for p, sizes, leaf in paths(tree) if leaf == "goal"),
               default=0.0)


def goal_probability(tree: Tree) -> float:
    return math.fsum(p for p, _, leaf in paths(tree) if leaf == "goal")


def policy_paths(tree: Tree | Leaf) -> int:
    """The RTL paths of the policy that acts on ``tree``: a leaf is one, and so is a subtree
    from which no goal is reachable (the solver's policy stops there: a dead end)."""
    if not isinstance(tree, Tree) or goal_probability(tree) == 0.0:
        return 1
    return sum(policy_paths(sub) for _, sub in tree.branches)


def tree_instance(tree: Tree, name: str = "tree") -> ProblemInstance:
    """The PPDDL problem whose only policy is ``tree`` (node ``n0`` at the root)."""
    counter = itertools.count()
    actions, outcomes, sizes = [], {}, {}

    def visit(node: Tree | Leaf) -> str:
        here = f"n{next(counter)}"
        if not isinstance(node, Tree):
            return here
        schema = f"act-{here}"
        total = sum(w for w, _ in node.branches)
        named, effects = [], []
        for i, (weight, sub) in enumerate(node.branches):
            child = visit(sub)
            add = (f"(at {child})",) + (("(done)",) if sub == "goal" else ())
            effect = Effect(add=add, delete=(f"(at {here})",))
            named.append(GroundOutcome(f"o{i}", weight / total, effect))
            effects.append(f"{weight}/{total} (and {' '.join(add)} (not (at {here})))")
        actions.append(f"(:action {schema} :parameters () :precondition (at {here}) "
                       f":effect (probabilistic {' '.join(effects)}))")
        outcomes[schema] = tuple(named)
        sizes[schema] = node.size
        return here

    visit(tree)
    places = " ".join(f"n{i}" for i in range(next(counter)))
    domain = ("(define (domain tree) (:requirements :typing :probabilistic-effects) "
              "(:types place) (:constants " + places + " - place) "
              "(:predicates (at ?p - place) (done)) " + " ".join(actions) + ")")
    problem = f"(define (problem {name}) (:domain tree) (:init (at n0)) (:goal (done)))"
    return ProblemInstance(
        domain="tree", name=name, key=problem_key("tree", name, {}, 0), domain_pddl=domain,
        problem_pddl=problem, scene=SCENE, start=state_of(["(at n0)"]), refiners="tree",
        refiner_params={}, outcomes=lambda action: outcomes[action.schema],
        domain_sizes=sizes, goal=Goal(atoms=()), open_predicates=())

