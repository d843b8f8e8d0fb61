"""Reference SSP solver for the benchmark: scikit-decide's LRTDP on a PPDDL problem.

What: load a PPDDL domain/problem with scikit-decide's plado-based ``PladoPPddlDomain``,
solve it with scikit-decide's LRTDP (C++ core, ``skdecide.hub.solver.lrtdp.LRTDP``), then
evaluate the greedy policy it returns (goal probability, expected cost until termination,
number of reachable policy states).

Why these settings:

* By default LRTDP gives a non-goal terminal state (a dead end: no applicable action) the
  value of the heuristic there, i.e. 0 with the default heuristic, so a policy that drives
  into a dead end looks *cheap* (triangle-tireworld p01 comes out at 1.5 instead of 6.25).
  We pass ``terminal_value=lambda s: Value(cost=DEAD_END_COST)`` and, by default, a heuristic
  that also returns ``DEAD_END_COST`` at non-goal terminal states (0 elsewhere). That is the
  usual "fixed dead-end penalty" SSP (the penalty is 500 here), whose optimal policy maximises
  the goal probability first whenever the penalty exceeds every cost-to-goal.
* plado reads exactly one ``define`` per file, so problem files that embed their domain are
  split first (:mod:`pddl_files`).
* The domain costs every action 1 unless the PDDL has a ``total-cost`` fluent; the IPPC
  files use ``(reward)`` instead, so it is unit cost, like the reference values in
  shared/ppddl/README.md.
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

    ``expected_cost`` is LRTDP's value of the initial state (dead ends count
    ``dead_end_cost``); ``policy_cost`` is the expected cost the greedy policy accumulates
    until it stops at a goal or a dead end (no penalty), so that
    ``expected_cost ~= policy_cost + dead_end_cost * (1 - goal_probability)``.
    """

    status: str  # "ok", or "unconverged" if the initial state was not labelled solved
    goal_probability: float | None
    expected_cost: float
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


def evaluate_policy(
    domain: Any,
    policy: dict[Any, tuple[Any, Any]],
    s0: Any,
    tol: float = 1e-12,
    max_sweeps: int = 100_000,
) -> tuple[float, float, int, int]:
    """Evaluate a greedy policy exactly on the states it reaches from ``s0``.

    Returns ``(goal_probability, expected_cost_until_termination, policy_size, open)``,
    where ``open`` counts reachable non-terminal states without a policy entry (counted as
    failures with no further cost). Why: LRTDP's value mixes the dead-end penalty into the
    cost; the goal probability has to be computed from the policy itself.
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
    return prob[0], cost[0], len(order), n_open


def solve_ppddl(
    domain_path: str | Path,
    problem_path: str | Path,
    workdir: str | Path,
    *,
    dead_end_cost: float = DEAD_END_COST,
    epsilon: float = 1e-4,
    heuristic: str = "deadend",
    time_budget_s: float | None = None,
    max_depth: int = 1000,
    evaluate: bool = True,
) -> LrtdpResult:
    """Solve one PPDDL problem with scikit-decide's LRTDP and measure it.

    ``heuristic`` is ``"deadend"`` (see :func:`dead_end_heuristic`) or ``"zero"``;
    ``terminal_value`` is always set to ``dead_end_cost``.
    """
    t_start = time.perf_counter()
    from skdecide import Value
    from skdecide.hub.domain.plado import PladoPPddlDomain
    from skdecide.hub.solver.lrtdp import LRTDP

    from .pddl_files import split_for_plado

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
            "import_time_s": t_imported - t_start,
        },
    )
    if evaluate:
        t0 = time.perf_counter()
        eval_domain = factory()
        p_goal, c_pol, size, n_open = evaluate_policy(eval_domain, solver.get_policy(), s0)
        result.goal_probability = p_goal
        result.policy_cost = c_pol
        result.policy_size = size
        result.policy_open_states = n_open
        result.eval_time_s = time.perf_counter() - t0
    return result
