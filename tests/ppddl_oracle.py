"""A deliberately naive PPDDL interpreter, the reference the grounding is checked against.

It shares nothing with ``common/`` (neither ``common.grounding`` nor ``common.ppddl``): it reads
the files with its own s-expression reader and interprets the lifted formulas and effects directly
on a state, a frozenset of ground atom strings spelled like ``GroundTask.atoms_of`` (``(at l1)``,
lower case). No static-predicate pruning, no reachability, no compilation: every binding of every
action's typed parameters is tried in every state. Probabilities are exact ``Fraction``s.

PPDDL 1.0 semantics (Younes & Littman 2004, as MDPSim runs it): every condition (preconditions,
``when``) is evaluated in the state before the action; the parts of an ``and`` happen together, so
independent ``probabilistic`` parts combine as a product; the mass a ``probabilistic`` leaves below
1 is "nothing happens"; one outcome's deletes are applied before its adds (an atom both added and
deleted ends up true). ``(increase (total-cost) n)`` is the action's cost; ``reward`` is ignored.
Used by the tests only, on small problems.
"""

from __future__ import annotations

import itertools
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from fractions import Fraction
from pathlib import Path

SExpr = str | list  # a symbol or a list of s-expressions
State = frozenset[str]
Key = tuple[frozenset, frozenset, Fraction]  # one outcome's (adds, deletes, cost)
NOTHING: Key = (frozenset(), frozenset(), Fraction(0))


# ----------------------------------------------------------------------------- reading
def read_sexprs(text: str) -> list[SExpr]:
    """The top-level s-expressions of a PDDL text: ``;`` comments dropped, everything lower case."""
    text = re.sub(r";[^\n]*", " ", text).lower()
    tokens = re.findall(r"[()]|[^\s()]+", text)
    stack: list[list] = [[]]
    for token in tokens:
        if token == "(":
            stack.append([])
        elif token == ")":
            if len(stack) == 1:
                raise ValueError("unbalanced ')'")
            done = stack.pop()
            stack[-1].append(done)
        else:
            stack[-1].append(token)
    if len(stack) != 1:
        raise ValueError("unbalanced '('")
    return stack[0]


def typed_list(items: list[SExpr]) -> list[tuple[str, SExpr]]:
    """``a b - t c`` -> ``[(a, t), (b, t), (c, object)]``; a type may be ``(either t1 t2)``.

    A token glued to its dash (``?loc -zone``, search-and-rescue) is read as ``- zone``.
    """
    tokens: list[SExpr] = []
    for item in items:
        if isinstance(item, str) and item.startswith("-") and len(item) > 1:
            tokens += ["-", item[1:]]
        else:
            tokens.append(item)
    result: list[tuple[str, SExpr]] = []
    pending: list[str] = []
    i = 0
    while i < len(tokens):
        if tokens[i] == "-":
            result += [(name, tokens[i + 1]) for name in pending]
            pending = []
            i += 2
        else:
            pending.append(tokens[i])
            i += 1
    return result + [(name, "object") for name in pending]


def _sections(form: list) -> dict[str, list]:
    """The ``(:keyword ...)`` sections of a ``define`` form (actions kept apart, in order)."""
    out: dict[str, list] = {"actions": []}
    for part in form[2:]:
        if part[0] == ":action":
            out["actions"].append(part)
        else:
            out[part[0]] = part[1:]
    return out


@dataclass(frozen=True)
class Action:
    """An action schema as written: parameters ``(variable, type)``, precondition and effect."""

    name: str
    parameters: tuple[tuple[str, SExpr], ...]
    precondition: SExpr
    effect: SExpr


def _action(form: list) -> Action:
    name, rest = form[1], form[2:]
    fields = {rest[i]: rest[i + 1] for i in range(0, len(rest) - 1, 2)}
    return Action(name, tuple(typed_list(fields.get(":parameters", []))),
                  fields.get(":precondition", []), fields.get(":effect", []))


