"""What ``bench/mutation.py`` knows beyond the generated mutants: the named bugs the suite once
let through (each must be killed), and the surviving mutants that change no behaviour, with
the reason (listed, not counted as killed)."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Named:
    """A hand-written bug: ``old`` (text that occurs once in ``module``) becomes ``new``."""

    name: str
    module: str
    old: str
    new: str


NAMED = [
    Named("held object not checked against the scene", "workers/replay.py",
          "        if held_id is not None:\n            held_box",
          "        if False:\n            held_box"),
    Named("priority 1/c, ignoring p", "coordinator/solve_state.py",
          "return reach[node.id] * ev.best_ratio / (1 + node.failures)",
          "return ev.best_ratio / (1 + node.failures)"),
    Named("priority without the failure penalty", "coordinator/solve_state.py",
          "return reach[node.id] * ev.best_ratio / (1 + node.failures)",
          "return reach[node.id] * ev.best_ratio"),
    Named("result matched by job id alone", "coordinator/worker_pool.py",
          "current = lease is not None and (lease.job.job_id, lease.job.attempt) == answer",
          "current = lease is not None and lease.job.job_id == answer[0]"),
    Named("no preference for the worker that ran the problem", "coordinator/pool_workers.py",
          "rank = (digest not in w.info.scenes) * 2 + (w.last_problem != problem)",
          "rank = (digest not in w.info.scenes) * 2"),
    Named("lazy abstraction behaves as eager", "coordinator/solve_state.py",
          'if self.options.abstraction == "lazy":', "if False:"),
    Named("LAO* never converges (every test must fail on its budget, none hang)",
          "coordinator/ssp/lao.py",
          "if tips == 0 and p_residual < EPSILON:", "if False:"),
    Named("a node labelled solved before its greedy successors are", "coordinator/ssp/lao.py",
          "if not SOLVED[child]:", "if False:"),
    Named("outcome cache keyed without the state", "common/ground_task.py",
          "key = (action, state & mask)", "key = (action, 0)"),
    Named("collision margin 10 cm instead of 1 mm", "workers/collision.py",
          "PENETRATION_MARGIN = 1e-3", "PENETRATION_MARGIN = 0.1"),
]


EQUIVALENT: dict[str, str] = {
    "coordinator/worker_pool.py:86:14:const": "ROLL_CALL_S 5 -> 6 s: a period no test may pin "
                                              "down without timing the pool",
    # Line numbers of the solver as of the solved labels (2026-12-22).
    "coordinator/ssp/lao.py:146:55:compare0": "bc <= INFINITY in a backup's change: an infinite "
                                              "cost is a change for one pass, then old and new "
                                              "are both infinite; the same values",
    "coordinator/ssp/lao.py:100:29:compare0": "qp > bp - TIE for >=: differs only when the two "
                                              "floats are exactly TIE apart",
    "coordinator/ssp/graph.py:73:26:const": "a fresh node's best -2, not -1: every reader "
                                            "tests best < 0",
    "coordinator/ssp/graph.py:99:31:const": "1 step, not 0, for a state the zero heuristic finds "
                                            "open: steps only count against steps left, and a "
                                            "node with none left is terminal before",
    "coordinator/ssp/lao.py:121:22:const": "the first traversal's stamp 2, not 1: marks start "
                                           "at 0, and any stamp above it is new",
    "coordinator/ssp/lao.py:143:11:compare0": "a dead end below TIE, not at it: differs only for "
                                              "a P of exactly TIE (1e-9)",
    "coordinator/ssp/lao.py:144:38:const": "a dead end's best -2, not -1: every reader tests "
                                           "best < 0 (a collapsed member then reports a switch "
                                           "once: one more pass, the same values)",
    "coordinator/ssp/lao.py:166:29:compare0": "P settled at a residual of exactly EPSILON too: "
                                              "differs only for a change of exactly 1e-10",
    "coordinator/ssp/lao.py:226:37:compare0": "a C change counted where the old C is infinite: "
                                              "only where a cost overflowed floats, one more "
                                              "pass, the same values",
    "coordinator/ssp/lao.py:228:23:compare0": "a C change of 0 negated: -0.0 is 0.0",
    "coordinator/ssp/lao.py:266:46:compare0": "the clock check inside a pass at >= for >: equal "
                                              "readings only",
    "coordinator/solve_state.py:199:59:const": "infeasible with coverage up to 1, not 0, once "
                                               "the goal is out of reach: the coverage is "
                                               "never above the goal probability, so it is 0",
    "coordinator/ssp/lao.py:146:73:compare0": "a collapsed member's C change counted where the "
                                              "old C is infinite: only where a cost overflowed "
                                              "floats, one more pass, the same values",
    "coordinator/ssp/lao.py:223:19:compare0": "the P residual kept at >= for >: the same "
                                              "maximum",
    "coordinator/ssp/traps.py:76:20:const": "the leaving walk's flag left up after a sweep that "
                                            "gave no member an action: a collapsed set is "
                                            "strongly connected by actions that stay in it, so "
                                            "the sweeps give every member one and stop",
    "coordinator/ssp/traps.py:135:15:boolop": "a component skipped only when terminal and of P "
                                              "0: a terminal node and a node of P 0 have no "
                                              "greedy edge, so each is a singleton without a "
                                              "self-loop, skipped two lines below",
    "coordinator/ssp/traps.py:75:24:compare0": "one more sweep of the leaving policy once "
                                               "every member has an action: it finds none "
                                               "to give",
    "coordinator/ssp/traps.py:166:55:const": "best -2, not -1, for a dead trap's members: every "
                                             "reader tests best < 0",
    # The coordinator, the pool and the replay world, as of 2026-12-24.
    "coordinator/worker_pool.py:89:17:const": "BUSY_BACKOFF_S 1 -> 2 s: a period no test may pin "
                                              "down without timing the pool",
    "coordinator/worker_pool.py:235:15:compare0": "now > end for >=: differs only when two "
                                                  "monotonic readings are equal",
    "coordinator/merge.py:98:12:break": "continue for break once the path leaves the DAG: "
                                        "current stays None, so every later step takes the "
                                        "same branch",
    "coordinator/solve_state.py:189:11:compare0": "coverage > target - tol for >=: differs "
                                                  "only at that exact float",
    "coordinator/solve_state.py:312:12:return-none": "demand returns None, not 0, when not "
                                                     "refining: its one caller reads it with "
                                                     "`or 0`",
    "coordinator/solve_state.py:324:11:boolop": "and for or in jobs' early return: the loop "
                                                "below tests refining and capacity again; "
                                                "only the ranking work is saved",
    "coordinator/solve_state.py:335:33:compare0": "an exploration step when random() equals "
                                                  "its chance exactly (1 in 2**53 per try)",
    "coordinator/solve_state.py:377:36:const": "job seeds drawn below 3**31, not 2**31: a seed "
                                               "is any int",
    "workers/replay.py:233:34:compare0": "a platform contact at exactly -margin counted: "
                                         "differs only at that float",
    "workers/replay.py:348:29:const": "fixed bodies of mass 1, not 0: the replay world is "
                                      "never stepped, and getClosestPoints ignores mass",
    "coordinator/scheduler.py:53:9:const": "POLL_S 0.05 -> 1.05 s: the longest wait of a turn "
                                           "with nothing to do; every event ends it sooner",
    "coordinator/worker_pool.py:114:86:const": "a coordinator id of 10 hex digits, not 8",
    "coordinator/pool_workers.py:75:27:const": "refused_until 1.0, not 0.0: monotonic time is "
                                               "seconds since boot, past 1 before any pool",
    "coordinator/ssp/lao.py:92:19:unary": "the argmax's first best 1, not -1: the first "
                                           "transition replaces it (any qp >= 0 beats bp -1), "
                                           "and without one the dead-end branch sets -1",
    "coordinator/ssp/lao.py:92:20:const": "the argmax's first best -2: as above",
    "coordinator/ssp/lao.py:92:24:const": "the argmax's first bp -2.0: any qp >= 0 beats it, "
                                           "as it beats -1.0",
    "coordinator/ssp/lao.py:100:11:compare0": "qp >= bp + TIE for >: differs only when the two "
                                              "floats are exactly TIE apart",
    "coordinator/ssp/graph.py:73:25:unary": "a fresh node's best 1, not -1: it is read only "
                                            "after its expansion's backup sets it",
    "coordinator/ssp/traps.py:48:12:return-none": "no leaving policy (None for {}) for a set "
                                                  "without an exit: it is asked only of sets "
                                                  "with one (a dead set's members act no more)",
    "coordinator/ssp/heuristics.py:45:35:compare0": "an equal cost replaces an equal cost",
    "coordinator/plan_eval.py:109:48:const": "the thinned frontier sorted by probability, not "
                                             "cost: on an undominated frontier both rise "
                                             "together",
    "common/conditions.py:70:4:return-none": "is_true answering None: it only shortens a "
                                             "condition that always holds, kept as it is",
    "coordinator/ssp/lao.py:173:15:compare0": "the clock check at >= for >: equal readings only",
    "coordinator/policy_dag.py:168:49:unary": "a leaving node's reach added, not taken off, in "
                                              "the leaf sums: a node that leaves a kind is "
                                              "never a leaf (leaves never change kind)",
    "workers/replay.py:234:63:const": "the platform's link for the arm's in a platform hit: "
                                      "the platform's label has no link",
    "coordinator/ssp/traps.py:117:15:boolop": "the walk for sets goes on below solved nodes "
                                              "too: a solved node lies on no cycle, so no new "
                                              "set is found there",
    "coordinator/pool_workers.py:103:27:compare0": "of two workers idle since the same "
                                                   "monotonic instant, the later listed",
    "workers/replay.py:246:62:const": "the held object's contacts asked within 1 m, not 0: "
                                      "only those deeper than the margin count either way",
    "coordinator/ssp/lao.py:226:19:boolop": "a C change counted where either side is "
                                            "infinite: one more pass, the same values",
    "coordinator/ssp/lao.py:230:23:compare0": "the C residual kept at >= for >: the same "
                                              "maximum",
    "coordinator/ssp/graph.py:108:27:binop": "h-max in steps divided by the unit cost, not "
                                             "times it: the same with cost 1, a weaker "
                                             "admissible estimate with another uniform cost",
    "coordinator/worker_pool.py:366:37:unary": "a never-seen worker's leaving time 1.0, not "
                                               "-1.0: both are before any roll call's "
                                               "monotonic time",
    "coordinator/ssp/heuristics.py:135:19:const": "h-max 1, not 0, at a goal state: a goal "
                                                  "node is terminal at (1, 0) before any "
                                                  "estimate is asked",
    "coordinator/plan_eval.py:176:77:const": "the largest frontier 1, not 0, before anything "
                                             "is evaluated: only benchmarks ask, afterwards",
    "workers/replay.py:299:15:binop": "the box around no boxes: every robot and body of the "
                                      "scenes has a link with geometry, so it is never asked",
    "workers/replay.py:299:8:return-none": "as 299:15",
    "common/effects.py:119:11:const": "a conjunction's condition mask with atom 0 added: the "
                                      "outcome cache is keyed on one atom more",
    "coordinator/plan_eval.py:199:11:compare0": "a random path drawn from a node of P exactly "
                                                "0: it finds no live outcome and is empty too",
    "coordinator/scheduler.py:349:12:break": "fair_share goes on after no problem wants more: "
                                             "nothing changes in the later rounds",
    "coordinator/ssp/traps.py:177:14:const": "Tarjan's counter from 1, not 0: only the order "
                                             "of the indices matters",
    "coordinator/solve_state.py:266:37:const": "publish's default worker count: every caller "
                                               "passes one",
    "coordinator/solve_state.py:368:8:binop": "job numbers counting down: they only need to "
                                              "differ",
    "coordinator/solve_state.py:450:34:compare0": "a replan of P exactly 0 left a frontier "
                                                  "node: such a plan has no action at the node "
                                                  "(the solver stops at dead ends), so the "
                                                  "node is classified a dead end anyway",
    "coordinator/solve_state.py:536:8:return-none": "no nodes to avoid as None, not (): the "
                                                    "pool reads it as a truth value first",
    "common/conditions.py:58:15:const": "a disjunction's atom mask with atom 0 added: the "
                                        "outcome cache is keyed on one atom more, the "
                                        "outcomes are the same",
    "coordinator/worker_pool.py:429:11:boolop": "and for or on a result's key: the subscriber "
                                                "hears this coordinator's result keys only, so "
                                                "the key always parses and names it",
    # The free-space certificate (2026-12-24). No answer of a motion check depends on it (it
    # only spares checks), so "the same" below means the same proofs as well.
    "workers/batch_fk.py:64:39:const": "-2 for a joint that is not planned: every negative "
                                       "column means that",
    "workers/batch_fk.py:66:83:const": "the z test of the fast path fails: the general path "
                                       "gives the same frames",
    "workers/batch_fk.py:66:86:const": "the z test of the fast path fails: the general path "
                                       "gives the same frames",
    "workers/batch_fk.py:70:78:const": "a fixed joint's motion for two equal values, the first "
                                       "taken: the same matrix",
    "workers/batch_fk.py:92:52:const": "reshape(-2, 4): NumPy takes any negative size as the "
                                       "one to infer",
    "workers/free_space.py:95:43:const": "the platform's sphere list when nothing meets it: no "
                                         "robot is only a root and a platform",
    "workers/free_space.py:144:56:compare0": "concatenating a single array gives it back",
    "workers/free_space.py:182:17:compare0": "a ball whose swept box exactly touches an "
                                             "obstacle's: differs on float equality only",
    "workers/free_space.py:245:12:const": "the warm-up counted from 1: the certificate is built "
                                          "one state earlier",
    "workers/robot_spheres.py:31:10:const": "201 samples choose the same table pairs",
    "workers/robot_spheres.py:33:12:const": "the platform keyed -3: no link is",
    "workers/robot_spheres.py:213:15:unary": "rho zero for link 1 instead of the root (whose "
                                             "chain is no planned joint): no table pair has "
                                             "link 1",
    "workers/robot_spheres.py:213:16:const": "(-2, PLATFORM): the root's rho comes from its "
                                             "chain instead, which holds no planned joint: "
                                             "zero as well",
    "workers/robot_spheres.py:232:26:const": "the pairs next in sorted order skipped: for the "
                                             "Panda parents and children, disabled pairs, and "
                                             "the two fingers, pinned 8 cm apart",
    "workers/robot_spheres.py:244:32:const": "seed 1 chooses the same table pairs",
    "workers/self_pair_tables.py:79:30:const": "at least 2 cells a table: every Panda range "
                                               "has more",
    "workers/self_pair_tables.py:136:60:const": "a wider search returns more points, each "
                                                "compared with the slack: the same cells free",
    "workers/self_pair_tables.py:153:67:const": "the scale of a robot without a URDF: no such "
                                                "robot has tables",
    "workers/sphere_cover.py:54:21:const": "clouds of two points: no shape gives one (a box "
                                           "has 8, a mesh more)",
    "workers/sphere_cover.py:54:44:const": "the spread per point instead of per axis: any "
                                           "cloud that is not one point passes both",
    "workers/sphere_cover.py:76:40:compare0": "np.linspace(0, 1, 1) is [0], as np.zeros(1)",
    "workers/sphere_cover.py:76:64:const": "two spheres at the same place for one: the same "
                                           "cover",
    "workers/sphere_cover.py:81:29:const": "the OBJ cache holds 65 files instead of 64",
    "workers/sphere_cover.py:116:59:const": "a sphere's dimensions are its radius three times: "
                                            "dims[1] is dims[0]",
}
"""Mutant id -> why it changes no behaviour (filled in from the survivors of a full run)."""
