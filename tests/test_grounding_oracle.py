"""The grounding agrees with a naive, independent PPDDL interpreter on IPPC problems.

``tests/reference_vi.py`` runs on ``task.transitions`` itself, so a wrong grounding (wrong effects
or probabilities, a missed conditional effect, a ``forall`` expanded wrong, wrong applicability)
would go unseen there. Here ``tests/ppddl_oracle.py``, which shares no code with ``common/``,
reads the same files; in states sampled by seeded random walks over the grounded task, both must
give the same applicable ground actions, and for each the same distribution over next states, the
same expected cost, and the same goal test. A small hand-made problem adds the corners the IPPC
files leave out (a ``when`` reading an atom that a sibling effect changes), in every reachable state.
"""

from __future__ import annotations

import ast
import random
from collections.abc import Callable
from dataclasses import dataclass, field
from fractions import Fraction
from functools import cache
from pathlib import Path

import pytest

from common.grounding import GroundTask, ground
from common.ppddl import load
from tests import ppddl_oracle
from tests.conftest import shared_path

TOLERANCE = 1e-9
SEED = 20_250_601
STATES = 40  # distinct states sampled per problem
WALK = 30  # steps before a walk restarts from the initial state


@dataclass(frozen=True)
class Case:
    """A problem: its folder under ``../shared/ppddl`` and files (a domain file first, if any), and
    what of PPDDL its domain exercises."""

    folder: str
    files: tuple[str, ...]
    covers: str
    states: int = STATES

    @property
    def id(self) -> str:
        return f"{self.folder}/{self.files[-1]}"

    def paths(self) -> list[Path]:
        if self.folder.startswith("tests/"):
            return [Path(__file__).resolve().parent.parent / self.folder / f for f in self.files]
        return [shared_path("ppddl", self.folder, f) for f in self.files]


CASES = [
    Case("ippc2008/triangle-tireworld", ("domain.pddl", "p01.pddl"), "probabilistic delete, 0-ary atoms"),
    Case("ippc2006/blocksworld", ("domain.pddl", "p01.pddl"), "(not (= ..)), outcome mass below 1"),
    Case("ippc2008/ex-blocksworld", ("domain.pddl", "p01.pddl"),
         "when inside probabilistic; the domain file wins over the embedded copy"),
    Case("ippc2006/elevators", ("domain.pddl", "p01.pddl"), "constants, when (not ..) in a branch",
         states=100),  # fewer states never reach a gate
    Case("ippc2008/zenotravel", ("domain.pddl", "p01.pddl"), "forall precondition, subtypes, reward"),
    Case("ippc2008/schedule", ("p01-c1-u3-l30.pddl",), "forall/when chains read the old state, = in when"),
    Case("ippc2008/boxworld", ("p01-b10-c5-dc0-fc0-dr0-gr1.pddl",),
         "no preconditions, nested forall/when/probabilistic", states=12),  # 750 actions each
    Case("ippc2008/sysAdmin-SLP", ("domain.pddl", "p01-n4-l1-s1.pddl"),
         "exists in when, probabilistic under forall"),
    Case("ippc2008/search-and-rescue", ("domain.pddl", "p01-z4.pddl"),
         "imply, or, negative preconditions, '-zone'"),
    Case("ippc2008/rectangle-tireworld", ("domain.pddl", "p01-x5-y5-h2-v2-u0-s1.pddl"),
         "bare atoms, ?X vs ?x, effect-only parameters, add and delete of one atom"),
    Case("ippc2006/drive", ("p01.pddl",), "many probabilistic parts with when conditions"),
    Case("tests/ssp_cases", ("costs-domain.pddl", "costs-problem-bridge.pddl"), "total-cost",
         states=3),
]


@dataclass
class Pair:
    """A problem grounded by ``common`` and read by the oracle, with the states to compare in."""

    label: str
    task: GroundTask
    oracle: ppddl_oracle.Oracle
    states: list[int]
    static: frozenset[str] = field(init=False)  # the atoms of predicates no effect changes

    def __post_init__(self) -> None:
        self.static = self.oracle.static_atoms

    def lift(self, state: int) -> frozenset[str]:
        """A task state as the oracle's: its atoms and the static ones the grounding leaves out."""
        return frozenset(self.task.atoms_of(state)) | self.static