# ----------------------------------------------------------------------------- the model
@dataclass
class Oracle:
    """A problem with its domain, interpreted naively."""

    domain_name: str
    problem_name: str
    parents: dict[str, set[str]]  # type -> its declared supertypes
    objects: dict[str, set[str]]  # object or constant -> its declared types
    actions: tuple[Action, ...]
    init: State
    goal: SExpr
    _bindings: dict[str, list[dict[str, str]]] = field(default_factory=dict, repr=False)

    # ------------------------------------------------------------------ types and objects
    def is_subtype(self, t: str, u: str) -> bool:
        """Whether ``t`` is ``u`` or below it (every type is below ``object``)."""
        if t == u or u == "object":
            return True
        return any(self.is_subtype(p, u) for p in self.parents.get(t, ()))

    def objects_of(self, type_spec: SExpr) -> list[str]:
        """The objects of a type, or of any type of an ``(either ...)``, in declaration order."""
        wanted = type_spec[1:] if isinstance(type_spec, list) else [type_spec]
        return [o for o, types in self.objects.items()
                if any(self.is_subtype(t, u) for t in types for u in wanted)]

    def bindings(self, variables: Iterable[tuple[str, SExpr]],
                 outer: dict[str, str]) -> Iterator[dict[str, str]]:
        """Every extension of ``outer`` binding ``variables`` to objects of their types."""
        variables = list(variables)
        for values in itertools.product(*(self.objects_of(t) for _, t in variables)):
            inner = dict(outer)
            inner.update(zip((v for v, _ in variables), values))
            yield inner

    def action_bindings(self, action: Action) -> list[dict[str, str]]:
        if action.name not in self._bindings:
            self._bindings[action.name] = list(self.bindings(action.parameters, {}))
        return self._bindings[action.name]

    # ------------------------------------------------------------------ formulas
    def holds(self, f: SExpr, state: State, b: dict[str, str]) -> bool:
        """Whether formula ``f`` holds in ``state`` under the binding ``b``."""
        if isinstance(f, str):  # a bare 0-ary atom
            return atom([f], b) in state
        if not f:
            return True
        head = f[0]
        if head == "and":
            return all(self.holds(g, state, b) for g in f[1:])
        if head == "or":
            return any(self.holds(g, state, b) for g in f[1:])
        if head == "not":
            return not self.holds(f[1], state, b)
        if head == "imply":
            return not self.holds(f[1], state, b) or self.holds(f[2], state, b)
        if head == "exists":
            return any(self.holds(f[2], state, inner) for inner in self.bindings(typed_list(f[1]), b))
        if head == "forall":
            return all(self.holds(f[2], state, inner) for inner in self.bindings(typed_list(f[1]), b))
        if head == "=":
            return b.get(f[1], f[1]) == b.get(f[2], f[2])
        return atom(f, b) in state

    def is_goal(self, state: State) -> bool:
        return self.holds(self.goal, state, {})

    # ------------------------------------------------------------------ effects
    def effect_outcomes(self, e: SExpr, state: State, b: dict[str, str]) -> dict[Key, Fraction]:
        """The distribution of ``(adds, deletes, cost)`` of effect ``e`` applied in ``state``."""
        if isinstance(e, str):
            return {(frozenset([atom([e], b)]), frozenset(), Fraction(0)): Fraction(1)}
        if not e:
            return {NOTHING: Fraction(1)}
        head = e[0]
        if head == "and":
            return product(self.effect_outcomes(part, state, b) for part in e[1:])
        if head == "not":
            return {(frozenset(), frozenset([atom(e[1], b)]), Fraction(0)): Fraction(1)}
        if head == "when":
            if not self.holds(e[1], state, b):  # read in the state before the action
                return {NOTHING: Fraction(1)}
            return self.effect_outcomes(e[2], state, b)
        if head == "forall":
            inners = self.bindings(typed_list(e[1]), b)
            return product(self.effect_outcomes(e[2], state, inner) for inner in inners)
        if head == "probabilistic":
            result: dict[Key, Fraction] = {}
            rest = Fraction(1)
            for i in range(1, len(e), 2):
                p = Fraction(e[i])
                rest -= p
                for key, q in self.effect_outcomes(e[i + 1], state, b).items():
                    result[key] = result.get(key, Fraction(0)) + p * q
            if rest < 0:
                raise ValueError(f"probabilities above 1 in {e}")
            result[NOTHING] = result.get(NOTHING, Fraction(0)) + rest
            return result
        if head in ("increase", "decrease"):
            fluent = e[1][0] if isinstance(e[1], list) else e[1]
            if fluent != "total-cost":
                return {NOTHING: Fraction(1)}  # reward: not a cost
            amount = Fraction(e[2])
            return {(frozenset(), frozenset(), amount if head == "increase" else -amount): Fraction(1)}
        return {(frozenset([atom(e, b)]), frozenset(), Fraction(0)): Fraction(1)}

    # ------------------------------------------------------------------ actions
    def applicable(self, state: State) -> dict[str, tuple[Action, dict[str, str]]]:
        """Every ground action whose precondition holds in ``state``, by name ``(schema arg ...)``."""
        result = {}
        for action in self.actions:
            for b in self.action_bindings(action):
                if self.holds(action.precondition, state, b):
                    name = "(" + " ".join([action.name, *(b[v] for v, _ in action.parameters)]) + ")"
                    result[name] = (action, b)
        return result

    def successors(self, action: Action, b: dict[str, str],
                   state: State) -> tuple[dict[State, Fraction], Fraction]:
        """The next-state distribution (equal next states merged, zero mass dropped) and the
        expected ``total-cost`` increase of the ground action ``(action, b)`` in ``state``."""
        dist: dict[State, Fraction] = {}
        cost = Fraction(0)
        for (adds, deletes, c), p in self.effect_outcomes(action.effect, state, b).items():
            if p == 0:
                continue
            nxt = (state - deletes) | adds  # deletes first: an atom both added and deleted is true
            dist[nxt] = dist.get(nxt, Fraction(0)) + p
            cost += p * c
        return dist, cost

    @property
    def uses_total_cost(self) -> bool:
        """Whether some action increases ``total-cost`` (the tasks cost every action 1 otherwise)."""
        return any("total-cost" in _symbols(a.effect) for a in self.actions)

    @property
    def static_atoms(self) -> State:
        """The initial atoms of predicates no effect mentions: true in every state."""
        changed = set()
        for a in self.actions:
            changed |= _effect_predicates(a.effect)
        return frozenset(x for x in self.init if x[1:-1].split()[0] not in changed)


