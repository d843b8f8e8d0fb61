"""One problem's anytime solve as a step-driven state (HPlan, the design's section 2), with no
loop of its own: ``coordinator.scheduler`` drives every problem's state on one worker pool.

A :class:`SolveState` holds the problem's abstract model, plan refinement graph (PRG) and refined
DAG. The scheduler :meth:`~SolveState.start`\\ s it (the root solve, grounding included, runs in
the problem's planner thread, ``coordinator.planner``), then on every turn hands it the events of
its jobs (:meth:`~SolveState.step`), asks how many jobs it could use (:meth:`~SolveState.demand`)
and takes up to its share of them (:meth:`~SolveState.jobs`).

- **Jobs**: the frontier node (a node whose action is not refined yet) whose best goal-ending
  RTL path has the largest ``p / c`` (``order="pc"``; ``p`` includes the probability of reaching
  the node, ``c`` is the sum (``cost="sum"``) or the product (``cost="product"``) of the
  generator domain sizes of the path's unrefined actions, see :mod:`common.path_cost`; the ratio
  is divided again by one plus the node's failed tries), or a random node and a random path
  (``order="random"``, the paper's baseline). A job is the path's unrefined suffix from the
  node's concrete state; the node is **leased** to it, so no other job refines from it until
  the answer comes or the job is lost (:func:`coordinator.merge.merge_result` says why jobs
  never overlap).
- **Answers** are merged (``coordinator.merge``); on a failure at step ``d`` the refined prefix
  is kept and, when the refiner reported facts the node did not have, they are added to the
  node's abstract state and the planner replans from there (**refine abstraction**: a new PRG
  node whose edge records the job, the depth and the facts); a failure without new facts counts
  against the node, whose priority falls, and makes it a candidate for **exploration**: with
  probability ``explore`` (times its failures, at most 1/2) the node takes a random applicable
  action whose successors still reach the goal, and the planner plans on from each successor.
- ``abstraction="eager"`` replans as soon as a failure teaches new facts; ``"lazy"`` holds such
  replans until no refinement job can be handed out (refine policy first, abstraction after).
- **The end**: coverage reaches the target (``solved`` when it equals the goal probability of
  the current policy, else ``partial``), no node is left to refine (``solved`` or ``partial``),
  the time limit (``timeout``), the goal is unreachable (``infeasible``), :meth:`cancel`
  (``cancelled``) or an error of the domain or solver (``failed``, :attr:`error`).
"""

from __future__ import annotations

import itertools
import logging
import math
import random
import time
from collections.abc import Iterator, Sequence
from typing import Any

from common.path_cost import cost_model
from common.problem import ProblemInstance
from common.refinement import Budget, PathStep, RefinementJob
from coordinator.abstract_model import AbstractModel
from coordinator.events import JobDone, JobLost
from coordinator.merge import Candidates, Lease, choose, merge_result
from coordinator.plan_eval import PathStepRef, PlanEvaluator
from coordinator.planner import BackgroundPlanner, PlanReady
from coordinator.policy_dag import DagNode, DagTotals, NodeKind, PolicyDag
from coordinator.prg import PlanRefinementGraph, PrgEdge
from coordinator.solve_types import (
    COVERAGE_TOL,
    FINAL_STATUSES,
    CoverageSnapshot,
    SolveOptions,
    SolveStats,
    Status,
)

log = logging.getLogger(__name__)

MAX_CRASHES = 3
"""Refinements from one node that may crash a worker's executor before the node is given up
on (``failed``): a poison job is tried on up to three workers, not forever."""


