"""Reference SSP solver for the benchmark: scikit-decide's LRTDP on a PPDDL problem.

What: load a PPDDL domain/problem with scikit-decide's plado-based ``PladoPPddlDomain``,
solve it with scikit-decide's LRTDP (C++ core, ``skdecide.hub.solver.lrtdp.LRTDP``), then
evaluate the greedy policy it returns (goal probability, expected cost until termination,
number of reachable policy states).

Why these settings:

* By default LRTDP gives a non-goal terminal state (a dead end: no applicable action) the
  value of the heuristic there, i.e. 0 with the default heuristic, so a policy that drives
  into a dead end looks *cheap* (triangle-tireworld p01 comes out at 1.5 instead of 6.25).
  We always pass ``terminal_value=lambda s: Value(cost=DEAD_END_COST)``: that alone fixes it
  in 1.1.1 (the C++ core then ignores the heuristic at terminal states). The heuristic is 0
  by default; ``heuristic="deadend"`` also returns ``DEAD_END_COST`` at non-goal terminal
  states, which gives the same values but costs 20-40 % more time (one more Python
  ``is_terminal`` per new state). This is the usual "fixed dead-end penalty" SSP (500 here),
  whose optimal policy maximises the goal probability first whenever the penalty exceeds
  every cost-to-goal. A state with actions from which the goal is unreachable is *not* a
  dead end to LRTDP: its policy wanders on until it reaches a terminal state, and that
  wandering is part of ``policy_cost``.
* plado reads exactly one ``define`` per file, so problem files that embed their domain are
  split first (:mod:`pddl_files`).
* The domain costs every action 1 unless the PDDL has a ``total-cost`` fluent; the IPPC
  files use ``(reward)`` instead, so it is unit cost, like the reference values in
  shared/ppddl/README.md.
* plado 0.1.6 gets outcome distributions wrong when an outcome mixes plain and conditional
  effects (ex-blocksworld); :mod:`plado_fix` patches that one method (on by default).
* Only LRTDP is used: scikit-decide's iLAO* and AO* crash once a dead end enters the
  solution graph.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

DEAD_END_COST: float = 500.0


@dataclass
class LrtdpResult:
    """What one LRTDP run on one problem measured.

    ``value`` is LRTDP's value of the initial state (dead ends count ``dead_end_cost``);
    ``policy_cost`` is the expected cost the greedy policy accumulates until it stops at a
    goal or a dead end (a state without applicable action; no penalty), so that
    ``value ~= policy_cost + dead_end_cost * (1 - goal_probability)``. ``expected_cost`` is
    the expected cost until the goal or a state from which the policy cannot reach the goal
    any more (what ``stamp ssp`` reports), or ``value`` if the policy was not evaluated.
    The two differ only when the goal probability is below 1 and the policy keeps acting in
    hopeless states (LRTDP does: to it, only a state without actions is a dead end).
    """

    status: str  # "ok", or "unconverged" if the initial state was not labelled solved
    goal_probability: float | None
    expected_cost: float
    value: float
    policy_cost: float | None
    states_expanded: int  # states in LRTDP's search graph (get_nb_explored_states)
    solved_states: int
    rollouts: int
    policy_size: int | None  # non-terminal states reachable under the greedy policy
    policy_open_states: int | None  # reachable states the policy does not cover
    time_s: float  # parse + solve, as seen by the user (no imports, no evaluation)
    load_time_s: float
    solve_time_s: float
    solver_time_ms: int  # LRTDP's own get_solving_time()
    eval_time_s: float | None
    settings: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict, with the same core keys as ``stamp ssp --json``."""
        return asdict(self)


def dead_end_heuristic(dead_end_cost: float) -> Callable[[Any, Any], Any]:
    """Heuristic: ``dead_end_cost`` at non-goal terminal states, 0 elsewhere (admissible
    for the penalised SSP)."""
    from skdecide import Value

    def h(domain: Any, state: Any) -> Any:
        if domain.is_terminal(state) and not domain.is_goal(state):
            return Value(cost=dead_end_cost)
        return Value(cost=0)

    return h


@dataclass
class PolicyEval:
    """Exact evaluation of a policy from the initial state."""

    goal_probability: float
    cost_to_termination: float  # until a goal or a state without applicable action
    cost_to_hopeless: float  # until a goal or a state whose goal probability is 0
    policy_size: int  # reachable non-terminal states with a policy entry
    open_states: int  # reachable non-terminal states without one (counted as failures)


