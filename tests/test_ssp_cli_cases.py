"""End-to-end tests of ``stamp ssp`` on small PPDDL problems solved by hand.

The tests go only through the command line
(``python -m cli ssp ...``, the same as the ``stamp`` console
script). The fixtures live in ``tests/ssp_cases/``.

What the solver promises, and so what the hand derivations below use:

* every action costs 1 unless the domain uses ``(increase (total-cost) N)``;
  ``(increase (reward) N)`` and ``:goal-reward`` never change costs;
* ``goal_probability`` = max probability of eventually reaching the goal
  (within H actions with ``--horizon H``);
* execution stops in a goal state, in a dead end (probability 0 of reaching
  the goal from there within the remaining horizon), or when the horizon is
  used up;
* ``expected_cost`` = the minimum expected cost until execution stops, over
  the policies that attain ``goal_probability``.

Notation in the comments: P(s) is the goal probability from state s, C(s)
the expected cost from s, and P_k / C_k the same values with k steps left.
"""

from __future__ import annotations

import json
import math
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
CASES = Path(__file__).resolve().parent / "ssp_cases"
TIMEOUT_S = 60  # every case here solves in well under a second
SOLVE_BUDGET_S = 20  # the solver's own budget: a solver that loops fails before the process
# timeout, with its own message
ABS = 1e-6
REQUIRED_KEYS = ("goal_probability", "expected_cost", "states_expanded", "time_s", "policy_size")


# --------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------


def run_cli(*args: object) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "cli", "ssp", *map(str, args)]
    return subprocess.run(
        cmd, cwd=REPO, capture_output=True, text=True, timeout=TIMEOUT_S, stdin=subprocess.DEVNULL
    )


