"""Trap elimination for the P part of the backup (FRET-π, Kolobov et al. 2011; Steinmetz et al. 2016).

A trap is a set of states the greedy policy never leaves, with no goal among them, whose
optimistic P backs up to itself. When the greedy graph is closed over a goal-free strongly
connected component, that component is an end component: all its states share one optimal P, the
best over the actions leaving the set, so the set is collapsed for the P part of the backup.
C is never collapsed: within a set, moving to the state with the best exit costs what it costs.
"""

from __future__ import annotations

from coordinator.ssp.graph import SearchGraph

TIE = 1e-9  # goal probabilities closer than this count as equal when comparing actions


class Traps:
    """The collapsed sets of one search graph: node id -> its set, and each set's exits."""

    def __init__(self, graph: SearchGraph) -> None:
        self.graph = graph
        self.collapsed: dict[int, frozenset[int]] = {}
        self.exits: dict[frozenset[int], list[tuple[int, int]]] = {}

    def exit_p(self, group: frozenset[int]) -> float:
        """The set's P: the best P over the transitions leaving it (0 without any)."""
        g = self.graph
        return max((g.q(g.transitions[m][i])[0] for m, i in self.exits[group]), default=0.0)

    def extra_children(self, i: int, group: frozenset[int]) -> list[int]:
        """What a traversal visits below member ``i`` besides its greedy successors: the set's
        other members and its best exit's successors. A member's greedy action may stay inside
        the set (a self-loop, while the set's P is still falling towards its best exit's), but the
        set's value comes from that exit, so what lies beyond it must keep being backed up."""
        return [m for m in group if m != i] + self.best_exit_successors(group)

    def leaving_policy(self, group: frozenset[int]) -> dict[int, int]:
        """A transition index per member such that the set is left with probability 1. A member
        from which the greedy actions leave the set surely keeps its greedy action (the cost
        backups chose it: the cheapest way out). The others may loop: a zero-cost self-loop
        ties with the exit on both P and C, and a policy that spins there never reaches the
        goal. They walk to the best exit instead: its member takes it, and every other member
        an action whose outcomes all stay in the set, one of them on a member already given
        one (a layer nearer the exit). Empty without an exit."""
        g = self.graph
        exits = self.exits[group]
        if not exits:
            return {}
        greedy = {m: [c for _, c in g.transitions[m][g.best[m]][1]] if g.best[m] >= 0 else []
                  for m in group}
        # Members whose greedy actions may leave (a successor outside, or on such a member)...
        leaves = {m for m, succ in greedy.items() if any(c not in group for c in succ)}
        grown = True
        while grown:
            grown = False
            for m, succ in greedy.items():
                if m not in leaves and any(c in leaves for c in succ):
                    leaves.add(m)
                    grown = True
        # ...and, of them, those that never reach a member that may not: they leave surely.
        surely = set(leaves)
        shrunk = True
        while shrunk:
            shrunk = False
            for m in list(surely):
                if any(c in group and c not in surely for c in greedy[m]):
                    surely.discard(m)
                    shrunk = True
        policy = {m: g.best[m] for m in surely}
        if len(policy) == len(group):
            return policy
        member, index = self.best_exit(group)
        policy.setdefault(member, index)
        grown = True
        while grown and len(policy) < len(group):
            grown = False
            for m in group:
                if m in policy:
                    continue
                for k, (_, succ, _) in enumerate(g.transitions[m]):
                    if all(c in group for _, c in succ) and any(c in policy for _, c in succ):
                        policy[m] = k
                        grown = True
                        break
        return policy

    def best_exit(self, group: frozenset[int]) -> tuple[int, int] | None:
        """The transition the set is left by, ``(member, index)``: the best P (within TIE), then
        the lowest cost; ``None`` without an exit."""
        exits = self.exits[group]
        if not exits:
            return None
        g = self.graph
        valued = [(g.q(g.transitions[m][k]), m, k) for m, k in exits]
        top = max(q[0] for q, _, _ in valued)
        _, member, index = min((q[1], m, k) for q, m, k in valued if q[0] >= top - TIE)
        return member, index

    def best_exit_successors(self, group: frozenset[int]) -> list[int]:
        """The successors of :meth:`best_exit`, which the leaving policy takes: a pass must back
        up what lies beyond it (an exit picked by P alone, another on a tie, would leave the
        taken one's successors unexpanded, their optimistic estimates standing)."""
        best = self.best_exit(group)
        if best is None:
            return []
        member, index = best
        return [child for _, child in self.graph.transitions[member][index][1]]

    def eliminate(self, root: int) -> bool:
        """Collapse closed, goal-free SCCs of the greedy graph from ``root``; True when one was new."""
        g = self.graph
        edges: dict[int, list[int]] = {}
        stack = [root]
        seen = {root}
        while stack:
            i = stack.pop()
            if g.solved[i] or g.best[i] < 0:  # solved: settled, on no cycle
                edges[i] = []
                continue
            group = self.collapsed.get(i)
            if group is None:
                children = [child for _, child in g.transitions[i][g.best[i]][1]]
            else:
                # A collapsed set acts as one state whose greedy action is its best exit.
                children = self.extra_children(i, group)
            edges[i] = children
            for child in children:
                if child not in seen:
                    seen.add(child)
                    stack.append(child)
        changed = False
        for component in strongly_connected(edges, root):
            members = frozenset(component)
            first = component[0]
            if g.terminal[first] or g.P[first] <= 0.0:
                continue
            closed = all(child in members for m in component for child in edges[m])
            if len(component) == 1 and first not in edges[first]:
                continue
            if not closed or self.collapsed.get(first) == members:
                continue
            self._collapse(members)
            changed = True
        return changed

    def _collapse(self, members: frozenset[int]) -> None:
        g = self.graph
        merged = set(members)
        for m in members:  # absorb earlier collapsed sets these states belong to
            old = self.collapsed.get(m)
            if old is not None:
                merged |= old
        group = frozenset(merged)
        exits = []
        for m in group:
            for i, (_, succ, _) in enumerate(g.transitions[m]):
                if any(child not in group for _, child in succ):
                    exits.append((m, i))
        for m in group:
            self.collapsed[m] = group
        self.exits[group] = exits
        best = self.exit_p(group)
        for m in group:
            g.P[m] = best
            if best <= TIE:
                g.P[m], g.C[m], g.best[m] = 0.0, 0.0, -1
                g.terminal[m] = g.solved[m] = True


def strongly_connected(edges: dict[int, list[int]], root: int) -> list[list[int]]:
    """Tarjan's algorithm, iterative (greedy graphs can be deep)."""
    index: dict[int, int] = {}
    low: dict[int, int] = {}
    on_stack: set[int] = set()
    stack: list[int] = []
    result: list[list[int]] = []
    counter = 0
    work = [(root, 0)]
    while work:
        v, i = work.pop()
        if i == 0:
            index[v] = low[v] = counter
            counter += 1
            stack.append(v)
            on_stack.add(v)
        children = edges.get(v, [])
        recurse = False
        while i < len(children):
            w = children[i]
            i += 1
            if w not in index:
                work.append((v, i))
                work.append((w, 0))
                recurse = True
                break
            if w in on_stack:
                low[v] = min(low[v], index[w])
        if recurse:
            continue
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            result.append(component)
        if work:
            parent = work[-1][0]
            low[parent] = min(low[parent], low[v])
    return result
