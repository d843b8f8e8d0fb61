"""Policy trees: a policy unrolled from a state into the tree whose root-to-leaf paths get refined.

An internal node carries the action the policy takes there; its children are the action's
outcomes, each with its probability. Leaves are *goal* (the goal holds), *dead end* (the policy has
no action: the goal cannot be reached any more) or *cut-off* (the depth bound, or the horizon, ran
out first). Nodes with the same abstract state and the same remaining depth are one node, so the
tree is stored as a DAG and repeated structure costs nothing; ``paths()`` still enumerates the
root-to-leaf (RTL) paths of the tree, each with its probability, the product of the outcome
probabilities along it.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from enum import Enum
from typing import Callable, Iterator

import msgpack

from common.bitset import bits
from common.grounding import GroundTask, atom_name

FORMAT = "stamp-tree/1"


class LeafKind(str, Enum):
    GOAL = "goal"
    DEAD_END = "dead_end"
    CUTOFF = "cutoff"


@dataclass(frozen=True)
class TreeNode:
    """One node of the DAG: an abstract state with a remaining depth and, if internal, the action."""

    id: int
    state: int
    remaining: int
    action: int | None
    action_name: str | None
    children: tuple[tuple[float, int], ...]  # (probability, child id)
    leaf: LeafKind | None


@dataclass(frozen=True)
class RTLPath:
    """A root-to-leaf path: node ids from the root, its probability and its leaf's kind."""

    nodes: tuple[int, ...]
    probability: float
    leaf: LeafKind


@dataclass
class PolicyTree:
    """A policy unrolled into a DAG of shared nodes (see the module docstring)."""

    root: int
    nodes: list[TreeNode]
    atoms: tuple[str, ...]  # atom names by index, so a serialised tree stands alone

    def paths(self) -> Iterator[RTLPath]:
        """Every RTL path of the tree, depth first (their number can be exponential in the depth)."""
        stack: list[tuple[int, tuple[int, ...], float]] = [(self.root, (self.root,), 1.0)]
        while stack:
            node_id, prefix, prob = stack.pop()
            node = self.nodes[node_id]
            if node.leaf is not None:
                yield RTLPath(prefix, prob, node.leaf)
                continue
            for p, child in reversed(node.children):
                stack.append((child, prefix + (child,), prob * p))

    def path_count(self) -> int:
        """The number of RTL paths, counted on the DAG without enumerating them."""
        counts: dict[int, int] = {}
        for node in self._bottom_up():
            counts[node.id] = 1 if node.leaf is not None else sum(counts[c] for _, c in node.children)
        return counts[self.root]

    def leaf_probability(self, kind: LeafKind = LeafKind.GOAL) -> float:
        """The probability that an execution of the tree ends in a leaf of ``kind``."""
        mass: dict[int, float] = {}
        for node in self._bottom_up():
            if node.leaf is not None:
                mass[node.id] = 1.0 if node.leaf == kind else 0.0
            else:
                mass[node.id] = sum(p * mass[c] for p, c in node.children)
        return mass[self.root]

    def _bottom_up(self) -> list[TreeNode]:
        """Nodes ordered children before parents (node ids are assigned so that this holds)."""
        return sorted(self.nodes, key=lambda n: n.remaining)

    def state_atoms(self, node_id: int) -> list[str]:
        return [self.atoms[i] for i in bits(self.nodes[node_id].state)]

    # ------------------------------------------------------------- msgpack
    def to_msgpack(self) -> bytes:
        """The tree as msgpack; states as lists of atom indices (they may exceed 64 bits)."""
        nodes = [
            [n.id, bits(n.state), n.remaining, n.action, n.action_name,
             [[p, c] for p, c in n.children], n.leaf.value if n.leaf else None]
            for n in self.nodes
        ]
        return msgpack.packb({"format": FORMAT, "root": self.root, "atoms": list(self.atoms), "nodes": nodes})

    @classmethod
    def from_msgpack(cls, data: bytes) -> "PolicyTree":
        obj = msgpack.unpackb(data)
        if obj.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT} payload (format {obj.get('format')!r})")
        nodes = [
            TreeNode(i, sum(1 << b for b in bits), remaining, action, name,
                     tuple((p, c) for p, c in children), LeafKind(leaf) if leaf else None)
            for i, bits, remaining, action, name, children, leaf in obj["nodes"]
        ]
        return cls(obj["root"], nodes, tuple(obj["atoms"]))


PolicyFn = Callable[[int, int | None], int | None]
"""``policy(state, steps_left)`` → action index, or None where the policy stops."""


def unroll(task: GroundTask, policy: PolicyFn, state: int, max_depth: int, horizon: int | None = None) -> PolicyTree:
    """Unroll ``policy`` from ``state`` to at most ``max_depth`` actions (and ``horizon`` if given).

    Equal (state, remaining depth) pairs become one node. Goal states are leaves even when the
    policy would act there.
    """
    limit = max_depth if horizon is None else min(max_depth, horizon)
    ids: dict[tuple[int, int], int] = {}
    nodes: dict[int, TreeNode] = {}

    def build(s: int, remaining: int) -> int:
        key = (s, remaining)
        if key in ids:
            return ids[key]
        steps_left = None if horizon is None else horizon - (limit - remaining)
        if task.is_goal(s):
            node = TreeNode(-1, s, remaining, None, None, (), LeafKind.GOAL)
        else:
            action = policy(s, steps_left)
            if action is None:
                node = TreeNode(-1, s, remaining, None, None, (), LeafKind.DEAD_END)
            elif remaining == 0:
                node = TreeNode(-1, s, remaining, None, None, (), LeafKind.CUTOFF)
            else:
                transition = task.transition(action, s)
                children = tuple((p, build(nxt, remaining - 1)) for p, nxt in transition.successors)
                node = TreeNode(-1, s, remaining, action, task.actions[action].name, children, None)
        node_id = len(ids)
        ids[key] = node_id
        nodes[node_id] = TreeNode(node_id, node.state, node.remaining, node.action, node.action_name,
                                  node.children, node.leaf)
        return node_id

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 4 * limit + 1000))
    root = build(state, limit)
    return PolicyTree(root, [nodes[i] for i in range(len(nodes))], tuple(atom_name(a) for a in task.atoms))