def solve(*files: str, horizon: int | None = None) -> dict:
    """Run ``stamp ssp FILES... [--horizon H] --json`` and return the JSON object."""
    args: list[object] = [CASES / f for f in files]
    for f in args:
        assert Path(f).is_file(), f"missing fixture {f}"
    if horizon is not None:
        args += ["--horizon", horizon]
    args += ["--time-limit", SOLVE_BUDGET_S, "--json"]
    proc = run_cli(*args)
    assert proc.returncode == 0, (
        f"exit code {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    )
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [line for line in proc.stdout.splitlines() if line.strip()]
    assert lines, f"no output on stdout; stderr:\n{proc.stderr}"
    result = json.loads(lines[-1])
    assert isinstance(result, dict), lines[-1]
    for key in REQUIRED_KEYS:
        assert key in result, f"key {key!r} missing from {result}"
    for key in REQUIRED_KEYS:
        value = result[key]
        assert isinstance(value, (int, float)) and not isinstance(value, bool), (key, value)
        assert math.isfinite(value) and value >= 0, (key, value)
    assert result["goal_probability"] <= 1 + ABS, result
    for key in ("states_expanded", "policy_size"):
        assert float(result[key]).is_integer(), (key, result[key])
    return result


def check(result: dict, goal_probability: float, expected_cost: float) -> None:
    got = (result["goal_probability"], result["expected_cost"])
    assert got == (
        pytest.approx(goal_probability, abs=ABS),
        pytest.approx(expected_cost, abs=ABS),
    ), f"expected (P, C) = ({goal_probability}, {expected_cost}), got {got}; full result {result}"


def bad_input(
    args: list[str],
    bad_file: str,
    line: int,
    cols: dict[int, str],
    message: str,
) -> None:
    """Run the CLI on bad input and check exit code 2 and the located message.

    ``cols`` maps each accepted 1-based column to the text expected there (the
    start of the offending token, or of the expression that holds it); the
    text is checked against the fixture first, so the numbers can't drift.
    ``message`` is a regex that the message after ``PATH:LINE:COL:`` must match.
    """
    path = CASES / bad_file
    text_lines = path.read_text(encoding="utf-8").split("\n")
    for col, token in cols.items():
        assert text_lines[line - 1][col - 1 :].startswith(token), (
            f"fixture self-check: {bad_file}:{line}:{col} should start with {token!r}"
        )

    proc = run_cli(*[CASES / a for a in args])
    assert proc.returncode == 2, (
        f"exit code {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    )
    assert "Traceback" not in proc.stderr, proc.stderr

    names = {str(path), str(path.resolve()), os.path.relpath(path, REPO)}
    alternatives = "|".join(re.escape(n) for n in sorted(names, key=len, reverse=True))
    located = re.compile(rf"(?:{alternatives}):(\d+):(\d+):(.*)")
    matches = [m for m in map(located.search, proc.stderr.splitlines()) if m]
    assert matches, f"no '{path}:LINE:COL:' in stderr:\n{proc.stderr}"
    got_line, got_col, got_message = int(matches[0][1]), int(matches[0][2]), matches[0][3]
    assert got_line == line, f"wrong line {got_line} (want {line}); stderr:\n{proc.stderr}"
    assert got_col in cols, f"wrong column {got_col} (want one of {sorted(cols)}); stderr:\n{proc.stderr}"
    assert re.search(message, got_message, re.IGNORECASE), (
        f"message {got_message!r} does not match {message!r}"
    )


# --------------------------------------------------------------------------
# deterministic problems
# --------------------------------------------------------------------------


def test_deterministic_chain_cost_equals_path_length():
    # l0->l1->l2->l3->l4 is 4 moves; the detour l0->d1->d2->d3->d4->l4 is 5,
    # and the back edges l1->l0, l2->l1 only make paths longer.
    # No randomness: P = 1, C = length of the shortest path = 4.
    check(solve("chain-domain.pddl", "chain-problem.pddl"), 1.0, 4.0)


def test_goal_true_in_initial_state_costs_nothing():
    # init has (at l2) and the goal is (at l2): execution stops at once.
    # P = 1, C = 0.
    check(solve("chain-domain.pddl", "chain-problem-goal-at-start.pddl"), 1.0, 0.0)


# --------------------------------------------------------------------------
# dead ends, retries, safe vs risky
# --------------------------------------------------------------------------


def test_unavoidable_dead_end_caps_goal_probability():
    # start --walk--> ledge --climb--> 0.7 top (goal) / 0.3 fallen.
    # The only plan is walk then climb, so P = 0.7.
    # In "fallen" only `wave` applies and it toggles (waving) forever; the
    # goal is unreachable from there, so it is a dead end and execution
    # stops (wave's cost is never paid).
    # Every run is exactly walk + climb: C = 1 + 1 = 2.
    check(solve("cliff-domain.pddl", "cliff-problem.pddl"), 0.7, 2.0)


def test_unavoidable_dead_end_with_horizon():
    # Same problem with 5 steps: walk + climb fit in 2, so nothing changes:
    # P = 0.7, C = 2 (the fallen states are dead ends within any horizon).
    check(solve("cliff-domain.pddl", "cliff-problem.pddl", horizon=5), 0.7, 2.0)


def test_max_probability_beats_cheaper_risky_route():
    # shortcut: P = 0.9 (0.1 ditch, dead end), C = 1.
    # detour-1, detour-2, detour-3: P = 1, C = 3.
    # Mixing them doesn't help: any use of shortcut gives P <= 0.9.
    # The higher probability wins: P = 1, C = 3.
    check(solve("route-domain.pddl", "route-problem.pddl"), 1.0, 3.0)


def test_retry_loop_quarter_success_costs_four():
    # flip: 0.25 done, 0.75 nothing.  P = 1 (P = 0.25 + 0.75 P).
    # C = 1 + 0.75 C  =>  0.25 C = 1  =>  C = 4.
    check(solve("retry-domain.pddl", "retry-problem.pddl"), 1.0, 4.0)


def test_dead_end_with_retry_rational_probabilities():
    # roll: 2/5 won, 1/5 lost (dead end), 2/5 nothing (retry).
    # P = 2/5 + 2/5 P  =>  3/5 P = 2/5  =>  P = 2/3.
    # C = 1 + 2/5 C (a "lost" run stops, adding nothing)  =>  C = 5/3.
    check(solve("dice-domain.pddl", "dice-problem-roll.pddl"), 2 / 3, 5 / 3)


def test_rational_probabilities_max_probability_choice():
    # Both actions are allowed.
    #   only bet (1/3 won, 2/3 nothing): P = 1, C = 1 / (1/3) = 3.
    #   only roll: P = 2/3, C = 5/3 (see the previous test).
    #   any policy that rolls at least once risks the 1/5 "lost": P < 1.
    # So P = 1, C = 3.
    check(solve("dice-domain.pddl", "dice-problem-both.pddl"), 1.0, 3.0)


# --------------------------------------------------------------------------
# horizon
# --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "horizon, goal_probability, expected_cost",
    [
        # P_H = 1 - 0.75^H; C_H = 1 + 0.75 C_{H-1} with C_0 = 0 (flip until
        # done or no steps left; each flip still has P > 0 while k >= 1).
        (1, 0.25, 1.0),  # 1 - 0.75 = 0.25;  C = 1
        (2, 0.4375, 1.75),  # 1 - 0.5625;  C = 1 + 0.75 * 1
        (3, 0.578125, 2.3125),  # 1 - 0.421875;  C = 1 + 0.75 * 1.75
    ],
)
def test_horizon_truncates_retry_loop(horizon, goal_probability, expected_cost):
    result = solve("retry-domain.pddl", "retry-problem.pddl", horizon=horizon)
    check(result, goal_probability, expected_cost)


def test_horizon_too_short_makes_goal_unreachable():
    # The shortest path to l4 is 4 moves; with 3 steps the goal can't be
    # reached: P = 0.  The initial state is then already a dead end (P = 0
    # within the remaining horizon), so execution stops at once: C = 0.
    check(solve("chain-domain.pddl", "chain-problem.pddl", horizon=3), 0.0, 0.0)


def test_horizon_equal_to_path_length_reaches_goal():
    # With 4 steps the 4-move path fits exactly: P = 1, C = 4.
    check(solve("chain-domain.pddl", "chain-problem.pddl", horizon=4), 1.0, 4.0)


@pytest.mark.parametrize("horizon", [1, 2, 3, 4, 5, None])
def test_goal_negating_a_permanent_atom_is_unreachable_at_every_horizon(horizon):
    # (packed d) holds initially and no action deletes anything (pack only
    # adds), so the goal (not (packed d)) can never hold: P = 0 for every
    # horizon, and the initial state is already a dead end, so C = 0.
    # (4 objects a, b, c, d: the reachable states are the 8 subsets of
    # {a, b, c} packed, with d always packed.)
    check(solve("sticky-domain.pddl", "sticky-problem.pddl", horizon=horizon), 0.0, 0.0)


@pytest.mark.parametrize(
    "horizon, goal_probability, expected_cost",
    [
        # H = 1: shortcut P = 0.9, C = 1;  detour-1 P = 0 (needs 3 steps).
        (1, 0.9, 1.0),
        # H = 2: the detour still does not fit (P = 0); shortcut P = 0.9, C = 1.
        (2, 0.9, 1.0),
        # H = 3: the detour fits: P = 1, C = 3 beats shortcut's P = 0.9.
        (3, 1.0, 3.0),
    ],
)
def test_horizon_switches_safe_detour_to_risky_shortcut(horizon, goal_probability, expected_cost):
    result = solve("route-domain.pddl", "route-problem.pddl", horizon=horizon)
    check(result, goal_probability, expected_cost)


@pytest.mark.parametrize(
    "horizon, goal_probability, expected_cost",
    [
        # gamble: 0.6 arrive, 0.4 stay at start; walk-1 + walk-2: sure, 2 steps.
        # H=1: gamble P = 0.6, C = 1;  walk-1 P = 0.
        (1, 0.6, 1.0),
        # H=2: walk: P = 1, C = 2.  gamble then (1 left) gamble:
        #      P = 0.6 + 0.4 * 0.6 = 0.84 < 1.  So P = 1, C = 2.
        (2, 1.0, 2.0),
        # H=3: gamble, then walk if it failed (2 steps left): P = 1,
        #      C = 1 + 0.4 * 2 = 1.8  <  walk now: C = 2.  So P = 1, C = 1.8.
        #      (gamble twice leaves 1 step: P < 1.)
        (3, 1.0, 1.8),
        # H=4: gamble, then act as with H=3: C = 1 + 0.4 * 1.8 = 1.72 < 2.
        (4, 1.0, 1.72),
        # No horizon: gamble forever, P = 1, C = 1 + 0.4 C => C = 5/3 < 2.
        (None, 1.0, 5 / 3),
    ],
)
def test_horizon_policy_is_non_stationary(horizon, goal_probability, expected_cost):
    # The best action at "start" depends on the steps left (gamble with >= 3
    # left, walk with exactly 2 left).
    result = solve("hedge-domain.pddl", "hedge-problem.pddl", horizon=horizon)
    check(result, goal_probability, expected_cost)


@pytest.mark.parametrize(
    "horizon, goal_probability, expected_cost",
    [
        # A = no (half), B = (half).  step-up: A -> 0.5 B / 0.5 A.
        # step-top: B -> 0.8 goal / 0.2 A.  (Each state has one action.)
        # H=1: from A one step can't reach the goal: P = 0, dead end, C = 0.
        (1, 0.0, 0.0),
        # H=2: P_2(A) = 0.5 * P_1(B) + 0.5 * P_1(A) = 0.5 * 0.8 + 0 = 0.4.
        #      C_2(A) = 1 + 0.5 C_1(B) + 0.5 C_1(A) = 1 + 0.5 * 1 + 0.5 * 0
        #      = 1.5, where C_1(B) = 1 (step-top; its 0.2 slip leaves A with
        #      0 steps: stop) and C_1(A) = 0 (A with 1 step is a dead end).
        (2, 0.4, 1.5),
        # H=3: P_2(B) = 0.8 + 0.2 P_1(A) = 0.8, C_2(B) = 1 + 0.2 * 0 = 1.
        #      P_3(A) = 0.5 * 0.8 + 0.5 * 0.4 = 0.6.
        #      C_3(A) = 1 + 0.5 * 1 + 0.5 * 1.5 = 2.25.
        (3, 0.6, 2.25),
    ],
)
def test_horizon_stops_where_goal_is_out_of_reach_in_remaining_steps(
    horizon, goal_probability, expected_cost
):
    result = solve("ladder-combined.pddl", horizon=horizon)
    check(result, goal_probability, expected_cost)


# --------------------------------------------------------------------------
# effects
# --------------------------------------------------------------------------


def test_nested_probabilistic_effect_distribution():
    # gamble (once): (probabilistic 0.5 (and (a) (probabilistic 0.4 (b)))):
    #   0.5 * 0.4 = 0.2 -> {a, b}: goal (b).
    #   0.5 * 0.6 = 0.3 -> {a}: finish retries 0.5 -> P = 1, C = 1/0.5 = 2.
    #   0.5             -> {}: gamble used up, finish needs (a): dead end.
    # P = 0.2 + 0.3 * 1 = 0.5;  C = 1 + 0.3 * 2 = 1.6.
    # (Reading a and b as independent would give P = 0.7.)
    check(solve("nested-domain.pddl", "nested-problem.pddl"), 0.5, 1.6)


@pytest.mark.parametrize(
    "problem, goal_probability",
    [
        # (charged) holds.  Each action is one-shot, so C = 1 and P is the
        # best single action's chance of (lit).
        # zap: (probabilistic 0.6 (when (charged) (lit)) 0.4 (when (not
        #   (charged)) (lit))), and it deletes (charged); the `when`s read
        #   the state before the action, so (lit) with 0.6.
        # boost: (when (charged) (probabilistic 0.5 (lit))) -> 0.5.
        # max(0.6, 0.5) = 0.6.
        ("wiring-problem-charged.pddl", 0.6),
        # (charged) is false: zap -> 0.4 (second branch); boost -> 0.9
        # (second `when`).  max(0.4, 0.9) = 0.9.
        ("wiring-problem-uncharged.pddl", 0.9),
    ],
)
def test_when_inside_probabilistic_and_probabilistic_inside_when(problem, goal_probability):
    # The two problems share a domain: if the `when` conditions are read after
    # the effects, or ignored, the answers change (0.5 / 0.95 / 1.0 ...).
    check(solve("wiring-domain.pddl", problem), goal_probability, 1.0)


def test_conditional_effect_with_false_condition_is_not_applied():
    # Not armed: press adds (done) and, as (not (armed)) holds, (clean);
    # (when (armed) (broken)) doesn't fire.  Goal (done) (clean) (not broken)
    # holds after one press: P = 1, C = 1.
    check(solve("switchboard-domain.pddl", "switchboard-problem-unarmed.pddl"), 1.0, 1.0)


def test_conditional_effect_with_true_condition_forces_detour():
    # Armed: pressing at once gives (broken) and no (clean), and press can't
    # run again -> dead end.  disarm, then press: P = 1, C = 2.
    check(solve("switchboard-domain.pddl", "switchboard-problem-armed.pddl"), 1.0, 2.0)


def test_forall_effect_with_conditional_body():
    # master-switch: (forall (?l - lamp) (when (wired ?l) (on ?l))) turns on
    # l1, l2 (wired) but not l3.  Goal: every lamp on.
    #   master-switch + flip-one l3 = 2;   flip-one x3 = 3.
    # P = 1, C = 2.  (Ignoring the `when` would give 1.)
    check(solve("lamps-domain.pddl", "lamps-problem.pddl"), 1.0, 2.0)


def test_add_wins_over_delete_in_same_effect():
    # work: (and (not (p)) (p) (done)); the add wins, so (p) stays true and
    # the goal (p) (done) holds after one step: P = 1, C = 1.
    # (If the delete won, restore would be needed: C = 2.)
    check(solve("toggle-domain.pddl", "toggle-problem.pddl"), 1.0, 1.0)


# --------------------------------------------------------------------------
# action costs and rewards
# --------------------------------------------------------------------------


def test_total_cost_cheap_retry_beats_sure_expensive_action():
    # cheap: cost 1, 0.5 success, else nothing:  C = 1 + 0.5 C  =>  C = 2.
    # sure:  cost 3, always succeeds:  C = 3.   Both P = 1.
    # Bellman: C = min(1 + 0.5 C, 3) = 2.  P = 1, C = 2.
    check(solve("costs-domain.pddl", "costs-problem-cheap.pddl"), 1.0, 2.0)


def test_total_cost_max_probability_beats_cheap_risky_action():
    # (cheap) isn't allowed here.
    # risky: cost 1, 0.95 done, 0.05 broken (dead end): P = 0.95, C = 1.
    # sure:  cost 3: P = 1, C = 3.   Any policy that uses risky has P < 1.
    # P = 1, C = 3.
    check(solve("costs-domain.pddl", "costs-problem-bridge.pddl"), 1.0, 3.0)


def test_rewards_do_not_change_unit_costs():
    # No total-cost, so each action costs 1; (increase (reward) N) and
    # (:goal-reward 10) are ignored for costs.
    #   direct: 1 step (reward 5);  visit-shop + leave-shop: 2 steps (reward 100).
    # P = 1, C = 1.  (Rewards as costs would give 5; as negative costs, the
    # shop route with cost -100 or so.)
    check(solve("bonus-domain.pddl", "bonus-problem.pddl"), 1.0, 1.0)


# --------------------------------------------------------------------------
# quantified / disjunctive conditions, typing, constants
# --------------------------------------------------------------------------


def test_forall_imply_or_goal_with_exists_precondition():
    # Items: a (red, fragile, light), b (heavy, not red), c (red, heavy), d (light).
    # pack ?x needs (or (red ?x) (not (heavy ?x))): a, c, d packable, b never.
    # Goal:
    #   (sealed): seal needs (forall (?x) (imply (fragile ?x) (packed ?x))) -> pack a;
    #   (forall (?x) (imply (not (red ?x)) (not (packed ?x)))) -> b, d stay unpacked
    #     (nothing unpacks, so packing d is a dead end);
    #   (or (ready) (packed d)) -> (ready), i.e. prepare + announce, and announce
    #     needs (exists (?x) (and (packed ?x) (heavy ?x))) -> pack c (b can't be packed).
    # Plan: pack a, seal, pack c, prepare, announce: P = 1, C = 5.
    # (Ignoring the exists gives 4; ignoring the goal's forall/imply gives 3.)
    check(solve("packing-domain.pddl", "packing-problem-forall.pddl"), 1.0, 5.0)


def test_exists_goal():
    # Goal (exists (?x) (and (packed ?x) (heavy ?x))): heavy items b, c; only
    # c can be packed.  pack c: P = 1, C = 1.
    check(solve("packing-domain.pddl", "packing-problem-exists.pddl"), 1.0, 1.0)


def test_type_hierarchy_subtypes_inherit_and_supertypes_excluded():
    # Types: pickup < truck < vehicle, car < vehicle.  c1 - car, p1 - pickup.
    # drive (?v - vehicle): both; road s->m->g (2 steps).
    # express (?t - truck): only p1 (a pickup, so a truck); rail s->g (1 step).
    # Best: express p1 (1) + drive c1 s->m, m->g (2) -> P = 1, C = 3.
    # (A car allowed on express: 2; no pickup < truck link: 4.)
    check(solve("fleet-domain.pddl", "fleet-problem.pddl"), 1.0, 3.0)


def test_domain_constants_and_equality_preconditions():
    # Constant `hub` (domain).  pk1 at a, pk2 at b; links a->hub, b->c, c->hub;
    # airport b.  airlift needs (= ?to hub); consolidate needs two different
    # packages, (not (= ?p1 ?p2)), at the hub.  Goal (bundled) (at pk1 hub).
    #   ship pk1 a->hub (1) + airlift pk2 b->hub (1) + consolidate (1) = 3
    #   (shipping pk2 b->c->hub instead costs 2, total 4).
    # P = 1, C = 3.  (If ?p1 = ?p2 were allowed: 2; if (= ...) were never true: 4.)
    check(solve("courier-domain.pddl", "courier-problem.pddl"), 1.0, 3.0)


def test_single_file_with_domain_and_problem():
    # A = no (half), B = (half).
    # C(A) = 1 + 0.5 C(B) + 0.5 C(A)  =>  C(A) = 2 + C(B)
    # C(B) = 1 + 0.2 C(A) (0.8 goal)   =>  C(A) = 3 + 0.2 C(A)  =>  C(A) = 3.75.
    # Nothing is a dead end: P = 1, C = 3.75.
    check(solve("ladder-combined.pddl"), 1.0, 3.75)


# --------------------------------------------------------------------------
# bad input: exit code 2, no traceback, PATH:LINE:COL: message
# --------------------------------------------------------------------------


def test_bad_input_unbalanced_parenthesis():
    # The domain is closed on line 9; line 10 is "   )": column 4.
    bad_input(
        ["bad-syntax-domain.pddl", "retry-problem.pddl"],
        "bad-syntax-domain.pddl",
        line=10,
        cols={4: ")"},
        message=r"\)|paren|unbalanced|unmatched|unexpected|extra",
    )


def test_bad_input_undefined_predicate():
    # Line 9: "                       (in-hand ?x) (holding ?x))"
    #   "(holding" starts at column 37, "holding" at 38.
    bad_input(
        ["bad-undefined-predicate-domain.pddl", "grabber-problem.pddl"],
        "bad-undefined-predicate-domain.pddl",
        line=9,
        cols={37: "(holding", 38: "holding"},
        message=r"\bholding\b",
    )


def test_bad_input_undefined_type():
    # Line 8: "                 ?y - gizmo)": "gizmo" starts at column 23.
    bad_input(
        ["bad-undefined-type-domain.pddl", "grabber-problem.pddl"],
        "bad-undefined-type-domain.pddl",
        line=8,
        cols={23: "gizmo"},
        message=r"\bgizmo\b",
    )


def test_bad_input_undefined_object_in_problem():
    # The error is in the problem, so the problem's path is reported.
    # Line 9: "              (at pk1 hub) (at pk9 hub))))"
    #   "(at pk9" starts at column 28, "pk9" at 32.
    bad_input(
        ["courier-domain.pddl", "bad-undefined-object-problem.pddl"],
        "bad-undefined-object-problem.pddl",
        line=9,
        cols={28: "(at pk9", 32: "pk9"},
        message=r"\bpk9\b",
    )


def test_bad_input_undefined_constant_in_domain():
    # Line 10: "    :effect (and (not (at ?p hub)) (at ?p depot))))"
    #   "(at ?p depot" starts at column 36, "depot" at 43.
    bad_input(
        ["bad-undefined-constant-domain.pddl", "courier-lite-problem.pddl"],
        "bad-undefined-constant-domain.pddl",
        line=10,
        cols={36: "(at ?p depot", 43: "depot"},
        message=r"\bdepot\b",
    )


def test_bad_input_arity_mismatch():
    # `located` takes 1 argument.  Line 9:
    # "    :effect (and (not (located ?from)) (located ?to ?from))))"
    #   "(located ?to" starts at column 40, "located" at 41.
    bad_input(
        ["bad-arity-domain.pddl", "walker-problem.pddl"],
        "bad-arity-domain.pddl",
        line=9,
        cols={40: "(located ?to", 41: "located ?to"},
        message=r"\blocated\b",
    )


def test_bad_input_probabilities_sum_above_one():
    # 0.6 + 0.5 = 1.1 > 1.  Line 9:
    # "                 (probabilistic 0.6 (done) 0.5 (not (coin))))))"
    #   "(probabilistic" starts at column 18, "probabilistic" at 19.
    bad_input(
        ["bad-probability-sum-domain.pddl", "retry-problem.pddl"],
        "bad-probability-sum-domain.pddl",
        line=9,
        cols={18: "(probabilistic", 19: "probabilistic"},
        message=r"probabilit|sum|exceed|greater|> ?1",
    )


def test_bad_input_unsupported_requirement():
    # Line 4: "                 :probabilistic-effects :durative-actions)"
    #   ":durative-actions" starts at column 41.
    bad_input(
        ["bad-requirement-domain.pddl", "retry-problem.pddl"],
        "bad-requirement-domain.pddl",
        line=4,
        cols={41: ":durative-actions"},
        message=r"durative-actions",
    )


def test_bad_input_in_single_combined_file():
    # The problem part of a single file: `half` has no parameters but is used
    # with one.  Line 19: "  (:goal (and (top) (half rung))))"
    #   "(half rung" starts at column 21, "half" at 22.
    bad_input(
        ["bad-combined-arity.pddl"],
        "bad-combined-arity.pddl",
        line=19,
        cols={21: "(half rung", 22: "half rung"},
        message=r"\bhalf\b",
    )


# --------------------------------------------------------------------------
# the edges: nesting, huge costs, odd bytes, odd limits
# --------------------------------------------------------------------------


def _nested(kind: str, depth: int) -> str:
    """A domain whose one action's precondition nests ``depth`` ``(and ...)`` or ``(not (not
    ...))`` levels around ``(p)`` (an even number of ``not``: the precondition is ``(p)``)."""
    formula = "(p)"
    for _ in range(depth):
        formula = f"({kind} {formula})"
    return (f"(define (domain d) (:requirements :negative-preconditions)\n"
            f" (:predicates (p) (q))\n"
            f" (:action a :parameters () :precondition {formula} :effect (q)))\n"
            f"(define (problem x) (:domain d) (:init (p)) (:goal (q)))\n")


@pytest.mark.parametrize("kind", ["and", "not"])
def test_deep_nesting_parses_up_to_the_limit_and_is_an_error_past_it(tmp_path, kind):
    ok = tmp_path / "ok.pddl"
    ok.write_text(_nested(kind, 96))  # 98 levels with the action's own lists
    done = run_cli(ok, "--json")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout.splitlines()[-1])["goal_probability"] == 1.0
    deep = tmp_path / "deep.pddl"
    deep.write_text(_nested(kind, 500))
    refused = run_cli(deep)
    assert refused.returncode == 2 and "Traceback" not in refused.stderr
    # Line 3 is " (:action a ... :precondition (X (X ...": the 101st "(" opens level 101.
    column = len(" (:action a :parameters () :precondition ") + 1 + (101 - 3) * (len(kind) + 2)
    assert refused.stderr.strip() == (f"{deep}:3:{column}: error: lists nested more than 100 "
                                      f"deep")


