"""The data of one problem's solve: how it runs (:class:`SolveOptions`), what it looks like at a
moment (:class:`CoverageSnapshot`), what it counted (:class:`SolveStats`), and its status."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

from common.path_cost import cost_model

Status = Literal["queued", "running", "solved", "partial", "infeasible", "timeout", "cancelled",
                 "failed"]
"""``queued`` (waiting for its turn), ``running`` (root solve or refinement), then one of the
final ones: ``solved`` (coverage equals the goal probability of the policy), ``partial`` (the
target coverage was reached first, or nothing more could be refined), ``infeasible`` (the goal
is unreachable), ``timeout`` (the time limit), ``cancelled`` (by its user), ``failed`` (an error
of the domain or the solver, kept with the problem)."""
FINAL_STATUSES: tuple[Status, ...] = ("solved", "partial", "infeasible", "timeout", "cancelled",
                                      "failed")
COVERAGE_TOL = 1e-9


@dataclass(frozen=True)
class SolveOptions:
    """How a solve runs (the ``stamp solve`` flags and the loop's parameters).

    - ``order``: ``pc`` (largest ``p / c`` first) or ``random`` (the paper's baseline);
    - ``cost``: how ``c`` combines a path's domain sizes, ``sum`` or ``product``
      (:mod:`common.path_cost`);
    - ``abstraction``: ``eager`` or ``lazy`` replanning (``coordinator.solve_state``);
    - ``explore``: the exploration probability per failed try of a node;
    - ``max_depth``: the depth bound of the unrolled policy tree;
    - ``job_time`` / ``motion_time`` / ``samples_per_action``: each job's budget;
    - ``priority``: the problem's weight in the scheduler's fair share of workers.
    """

    seed: int = 0
    time_limit: float = 300.0
    target_coverage: float = 1.0
    order: Literal["pc", "random"] = "pc"
    cost: Literal["sum", "product"] = "sum"
    abstraction: Literal["eager", "lazy"] = "eager"
    explore: float = 0.1
    max_depth: int = 64
    job_time: float = 20.0
    motion_time: float = 1.0
    samples_per_action: int = 8
    priority: float = 1.0

    def __post_init__(self) -> None:
        if self.order not in ("pc", "random"):
            raise ValueError(f"order must be pc or random, not {self.order!r}")
        cost_model(self.cost)  # ValueError naming the known models
        if self.abstraction not in ("eager", "lazy"):
            raise ValueError(f"abstraction must be eager or lazy, not {self.abstraction!r}")
        if not 0.0 <= self.target_coverage <= 1.0:
            raise ValueError("target coverage must be in [0, 1]")
        if not 0.0 <= self.explore <= 1.0:
            raise ValueError("explore must be in [0, 1]")
        if not self.time_limit > 0.0:
            raise ValueError("the time limit must be positive")
        if not self.priority > 0.0:
            raise ValueError("priority must be positive")


@dataclass(frozen=True)
class CoverageSnapshot:
    """The solve at one moment. ``coverage`` never decreases from one snapshot to the next."""

    elapsed: float
    coverage: float
    goal_probability: float
    refined_paths: int
    total_paths: int
    prg_nodes: int
    jobs_in_flight: int
    workers: int
    refined_actions: int
    jobs_done: int
    status: Status
    worker_time_s: float = 0.0

    def to_plain(self) -> dict[str, Any]:
        return {
            "elapsed": round(self.elapsed, 4),
            "coverage": self.coverage,
            "goal_probability": self.goal_probability,
            "refined_paths": self.refined_paths,
            "total_paths": self.total_paths,
            "prg_nodes": self.prg_nodes,
            "jobs_in_flight": self.jobs_in_flight,
            "workers": self.workers,
            "refined_actions": self.refined_actions,
            "jobs_done": self.jobs_done,
            "status": self.status,
            "worker_time_s": round(self.worker_time_s, 4),
        }


@dataclass
class SolveStats:
    """Counters of one solve (reported with the result). ``worker_time_s`` sums the time
    workers report spending on this problem's jobs."""

    jobs_submitted: int = 0
    jobs_done: int = 0
    jobs_lost: int = 0
    jobs_failed: int = 0
    stale_results: int = 0
    replans: int = 0
    explorations: int = 0
    refined_actions: int = 0
    worker_time_s: float = 0.0
    crashes: int = 0
    facts_learned: list[str] = field(default_factory=list)
    failed_nodes: list[dict[str, Any]] = field(default_factory=list)
    """The nodes given up on after crashes: ``{"node": id, "reason": ...}``."""