class SolveState:
    """One problem's solve (see the module docstring). ``job_prefix`` starts every job id, so
    that job ids are unique across the problems (and coordinators) sharing workers; ``model``
    skips grounding (tests inject one); ``notify`` is called when the planner has an answer."""

    def __init__(self, instance: ProblemInstance, options: SolveOptions = SolveOptions(), *,
                 job_prefix: str = "p", model: AbstractModel | None = None,
                 notify=None) -> None:
        self.instance = instance
        self.options = options
        self.job_prefix = job_prefix
        self.status: Status = "queued"
        self.error: str | None = None
        self.rng = random.Random(f"stamp/hplan/{options.seed}")
        self.prg = PlanRefinementGraph()
        self.stats = SolveStats()
        self.timeline: list[tuple[float, float]] = []
        self.model: AbstractModel | None = model
        self.dag: PolicyDag | None = None
        self.leases: dict[str, Lease] = {}
        self._model_given = model
        self._notify = notify
        self.planner: BackgroundPlanner | None = None
        self._started: float | None = None
        self._ended: float | None = None
        self._evaluators: dict[int, PlanEvaluator] = {}
        self._deferred: list[tuple[DagNode, PrgEdge]] = []
        self._job_counter = 0
        self._steps: dict[tuple[int, str], PathStep] = {}
        self._coverage = 0.0
        self._totals: DagTotals | None = None
        self._published: tuple | None = None
        self.focus: frozenset[int] | None = None
        """DAG nodes robots are executing at (``coordinator.service.executions``): while set,
        and until ``focus_expires`` (``time.monotonic()``), only frontier nodes below them get
        jobs; ``None``: the whole policy is refined."""
        self.focus_expires = math.inf

    # -- life cycle -----------------------------------------------------------------------------

    def start(self) -> None:
        """Begin: the root solve (and grounding) in the problem's planner thread."""
        if self.status != "queued":
            return
        self._started = time.perf_counter()
        self.status = "running"
        build = self._model_given or (lambda: AbstractModel(self.instance))
        self.planner = BackgroundPlanner(build, self._notify)
        self.prg.add(0, 0)
        self.planner.root(self._deadline())

    @property
    def refining(self) -> bool:
        """Whether the root plan is in and the solve runs: the scheduler may ask it for jobs."""
        return self.status == "running" and self.dag is not None

    @property
    def finished(self) -> bool:
        return self.status in FINAL_STATUSES

    def cancel(self) -> None:
        """Stop: no more jobs, answers still in flight are no longer merged."""
        self._finish("cancelled")

    def fail(self, error: str) -> None:
        """End with an error of the domain or the solver (kept in :attr:`error`)."""
        self.error = error
        self._finish("failed")

    def _finish(self, status: Status) -> None:
        if self.finished:
            return
        self.status = status
        self.leases.clear()
        for node in self.dag.nodes if self.dag is not None else ():
            node.lease = None
        self._ended = self.elapsed()
        if self.planner is not None:
            self.planner.close()

    def elapsed(self) -> float:
        """Seconds since the solve began (grounding included), frozen once it has ended."""
        if self._ended is not None:
            return self._ended
        if self._started is None:
            return 0.0
        return time.perf_counter() - self._started

    def _deadline(self) -> float:
        """The ``time.perf_counter()`` value at which the time limit ends."""
        assert self._started is not None
        return self._started + self.options.time_limit

    # -- one step -------------------------------------------------------------------------------

    def step(self, events: Sequence[JobDone | JobLost] = ()) -> None:
        """Take the answers of this problem's jobs, the planner's plans, run held replans when
        nothing else can be handed out, and decide whether the solve has ended."""
        if self.finished:
            return
        for event in events:
            self._handle(event)
        if self.planner is not None:
            for ready in self.planner.poll():
                self._graft(ready)
        if self.refining and self._deferred and not any(True for _ in self._candidates()):
            deferred, self._deferred = self._deferred, []
            for node, edge in deferred:
                self._replan(node, edge)
        if self.status == "running":
            self._check_done()

    def _check_done(self) -> None:
        if self.elapsed() >= self.options.time_limit:
            self._finish("timeout")
            return
        if self.dag is None:
            return
        t = self.totals()
        if self._coverage >= self.options.target_coverage - COVERAGE_TOL:
            solved = self._coverage >= t.goal_probability - COVERAGE_TOL
            self._finish("solved" if solved else "partial")
            return
        if self.leases or self.planner.pending > 0 or self._deferred:
            return
        # The whole policy counts: a focus holds other branches back, it does not drop them.
        if any(True for _ in self._candidates(focused=False)):
            return
        # Nothing can be refined any more: what is covered is what this solve can give.
        if t.goal_probability <= 0.0 and self._coverage <= 0.0:
            self._finish("infeasible")
        else:
            target = min(self.options.target_coverage, t.goal_probability)
            self._finish("solved" if self._coverage >= target - COVERAGE_TOL else "partial")

    # -- evaluation -----------------------------------------------------------------------------

    def _evaluator(self, plan_id: int) -> PlanEvaluator:
        ev = self._evaluators.get(plan_id)
        if ev is None:
            assert self.model is not None
            ev = self._evaluators[plan_id] = PlanEvaluator(self.model, self.prg.plan(plan_id),
                                                             cost_model(self.options.cost))
        return ev

    def largest_frontier(self) -> int:
        """The most candidates any node's cost/probability frontier keeps (benchmarks)."""
        return max((ev.largest_frontier() for ev in self._evaluators.values()), default=0)

    def _depth_left(self, depth: int) -> int:
        return self.options.max_depth - depth

    def _classify(self, state: int, depth: int, steps_left: int | None,
                  plan_id: int) -> tuple[NodeKind, int | None]:
        ev = self._evaluator(plan_id)
        kind = ev.leaf_kind(state, steps_left, self._depth_left(depth))
        if kind is not None:
            return kind, None  # type: ignore[return-value]
        return "frontier", ev.plan.action_for(state, steps_left)

    def _frontier_value(self, node: DagNode) -> tuple[float, int]:
        if node.kind == "replanning" and node.estimate is not None:
            return node.estimate
        ev = self._evaluator(node.plan_id).evaluate(node.abstract, node.steps_left,
                                                    self._depth_left(node.depth))
        return ev.goal_probability, ev.paths

    def totals(self) -> DagTotals:
        """The DAG's aggregates now (recomputed after every change)."""
        assert self.dag is not None, "no policy before the root plan"
        if self._totals is None:
            self._totals = self.dag.totals(self._frontier_value)
            # Structurally monotone; the max only absorbs float summation order.
            self._coverage = max(self._coverage, self._totals.coverage)
        return self._totals

    def _changed(self) -> None:
        self._totals = None

    def snapshot(self, workers: int = 0) -> CoverageSnapshot:
        """The solve now; ``workers`` is how many workers the pool has."""
        values = (0.0, 0, 0)
        if self.dag is not None:
            try:
                t = self.totals()
                values = (t.goal_probability, t.refined_paths, t.total_paths)
            except Exception:
                if self.status != "failed":  # a failed solve still says what it covered
                    raise
        return CoverageSnapshot(
            elapsed=self.elapsed(), coverage=self._coverage, goal_probability=values[0],
            refined_paths=values[1], total_paths=values[2], prg_nodes=len(self.prg),
            jobs_in_flight=len(self.leases), workers=workers,
            refined_actions=self.stats.refined_actions, jobs_done=self.stats.jobs_done,
            status=self.status, worker_time_s=self.stats.worker_time_s)

    def publish(self, workers: int = 0) -> CoverageSnapshot | None:
        """A snapshot if coverage, path counts, jobs in flight, workers, PRG nodes or the status
        changed since the last one published (then also a point of :attr:`timeline`), else
        ``None``."""
        snap = self.snapshot(workers)
        key = (snap.coverage, snap.goal_probability, snap.refined_paths, snap.total_paths,
               snap.jobs_in_flight, snap.workers, snap.prg_nodes, snap.status)
        if key == self._published:
            return None
        self._published = key
        if self.status != "queued":
            self.timeline.append((round(snap.elapsed, 4), snap.coverage))
        return snap

    # -- jobs -----------------------------------------------------------------------------------

    def _candidates(self, focused: bool = True) -> Iterator[DagNode]:
        """Unleased frontier nodes that can still reach the goal (in no particular order); with
        ``focused`` and a :attr:`focus`, only those below a focus node."""
        assert self.dag is not None
        focus = focused and self.focus is not None and time.monotonic() < self.focus_expires
        below = self._below_focus() if focus else None
        for node in self.dag.frontier():
            if below is not None and node.id not in below:
                continue
            if node.lease is None and self.dag.value(node, self._frontier_value)[0] > 0.0:
                yield node

    def _below_focus(self) -> set[int]:
        """The DAG nodes reachable from a focus node through refined edges (those included)."""
        assert self.dag is not None and self.focus is not None
        nodes = self.dag.nodes
        seen = {i for i in self.focus if 0 <= i < len(nodes)}
        stack = list(seen)
        while stack:
            edge = nodes[stack.pop()].edge
            for _, child in edge.children if edge is not None else ():
                if child.id not in seen:
                    seen.add(child.id)
                    stack.append(child.id)
        return seen

    def demand(self, limit: int | None = None) -> int:
        """How many jobs this solve could use now (one per unleased frontier node that can
        still reach the goal, below the focus if there is one), counted up to ``limit``."""
        if not self.refining:
            return 0
        return sum(1 for _ in itertools.islice(self._candidates(), limit))

    def _priority(self, node: DagNode, reach: Sequence[float]) -> float:
        ev = self._evaluator(node.plan_id).evaluate(node.abstract, node.steps_left,
                                                    self._depth_left(node.depth))
        return reach[node.id] * ev.best_ratio / (1 + node.failures)

    def jobs(self, capacity: int) -> list[RefinementJob]:
        """Up to ``capacity`` new jobs, each leased to its node (see the module docstring); the
        caller sends them, or gives back the ones it could not send (:meth:`release`)."""
        out: list[RefinementJob] = []
        if not self.refining or capacity <= 0:
            return out
        # Priorities do not change while jobs are handed out: ranked once per call.
        reach = self.totals().reach if self.options.order == "pc" else ()
        candidates = Candidates(self._candidates(), self.options.order,
                                lambda n: self._priority(n, reach))
        while self.refining and len(out) < capacity:
            node = choose(candidates, self.rng)
            if node is None:
                break
            explore = min(0.5, self.options.explore * node.failures)
            if node.failures and self.rng.random() < explore and self._explore(node):
                continue
            ev = self._evaluator(node.plan_id)
            depth_left = self._depth_left(node.depth)
            if self.options.order == "random":
                path = ev.random_path(node.abstract, node.steps_left, depth_left, self.rng)
            else:
                path = ev.best_path(node.abstract, node.steps_left, depth_left)
            if not path:
                break
            job = self._job(node, path)
            node.lease = job.job_id
            self.leases[job.job_id] = Lease(job, node, path)
            self.stats.jobs_submitted += 1
            out.append(job)
        return out

    def release(self, job: RefinementJob) -> None:
        """Give back a job from :meth:`jobs` that was never sent (no try is counted)."""
        lease = self.leases.pop(job.job_id, None)
        if lease is not None:
            lease.node.lease = None
            self.stats.jobs_submitted -= 1

    def warm_up_job(self, worker_id: str) -> RefinementJob:
        """A job of no steps that makes a worker build this problem's world now (answers to it
        are not merged)."""
        return RefinementJob(
            job_id=f"{self.job_prefix}/warm-up/{worker_id}", problem_key=self.instance.key,
            domain=self.instance.refiners, scene=self.instance.scene, start=self.instance.start,
            steps=(), params=dict(self.instance.refiner_params))

    def _job(self, node: DagNode, path: Sequence[PathStepRef]) -> RefinementJob:
        self._job_counter += 1
        o = self.options
        return RefinementJob(
            job_id=f"{self.job_prefix}/j{self._job_counter}",
            problem_key=self.instance.key,
            domain=self.instance.refiners,
            scene=self.instance.scene,
            start=node.concrete,
            steps=tuple(self._step(s) for s in path),
            seed=self.rng.randrange(2**31),
            budget=Budget(o.samples_per_action, o.job_time, o.motion_time),
            params=dict(self.instance.refiner_params),
            attempt=node.attempts,
        )

    def _step(self, ref: PathStepRef) -> PathStep:
        """The job step of ``ref`` (steps are immutable and depend on the action and the
        outcome followed only, so each is built once)."""
        assert self.model is not None
        key = (ref.action, ref.outcome)
        step = self._steps.get(key)
        if step is None:
            step = self._steps[key] = PathStep(self.model.action_ref(ref.action), ref.outcome,
                                               self.model.named_outcomes(ref.action))
        return step

    # -- planning -------------------------------------------------------------------------------

    def _explore(self, node: DagNode) -> bool:
        """Send ``node`` a random applicable action whose successors can still reach the goal;
        ``False`` when it has no other action."""
        assert self.model is not None and self.planner is not None
        task = self.model.task
        options = [a for a in task.applicable(node.abstract) if a != node.action]
        self.rng.shuffle(options)
        for action in options:
            try:
                self.model.outcomes(node.abstract, action)
            except ValueError:
                continue  # an action the refiners cannot name: not explorable
            edge = PrgEdge(node.plan_id, None, None, (),
                           f"explore {task.actions[action].name} instead of "
                           f"{task.actions[node.action].name if node.action is not None else '-'}"
                           f" after {node.failures} failed refinements")
            prg = self.prg.add(node.id, node.abstract, edge)
            self.dag.set_kind(node, "replanning")
            self.planner.explore(prg.id, node.id, node.abstract, node.steps_left, action,
                                 self._deadline())
            self.stats.explorations += 1
            self._changed()
            return True
        return False

    def _replan(self, node: DagNode, edge: PrgEdge) -> None:
        assert self.planner is not None
        prg = self.prg.add(node.id, node.abstract, edge)
        self.dag.set_kind(node, "replanning")
        self.planner.replan(prg.id, node.id, node.abstract, node.steps_left, self._deadline())
        self.stats.replans += 1
        self._changed()

    def _graft(self, ready: PlanReady) -> None:
        self._changed()
        if ready.request.root:
            self._graft_root(ready)
            return
        assert self.dag is not None
        node = self.dag.nodes[ready.request.dag_node]
        prg = self.prg.nodes[ready.request.prg_id]
        if ready.plan is None:
            log.warning("replanning at node %d failed: %s", node.id, ready.error)
            node.failures, node.estimate = node.failures + 1, None
            self.dag.set_kind(node, "frontier")
            return
        prg.plan = ready.plan
        node.estimate = None
        if ready.request.action is not None and ready.plan.goal_probability <= 0.0:
            # An exploration step that leads nowhere: keep the node's plan.
            self.dag.set_kind(node, "frontier")
            return
        node.plan_id = prg.id
        kind, action = self._classify(node.abstract, node.depth, node.steps_left, prg.id)
        if kind == "frontier" and ready.plan.goal_probability <= 0.0:
            kind, action = "dead_end", None
        node.action = action
        self.dag.set_kind(node, kind)

    def _graft_root(self, ready: PlanReady) -> None:
        if ready.plan is None:
            if ready.timeout:
                self._finish("timeout")
            else:
                self.fail(f"the root solve failed: {ready.error}")
            return
        assert self.planner is not None and self.planner.model is not None
        self.model = self.planner.model
        plan = ready.plan
        first = self.prg.nodes[0]
        first.state, first.plan = self.model.init, plan
        kind, action = self._classify(self.model.init, 0, plan.steps_left, first.id)
        self.dag = PolicyDag(self.model.init, self.instance.start, plan.steps_left, first.id, kind,
                             action)
        if plan.goal_probability <= 0.0:
            self._finish("infeasible")

    # -- merging --------------------------------------------------------------------------------

    def _handle(self, event: JobDone | JobLost) -> None:
        if isinstance(event, JobDone):
            self.stats.worker_time_s += max(event.result.time_s, 0.0)
            self._merge(event)
        elif isinstance(event, JobLost):
            lease = self.leases.pop(event.job.job_id, None)
            if lease is not None:
                lease.node.lease = None
                lease.node.attempts += 1
                self.stats.jobs_lost += 1
                log.info("job %s lost (%s): back to the queue", event.job.job_id, event.reason)
        self._changed()

    def _merge(self, event: JobDone) -> None:
        result = event.result
        lease = self.leases.get(result.job_id)
        if event.stale or lease is None or lease.job.attempt != result.attempt:
            # Not an answer to a job in flight (late, duplicated, of another attempt, or from a
            # worker that does not hold the job, as the pool says): the lease, if any, stays
            # until its own answer or its loss.
            self.stats.stale_results += 1
            return
        del self.leases[result.job_id]
        self.stats.jobs_done += 1
        lease.node.lease = None
        if result.status == "crashed":
            self._crashed(lease.node, event.worker_id, result)
            return
        assert self.dag is not None and self.model is not None
        merged = merge_result(self.dag, self.model, lease, result, self._classify)
        self.stats.refined_actions += merged.refined_actions
        if merged.unusable is not None:
            log.warning("job %s: unusable answer (%s); counted as a failed try", result.job_id,
                        merged.unusable)
        if merged.failed:
            self.stats.jobs_failed += 1
        if merged.failed_try is not None:
            merged.failed_try.failures += 1
        if merged.facts_at is not None:
            self._learn(result, *merged.facts_at)

    def _crashed(self, node: DagNode, worker_id: str, result: Any) -> None:
        """A refinement from ``node`` crashed a worker's executor: count it against the node,
        and give the node up after :data:`MAX_CRASHES` (the rest of the solve goes on)."""
        self.stats.jobs_failed += 1
        self.stats.crashes += 1
        node.failures += 1
        node.crashed_on.append(worker_id)
        reason = result.failure.reason if result.failure is not None else "crashed"
        log.warning("job %s crashed worker %s's executor (%d of %d for node %d): %s",
                    result.job_id, worker_id, len(node.crashed_on), MAX_CRASHES, node.id, reason)
        if len(node.crashed_on) >= MAX_CRASHES:
            self.dag.set_kind(node, "failed")
            node.reason = (f"its refinement crashed workers {MAX_CRASHES} times "
                           f"({', '.join(node.crashed_on)}); the last: {reason}")
            self.stats.failed_nodes.append({"node": node.id, "reason": node.reason})

    def avoid(self, job: RefinementJob) -> tuple[str, ...]:
        """Workers a job should go to only if no other is idle: those a refinement from its
        node crashed on."""
        lease = self.leases.get(job.job_id)
        return () if lease is None else tuple(lease.node.crashed_on)

    def _learn(self, result: Any, node: DagNode, facts: tuple[str, ...]) -> None:
        """Add failure facts to ``node`` and replan there (now, or when nothing else can be
        refined under ``lazy``); a node that learns nothing new counts a failed try."""
        assert self.model is not None
        try:
            state = self.model.with_facts(node.abstract, facts)
        except ValueError as exc:
            log.warning("job %s reported facts the abstraction cannot hold: %s", result.job_id,
                        exc)
            state = node.abstract
        if state == node.abstract:
            node.failures += 1
            return
        self.stats.facts_learned.extend(f for f in facts if f not in self.stats.facts_learned)
        node.estimate = self._frontier_value(node)
        node.abstract = state
        failure = result.failure
        edge = PrgEdge(node.plan_id, result.job_id, failure.depth, facts, failure.reason)
        if self.options.abstraction == "lazy":
            self.dag.set_kind(node, "replanning")
            self._deferred.append((node, edge))
        else:
            self._replan(node, edge)

    # -- output ---------------------------------------------------------------------------------

    def summary(self, workers: int = 0) -> dict[str, Any]:
        """What ``stamp solve --json`` prints (the design's section 4 and more)."""
        snap = self.snapshot(workers)
        s = self.stats
        return {
            "status": self.status,
            "domain": self.instance.domain,
            "problem": self.instance.name,
            "key": self.instance.key,
            "params": dict(self.instance.params),
            "seed": self.options.seed,
            "order": self.options.order,
            "cost": self.options.cost,
            "coverage": snap.coverage,
            "goal_probability": snap.goal_probability,
            "refined_paths": snap.refined_paths,
            "total_paths": snap.total_paths,
            "prg_nodes": snap.prg_nodes,
            "dag_nodes": 0 if self.dag is None else len(self.dag.nodes),
            "dag_merges": 0 if self.dag is None else self.dag.merges,
            "refined_actions": s.refined_actions,
            "jobs": {"submitted": s.jobs_submitted, "done": s.jobs_done, "failed": s.jobs_failed,
                     "lost": s.jobs_lost, "stale": s.stale_results},
            "replans": s.replans,
            "explorations": s.explorations,
            "facts_learned": list(s.facts_learned),
            "crashes": s.crashes,
            "failed_nodes": list(s.failed_nodes),
            "workers": snap.workers,
            "worker_time_s": round(s.worker_time_s, 4),
            "time_s": round(snap.elapsed, 4),
            "error": self.error,
            "timeline": [list(p) for p in self.timeline],
        }