def test_costs_that_overflow_a_float_leave_the_goal_reachable(tmp_path):
    # p -a-> q -b-> r, each 1e308: the goal is certain; its cost, 2e308, overflows to inf.
    path = tmp_path / "costly.pddl"
    path.write_text(
        "(define (domain c) (:requirements :action-costs) (:predicates (p) (q) (r))\n"
        " (:functions (total-cost))\n"
        " (:action a :precondition (p) :effect (and (q) (increase (total-cost) 1e308)))\n"
        " (:action b :precondition (q) :effect (and (r) (increase (total-cost) 1e308))))\n"
        "(define (problem x) (:domain c) (:init (p)) (:goal (r))"
        " (:metric minimize (total-cost)))\n")
    done = run_cli(path, "--json")
    assert done.returncode == 0, done.stderr
    report = json.loads(done.stdout.splitlines()[-1])  # strict JSON: no bare Infinity
    assert report["goal_probability"] == 1.0 and report["expected_cost"] == "inf"


def test_undecodable_bytes_and_nul_in_a_name_are_escaped_in_the_message(tmp_path):
    path = tmp_path / "odd.pddl"
    path.write_bytes(b"(define (domain d) (:predicates (p))\n (:action a :parameters () "
                     b":precondition (q\x00\xff) :effect (p)))\n"
                     b"(define (problem x) (:domain d) (:init) (:goal (p)))\n")
    refused = run_cli(path)
    assert refused.returncode == 2
    # Line 2: " (:action a :parameters () :precondition (q..." puts "q" at column 43.
    assert refused.stderr.strip() == f"{path}:2:43: error: undefined predicate 'q\\x00\\xff'"


@pytest.mark.parametrize("limit", ["nan", "-1", "0", "soon"])
def test_a_time_limit_that_is_not_a_positive_number_is_bad_input(limit):
    refused = run_cli("--example", "--time-limit", limit)
    assert refused.returncode == 2 and "--time-limit" in refused.stderr
    assert "Traceback" not in refused.stderr