def _paired(paths: list[Path], label: str, states: Callable[[GroundTask], list[int]]) -> Pair:
    task = ground(load(paths))
    return Pair(label, task, ppddl_oracle.load(paths), states(task))


@cache
def _pair(case: Case) -> Pair:
    return _paired(case.paths(), case.id, lambda task: sample_states(task, case.states, SEED))


def sample_states(task: GroundTask, count: int, seed: int, walk: int = WALK) -> list[int]:
    """Up to ``count`` distinct states met by seeded random walks from the initial state."""
    rng = random.Random(seed)
    states = [task.init]
    seen = {task.init}
    state, steps = task.init, 0
    for _ in range(count * 200):
        if len(states) >= count:
            break
        # Sorted, so that the walk does not depend on the order of grounding (string hashing).
        actions = sorted(task.applicable(state), key=lambda i: task.actions[i].name)
        if steps >= walk or not actions or task.is_goal(state):
            state, steps = task.init, 0
            continue
        successors = sorted(task.transition(rng.choice(actions), state).successors, key=lambda ps: ps[1])
        r, acc = rng.random(), 0.0
        for p, nxt in successors:
            acc += p
            if r < acc:
                break
        state, steps = nxt, steps + 1
        if state not in seen:
            seen.add(state)
            states.append(state)
    return states


def _show(state: frozenset[str], static: frozenset[str]) -> str:
    return "{" + " ".join(sorted(state - static)) + "}"


def _show_dist(dist: dict[frozenset[str], float], before: frozenset[str]) -> str:
    lines = []
    for nxt, p in sorted(dist.items(), key=lambda kv: -kv[1]):
        change = [f"+{a}" for a in sorted(nxt - before)] + [f"-{a}" for a in sorted(before - nxt)]
        lines.append(f"    {p:.12g}: {' '.join(change) or '(no change)'}")
    return "\n".join(lines)


def compare(pair: Pair) -> int:
    """Assert that the grounding and the oracle agree in every state of ``pair``: the goal test,
    the applicable ground actions and, for each, the next-state distribution and the expected
    cost. Returns the number of (state, action) pairs compared."""
    task, oracle = pair.task, pair.oracle
    assert pair.lift(task.init) == oracle.init, (
        f"{pair.label}: initial states differ; grounding only: {sorted(pair.lift(task.init) - oracle.init)}, "
        f"oracle only: {sorted(oracle.init - pair.lift(task.init))}")
    compared = 0
    for state in pair.states:
        full = pair.lift(state)
        where = f"{pair.label}, state {_show(full, pair.static)}"
        assert task.is_goal(state) == oracle.is_goal(full), f"{where}: goal test"
        names = [task.actions[i].name for i in task.applicable(state)]
        assert len(names) == len(set(names)), f"{where}: an applicable action listed twice"
        expected = oracle.applicable(full)
        assert set(names) == set(expected), (
            f"{where}: applicable actions differ; grounding only: {sorted(set(names) - set(expected))}, "
            f"oracle only: {sorted(set(expected) - set(names))}")
        for index in task.applicable(state):
            name = task.actions[index].name
            transition = task.transition(index, state)
            got = {pair.lift(nxt): p for p, nxt in transition.successors}
            dist, cost = oracle.successors(*expected[name], full)
            want = {nxt: float(p) for nxt, p in dist.items()}
            same = got.keys() == want.keys() and all(abs(got[k] - want[k]) <= TOLERANCE for k in got)
            assert same, (f"{where}, action {name}: next-state distributions differ\n"
                          f"  grounding:\n{_show_dist(got, full)}\n  oracle:\n{_show_dist(want, full)}")
            want_cost = float(cost) if oracle.uses_total_cost else 1.0
            assert abs(transition.cost - want_cost) <= TOLERANCE, (
                f"{where}, action {name}: cost {transition.cost} != {want_cost}")
            compared += 1
    return compared


@pytest.mark.parametrize("case", CASES, ids=lambda c: c.id)
def test_grounding_agrees_with_the_oracle(case: Case) -> None:
    pair = _pair(case)
    assert len(pair.states) >= min(case.states, 10), f"{case.id}: the walks met too few states"
    assert compare(pair), f"{case.id}: no action compared"