def evaluate_policy(
    domain: Any,
    policy: dict[Any, tuple[Any, Any]],
    s0: Any,
    tol: float = 1e-12,
    max_sweeps: int = 100_000,
) -> PolicyEval:
    """Evaluate a greedy policy exactly (iterative, Gauss-Seidel) on the states it reaches
    from ``s0``. Why: LRTDP's value mixes the dead-end penalty into the cost; the goal
    probability and the cost have to be computed from the policy itself.
    """
    index: dict[Any, int] = {s0: 0}
    states: list[Any] = [s0]
    # per state: None for absorbing, else list of (successor index, prob, cost)
    succ: list[list[tuple[int, float, float]] | None] = []
    goal_flag: list[bool] = []
    n_open = 0
    i = 0
    while i < len(states):
        s = states[i]
        i += 1
        if domain.is_goal(s):
            succ.append(None)
            goal_flag.append(True)
            continue
        goal_flag.append(False)
        if domain.is_terminal(s) or s not in policy:
            if not domain.is_terminal(s):
                n_open += 1
            succ.append(None)
            continue
        action = policy[s][0]
        outs: list[tuple[int, float, float]] = []
        for ns, p in domain.get_next_state_distribution(s, action).get_values():
            c = float(domain.get_transition_value(s, action, ns).cost)
            j = index.get(ns)
            if j is None:
                j = index[ns] = len(states)
                states.append(ns)
            outs.append((j, float(p), c))
        succ.append(outs)
    n = len(states)
    prob = [1.0 if goal_flag[k] else 0.0 for k in range(n)]
    cost = [0.0] * n
    order = [k for k in range(n - 1, -1, -1) if succ[k] is not None]
    for _ in range(max_sweeps):
        delta = 0.0
        for k in order:
            outs = succ[k]
            assert outs is not None
            p_new = 0.0
            c_new = 0.0
            for j, p, c in outs:
                p_new += p * prob[j]
                c_new += p * (c + cost[j])
            d = max(abs(p_new - prob[k]), abs(c_new - cost[k]))
            if d > delta:
                delta = d
            prob[k] = p_new
            cost[k] = c_new
        if delta < tol:
            break
    # Cost until the goal or a state from which the policy can no longer reach it.
    hopeless = [prob[k] <= 1e-12 for k in range(n)]
    cost2 = [0.0] * n
    live = [k for k in order if not hopeless[k]]
    for _ in range(max_sweeps):
        delta = 0.0
        for k in live:
            outs = succ[k]
            assert outs is not None
            c_new = 0.0
            for j, p, c in outs:
                c_new += p * (c + (0.0 if hopeless[j] else cost2[j]))
            if abs(c_new - cost2[k]) > delta:
                delta = abs(c_new - cost2[k])
            cost2[k] = c_new
        if delta < tol:
            break
    return PolicyEval(prob[0], cost[0], cost2[0], len(order), n_open)


def solve_ppddl(
    domain_path: str | Path,
    problem_path: str | Path,
    workdir: str | Path,
    *,
    dead_end_cost: float = DEAD_END_COST,
    epsilon: float = 1e-4,
    heuristic: str = "zero",
    time_budget_s: float | None = None,
    max_depth: int = 1000,
    evaluate: bool = True,
    fix_plado: bool = True,
) -> LrtdpResult:
    """Solve one PPDDL problem with scikit-decide's LRTDP and measure it.

    ``heuristic`` is ``"zero"`` or ``"deadend"`` (see :func:`dead_end_heuristic`);
    ``terminal_value`` is always set to ``dead_end_cost``. ``fix_plado`` installs
    :mod:`plado_fix` (plado 0.1.6 computes wrong outcome distributions for actions that mix
    plain effects with conditional effects in probabilistic outcomes).
    """
    t_start = time.perf_counter()
    from skdecide import Value
    from skdecide.hub.domain.plado import PladoPPddlDomain
    from skdecide.hub.solver.lrtdp import LRTDP

    from .pddl_files import split_for_plado

    if fix_plado:
        from . import plado_fix

        plado_fix.apply()

    t_imported = time.perf_counter()
    dom_file, prob_file = split_for_plado(domain_path, problem_path, workdir)
    dom_s, prob_s = str(dom_file), str(prob_file)

    def factory() -> Any:
        return PladoPPddlDomain(dom_s, prob_s)

    kwargs: dict[str, Any] = {}
    if heuristic == "deadend":
        kwargs["heuristic"] = dead_end_heuristic(dead_end_cost)
    elif heuristic != "zero":
        raise ValueError(f"unknown heuristic {heuristic!r}")
    if time_budget_s is not None:
        kwargs["time_budget"] = int(time_budget_s * 1000)
    # The constructor calls factory() once (get_domain), so parsing is timed here.
    solver = LRTDP(
        domain_factory=factory,
        terminal_value=lambda s: Value(cost=dead_end_cost),
        epsilon=epsilon,
        max_depth=max_depth,
        **kwargs,
    )
    domain = solver.get_domain()
    s0 = domain.get_initial_state()
    t_loaded = time.perf_counter()
    solver.solve_from(s0)
    t_solved = time.perf_counter()

    value = float(solver.get_utility(s0).cost)
    solved = solver.get_solved_states()
    status = "ok" if s0 in solved else "unconverged"
    result = LrtdpResult(
        status=status,
        goal_probability=None,
        expected_cost=value,
        value=value,
        policy_cost=None,
        states_expanded=int(solver.get_nb_explored_states()),
        solved_states=len(solved),
        rollouts=int(solver.get_nb_rollouts()),
        policy_size=None,
        policy_open_states=None,
        time_s=t_solved - t_imported,
        load_time_s=t_loaded - t_imported,
        solve_time_s=t_solved - t_loaded,
        solver_time_ms=int(solver.get_solving_time()),
        eval_time_s=None,
        settings={
            "dead_end_cost": dead_end_cost,
            "epsilon": epsilon,
            "heuristic": heuristic,
            "max_depth": max_depth,
            "time_budget_s": time_budget_s,
            "fix_plado": fix_plado,
            "import_time_s": t_imported - t_start,
        },
    )
    if evaluate:
        t0 = time.perf_counter()
        eval_domain = factory()
        ev = evaluate_policy(eval_domain, solver.get_policy(), s0)
        result.goal_probability = ev.goal_probability
        result.policy_cost = ev.cost_to_termination
        result.expected_cost = ev.cost_to_hopeless
        result.policy_size = ev.policy_size
        result.policy_open_states = ev.open_states
        result.eval_time_s = time.perf_counter() - t0
    return result