def atom(f: SExpr, b: dict[str, str]) -> str:
    """The ground atom string of ``(pred term ...)`` under ``b``."""
    return "(" + " ".join([f[0], *(b.get(t, t) for t in f[1:])]) + ")"


def product(parts: Iterable[dict[Key, Fraction]]) -> dict[Key, Fraction]:
    """The joint distribution of independent parts that happen together (equal changes merged)."""
    result = {NOTHING: Fraction(1)}
    for part in parts:
        combined: dict[Key, Fraction] = {}
        for (a1, d1, c1), p1 in result.items():
            for (a2, d2, c2), p2 in part.items():
                key = (a1 | a2, d1 | d2, c1 + c2)
                combined[key] = combined.get(key, Fraction(0)) + p1 * p2
        result = combined
    return result


def _symbols(e: SExpr) -> set[str]:
    """Every symbol anywhere in ``e``."""
    if isinstance(e, str):
        return {e}
    return set().union(*map(_symbols, e))


def _effect_predicates(e: SExpr) -> set[str]:
    """The predicates an effect adds or deletes anywhere, whatever its conditions."""
    if isinstance(e, str):
        return {e}
    if not e or e[0] in ("increase", "decrease"):
        return set()
    head = e[0]
    if head == "and":
        return set().union(*map(_effect_predicates, e[1:]))
    if head == "not":
        return _effect_predicates(e[1])
    if head in ("when", "forall"):
        return _effect_predicates(e[2])
    if head == "probabilistic":
        return set().union(*map(_effect_predicates, e[2::2]))
    return {head}


# ----------------------------------------------------------------------------- loading
def load(paths: Iterable[str | Path]) -> Oracle:
    """The problem in ``paths`` with its domain; a domain in a file of its own wins over a copy
    embedded in the problem's file (as the IPPC 2008 files need)."""
    domains: list[tuple[list, bool]] = []  # (form, in a file with a problem)
    problems: list[list] = []
    for path in paths:
        forms = [f for f in read_sexprs(Path(path).read_text()) if f and f[0] == "define"]
        has_problem = any(f[1][0] == "problem" for f in forms)
        for form in forms:
            if form[1][0] == "domain":
                domains.append((form, has_problem))
            else:
                problems.append(form)
    (problem,) = problems
    p = _sections(problem)
    wanted = p[":domain"][0]
    matching = sorted((d for d in domains if d[0][1][1] == wanted), key=lambda d: d[1])
    d = _sections(matching[0][0])

    parents: dict[str, set[str]] = {}
    for name, parent in typed_list(d.get(":types", [])):
        parents.setdefault(name, set()).update(parent[1:] if isinstance(parent, list) else [parent])
    objects: dict[str, set[str]] = {}
    for name, t in typed_list(d.get(":constants", [])) + typed_list(p.get(":objects", [])):
        objects.setdefault(name, set()).update(t[1:] if isinstance(t, list) else [t])
    init_forms = [f for f in p.get(":init", []) if not (isinstance(f, list) and f[0] == "=")]  # numbers
    if any(isinstance(f, list) and f[0] in ("and", "not", "probabilistic", "forall") for f in init_forms):
        raise NotImplementedError("only a plain list of initial atoms is read")
    init = frozenset(atom(f, {}) if isinstance(f, list) else f"({f})" for f in init_forms)
    goal = p.get(":goal", [[]])[0]
    return Oracle(matching[0][0][1][1], problem[1][1], parents, objects,
                  tuple(_action(a) for a in d["actions"]), init, goal)