CORNERS = """
; Hand-made corners the IPPC files leave out: a when condition reading an atom that a sibling
; changes, an atom deleted and added at once, costs under when and probabilistic, subtypes.
(define (domain corners)
  (:requirements :typing :negative-preconditions :equality :conditional-effects :probabilistic-effects
                 :universal-preconditions :existential-preconditions :disjunctive-preconditions :action-costs)
  (:types place - object room - place door)
  (:constants hall - room)
  (:predicates (at ?p - place) (lit ?r - room) (open ?d - door) (link ?d - door ?r - room) (flag) (token))
  (:functions (total-cost) - number)
  (:action toggle
    :parameters ()
    :precondition (not (token))
    :effect (and (when (flag) (not (flag))) (when (not (flag)) (flag)) (increase (total-cost) 1)))
  (:action step
    :parameters (?from ?to - room)
    :precondition (and (at ?from) (not (= ?from ?to))
                       (exists (?d - door) (and (link ?d ?from) (link ?d ?to) (open ?d))))
    :effect (and (not (at ?from)) (at ?to) (increase (total-cost) 1)
                 (probabilistic 1/3 (and (probabilistic 1/2 (token)) (increase (total-cost) 2))
                                1/3 (when (lit ?to) (not (lit ?to))))))
  (:action light
    :parameters (?r - room)
    :precondition (imply (at ?r) (not (lit ?r)))
    :effect (forall (?x - room) (when (or (= ?x ?r) (at ?x)) (and (lit ?x) (increase (total-cost) 1)))))
  (:action swap
    :parameters (?d - door)
    :precondition (or (flag) (forall (?r - room) (not (lit ?r))))
    :effect (and (when (open ?d) (not (open ?d))) (when (not (open ?d)) (open ?d))))
  (:action stay
    :parameters (?r - room)
    :precondition (at ?r)
    :effect (and (not (at ?r)) (at ?r) (probabilistic 0.25 (not (token))))))
(define (problem corners-1)
  (:domain corners)
  (:objects kitchen den - room d1 d2 - door)
  (:init (at hall) (link d1 hall) (link d1 kitchen) (link d2 kitchen) (link d2 den) (open d1)
         (= (total-cost) 0))
  (:goal (and (at den) (token)))
  (:metric minimize (total-cost)))
"""


def _reachable(task: GroundTask) -> list[int]:
    states, stack = {task.init}, [task.init]
    while stack:
        for t in task.transitions(stack.pop()):
            for _, nxt in t.successors:
                if nxt not in states:
                    states.add(nxt)
                    stack.append(nxt)
    return sorted(states)


def test_grounding_agrees_with_the_oracle_on_hand_made_corners(tmp_path: Path) -> None:
    path = tmp_path / "corners.pddl"
    path.write_text(CORNERS)
    pair = _paired([path], "corners", _reachable)
    assert len(pair.states) > 50
    assert compare(pair) > 200


def test_oracle_reads_ppddl_semantics(tmp_path: Path) -> None:
    """The oracle itself on a hand-made effect: conditions read the old state, deletes go before
    adds, leftover mass does nothing, independent parts multiply."""
    text = """
    (define (domain d) (:predicates (a) (b) (c ?x) (d))
      (:action act :parameters (?x)
        :effect (and (when (a) (not (a))) (when (not (a)) (b)) (not (c ?x)) (c ?x)
                     (probabilistic 1/4 (d) 1/4 (and (probabilistic 1/2 (b))))
                     (probabilistic 0.5 (increase (total-cost) 2)))))
    (define (problem p) (:domain d) (:objects o1) (:init (a)) (:goal (d)))
    """
    path = tmp_path / "x.pddl"
    path.write_text(text.upper())  # PDDL is case-insensitive
    oracle = ppddl_oracle.load([path])
    (action, binding), = oracle.applicable(oracle.init).values()
    dist, cost = oracle.successors(action, binding, oracle.init)
    base = frozenset({"(c o1)"})  # (a) deleted, (b) not added: its condition read the old state
    assert dist == {base: Fraction(5, 8), base | {"(d)"}: Fraction(1, 4), base | {"(b)"}: Fraction(1, 8)}
    assert cost == 1 and oracle.uses_total_cost


def test_oracle_shares_no_code_with_the_grounding() -> None:
    tree = ast.parse(Path(ppddl_oracle.__file__).read_text())
    imported = {alias.name for node in ast.walk(tree) if isinstance(node, ast.Import) for alias in node.names}
    imported |= {node.module or "" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)}
    assert not {name for name in imported if name.split(".")[0] in ("common", "coordinator", "workers")}
