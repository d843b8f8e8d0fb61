"""HPlan: the anytime loop that refines a problem's policy on workers (the design's section 2).

:class:`HPlan` holds one problem's abstract model, plan refinement graph (PRG) and refined DAG,
and drives a :class:`Dispatcher` (``coordinator.worker_pool.WorkerPool`` over zenoh, or any object
with the same four methods). :meth:`HPlan.run` is an iterator of :class:`CoverageSnapshot`; every
consumer (the CLI's progress line, the benchmark, the HTTP event stream) reads the same one.

One turn of the loop:

1. collect the plans the background solver finished (``coordinator.planner``) and graft them;
2. hand a job to every idle worker: the frontier node (a node whose action is not refined yet)
   whose best goal-ending RTL path has the largest ``p / c`` (``order="pc"``; ``p`` includes the
   probability of reaching the node, ``c`` is the sum (``cost="sum"``) or the product
   (``cost="product"``) of the generator domain sizes of the path's unrefined actions, see
   :mod:`common.path_cost`; the ratio is divided again by one plus the node's failed tries), or
   a random node
   and a random path (``order="random"``, the paper's baseline). The job is the path's unrefined
   suffix from the node's concrete state; the node is **leased** to it, so no other job refines
   from it until the answer comes or the job is lost, and jobs never overlap: each starts at a
   different frontier node and merges only into nodes its own merge creates (a step that
   arrives at a node that existed before links to it and stops there: that node is refined by
   its own jobs);
3. merge the answers: every concretized step becomes a refined edge whose children (one per
   named outcome, with the refiner's concrete states) are merged with equal existing nodes; on a
   failure at step ``d`` the refined prefix is kept and, when the refiner reported facts the node
   did not have, they are added to the node's abstract state and the solver replans from there
   (**refine abstraction**: a new PRG node, whose edge records the job, the depth and the facts;
   the old plan's unrefined subtree below the node is dropped, since it was never stored); a
   failure without new facts counts against the node, whose priority falls, and makes it a
   candidate for **exploration**: with probability ``explore`` (times its failures, at most 1/2)
   the node takes a random applicable action whose successors still reach the goal, and the
   solver plans on from each successor;
4. publish a snapshot when anything changed.

``abstraction="eager"`` replans as soon as a failure teaches new facts; ``"lazy"`` holds such
replans until no refinement job can be handed out (refine policy first, abstraction after).
The loop ends when coverage reaches the target (``status`` ``solved`` when it equals the goal
probability of the current policy, else ``partial``), when no node is left to refine (``solved``
or ``partial``), at the time limit (``timeout``), or at once when the goal is unreachable from the
start (``infeasible``).
"""

from __future__ import annotations

import logging
import random
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

from common.path_cost import cost_model
from common.problem import ProblemInstance
from common.refinement import Budget, PathStep, RefinementJob, RefinementResult
from coordinator.abstract_model import AbstractModel
from coordinator.events import JobDone, JobLost
from coordinator.plan_eval import PathStepRef, PlanEvaluator
from coordinator.planner import BackgroundPlanner, PlanReady
from coordinator.policy_dag import DagNode, DagTotals, NodeKind, PolicyDag
from coordinator.prg import PlanRefinementGraph, PrgEdge

log = logging.getLogger(__name__)

Status = Literal["running", "solved", "partial", "infeasible", "timeout"]
COVERAGE_TOL = 1e-9


class Dispatcher(Protocol):
    """What the loop needs from the worker side (``coordinator.worker_pool.WorkerPool``)."""

    def submit(self, job: RefinementJob, *, worker_id: str | None = None) -> str | None: ...

    def events(self, timeout: float) -> list[Any]: ...

    def idle_workers(self) -> list[str]: ...

    def workers(self) -> list[Any]: ...


@dataclass(frozen=True)
class SolveOptions:
    """How a solve runs (the ``stamp solve`` flags and the loop's parameters).

    - ``order``: ``pc`` (largest ``p / c`` first) or ``random`` (the paper's baseline);
    - ``cost``: how ``c`` combines a path's domain sizes, ``sum`` or ``product``
      (:mod:`common.path_cost`);
    - ``abstraction``: ``eager`` or ``lazy`` replanning (see the module docstring);
    - ``explore``: the exploration probability per failed try of a node;
    - ``max_depth``: the depth bound of the unrolled policy tree;
    - ``job_time`` / ``motion_time`` / ``samples_per_action``: each job's budget;
    - ``poll_interval``: seconds the loop waits for worker events in one turn.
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
    poll_interval: float = 0.05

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
        }


@dataclass
class _Lease:
    """A job in flight: the node it refines from and the path it follows."""

    job: RefinementJob
    node: DagNode
    path: list[PathStepRef]


@dataclass
class SolveStats:
    """Counters of one solve (reported with the result)."""

    jobs_submitted: int = 0
    jobs_done: int = 0
    jobs_lost: int = 0
    jobs_failed: int = 0
    stale_results: int = 0
    replans: int = 0
    explorations: int = 0
    refined_actions: int = 0
    facts_learned: list[str] = field(default_factory=list)


class HPlan:
    """One problem's anytime solve (see the module docstring)."""

    def __init__(self, instance: ProblemInstance, dispatcher: Dispatcher,
                 options: SolveOptions = SolveOptions(), model: AbstractModel | None = None) -> None:
        self._started = time.perf_counter()
        self._ended: float | None = None
        self.instance = instance
        self.dispatcher = dispatcher
        self.options = options
        self.model = model or AbstractModel(instance)
        self.rng = random.Random(f"stamp/hplan/{options.seed}")
        self.prg = PlanRefinementGraph()
        self.stats = SolveStats()
        self.timeline: list[tuple[float, float]] = []
        self.status: Status = "running"
        self._evaluators: dict[int, PlanEvaluator] = {}
        self._leases: dict[str, _Lease] = {}
        self._deferred: list[tuple[DagNode, PrgEdge]] = []
        self._job_counter = 0
        self._warmed: set[str] = set()
        self._warm_ups: set[str] = set()
        self._coverage = 0.0
        self._totals: DagTotals | None = None

        first = self.prg.add(0, self.model.init)
        plan = self.model.solve_growing(self.model.init)
        first.plan = plan
        kind, action = self._classify(self.model.init, 0, plan.steps_left, first.id)
        self.dag = PolicyDag(self.model.init, instance.start, plan.steps_left, first.id, kind,
                             action)
        self.planner = BackgroundPlanner(self.model)
        if plan.goal_probability <= 0.0:
            self.status = "infeasible"

    # -- evaluation -----------------------------------------------------------------------------

    def _evaluator(self, plan_id: int) -> PlanEvaluator:
        ev = self._evaluators.get(plan_id)
        if ev is None:
            ev = self._evaluators[plan_id] = PlanEvaluator(self.model, self.prg.plan(plan_id),
                                                             cost_model(self.options.cost))
        return ev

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
        if self._totals is None:
            self._totals = self.dag.totals(self._frontier_value)
            # Structurally monotone; the max only absorbs float summation order.
            self._coverage = max(self._coverage, self._totals.coverage)
        return self._totals

    def _changed(self) -> None:
        self._totals = None

    # -- the loop -------------------------------------------------------------------------------

    def elapsed(self) -> float:
        """Seconds since the solve began (grounding included), frozen once it has ended."""
        if self._ended is not None:
            return self._ended
        return time.perf_counter() - self._started

    def snapshot(self) -> CoverageSnapshot:
        t = self.totals()
        return CoverageSnapshot(
            elapsed=self.elapsed(),
            coverage=self._coverage,
            goal_probability=t.goal_probability,
            refined_paths=t.refined_paths,
            total_paths=t.total_paths,
            prg_nodes=len(self.prg),
            jobs_in_flight=len(self._leases),
            workers=len(self.dispatcher.workers()),
            refined_actions=self.stats.refined_actions,
            jobs_done=self.stats.jobs_done,
            status=self.status,
        )

    def run(self) -> Iterator[CoverageSnapshot]:
        """Refine until done (see the module docstring), yielding a snapshot whenever coverage,
        path counts, jobs in flight or workers change, and a last one with the final status."""
        last = None
        try:
            while True:
                if self.status == "running":
                    self._step_plans()
                    self._check_done()
                if self.status == "running":
                    self._dispatch()
                elif self._ended is None:
                    self._ended = self.elapsed()
                snap = self.snapshot()
                key = (snap.coverage, snap.goal_probability, snap.refined_paths, snap.total_paths,
                       snap.jobs_in_flight, snap.workers, snap.prg_nodes, snap.status)
                if key != last:
                    last = key
                    self.timeline.append((round(snap.elapsed, 4), snap.coverage))
                    yield snap
                if self.status != "running":
                    return
                for event in self.dispatcher.events(self.options.poll_interval):
                    self._handle(event)
        finally:
            self.planner.close()

    def _check_done(self) -> None:
        t = self.totals()
        target = min(self.options.target_coverage, t.goal_probability)
        open_work = bool(self._leases) or self.planner.pending > 0 or bool(self._deferred)
        schedulable = any(True for _ in self._candidates())
        if self.elapsed() >= self.options.time_limit:
            self.status = "timeout"
        elif self._coverage >= t.goal_probability - COVERAGE_TOL and not open_work and (
            not schedulable
        ):
            self.status = "solved" if t.goal_probability > 0.0 else "infeasible"
        elif self._coverage >= self.options.target_coverage - COVERAGE_TOL:
            solved = self._coverage >= t.goal_probability - COVERAGE_TOL
            self.status = "solved" if solved else "partial"
        elif not open_work and not schedulable:
            # Nothing can be refined any more: what is covered is what this solve can give.
            if t.goal_probability <= 0.0 and self._coverage <= 0.0:
                self.status = "infeasible"
            else:
                self.status = "solved" if self._coverage >= target - COVERAGE_TOL else "partial"

    # -- dispatching ----------------------------------------------------------------------------

    def _candidates(self) -> Iterator[DagNode]:
        for node in self.dag.frontier():
            if node.lease is None and self._frontier_value(node)[0] > 0.0:
                yield node

    def _priority(self, node: DagNode, reach: dict[int, float]) -> float:
        ev = self._evaluator(node.plan_id).evaluate(node.abstract, node.steps_left,
                                                    self._depth_left(node.depth))
        return reach[node.id] * ev.best_ratio / (1 + node.failures)

    def _choose(self) -> DagNode | None:
        candidates = list(self._candidates())
        if not candidates:
            return None
        if self.options.order == "random":
            return self.rng.choice(candidates)
        reach = self.totals().reach
        return max(candidates, key=lambda n: (self._priority(n, reach), -n.id))

    def _dispatch(self) -> None:
        while self.dispatcher.idle_workers():
            node = self._choose()
            if node is None:
                break
            if node.failures and self.rng.random() < min(0.5, self.options.explore * node.failures):
                if self._explore(node):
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
            worker = self.dispatcher.submit(job)
            if worker is None:
                break
            node.lease = job.job_id
            self._leases[job.job_id] = _Lease(job, node, path)
            self._warmed.add(worker)
            self.stats.jobs_submitted += 1
        self._warm_up_idle_workers()
        if self._deferred and not any(True for _ in self._candidates()):
            deferred, self._deferred = self._deferred, []
            for node, edge in deferred:
                self._replan(node, edge)

    def _warm_up_idle_workers(self) -> None:
        """Have each idle worker that has had no job of this problem build its world now, with
        a job of no steps, so that its first real job does not start by building it (a world is
        a large part of a short job, and early on most workers wait for the first path)."""
        for worker in self.dispatcher.idle_workers():
            if worker in self._warmed:
                continue
            job = RefinementJob(
                job_id=f"{self.instance.key}/warm-up/{worker}", problem_key=self.instance.key,
                domain=self.instance.refiners, scene=self.instance.scene,
                start=self.instance.start, steps=(), params=dict(self.instance.refiner_params))
            if self.dispatcher.submit(job, worker_id=worker) is not None:
                self._warmed.add(worker)
                self._warm_ups.add(job.job_id)

    def _job(self, node: DagNode, path: Sequence[PathStepRef]) -> RefinementJob:
        self._job_counter += 1
        o = self.options
        return RefinementJob(
            job_id=f"{self.instance.key}/j{self._job_counter}",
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
        action = self.model.action_ref(ref.action)
        return PathStep(action, ref.outcome, self.instance.outcomes(action))

    # -- exploration and replanning -------------------------------------------------------------

    def _explore(self, node: DagNode) -> bool:
        """Send ``node`` a random applicable action whose successors can still reach the goal;
        ``False`` when it has no other action."""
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
            node.kind = "replanning"
            self.planner.explore(prg.id, node.id, node.abstract, node.steps_left, action,
                                 self._deadline())
            self.stats.explorations += 1
            self._changed()
            return True
        return False

    def _replan(self, node: DagNode, edge: PrgEdge) -> None:
        prg = self.prg.add(node.id, node.abstract, edge)
        node.kind = "replanning"
        self.planner.replan(prg.id, node.id, node.abstract, node.steps_left, self._deadline())
        self.stats.replans += 1
        self._changed()

    def _deadline(self) -> float:
        """The ``time.perf_counter()`` value at which the time limit ends."""
        return self._started + self.options.time_limit

    def _step_plans(self) -> None:
        for ready in self.planner.poll():
            self._graft(ready)

    def _graft(self, ready: PlanReady) -> None:
        node = self.dag.nodes[ready.request.dag_node]
        prg = self.prg.nodes[ready.request.prg_id]
        self._changed()
        if ready.plan is None:
            log.warning("replanning at node %d failed: %s", node.id, ready.error)
            node.kind, node.failures, node.estimate = "frontier", node.failures + 1, None
            return
        prg.plan = ready.plan
        node.estimate = None
        if ready.request.action is not None and ready.plan.goal_probability <= 0.0:
            # An exploration step that leads nowhere: keep the node's plan.
            node.kind = "frontier"
            return
        node.plan_id = prg.id
        kind, action = self._classify(node.abstract, node.depth, node.steps_left, prg.id)
        node.kind, node.action = kind, action
        if kind == "frontier" and ready.plan.goal_probability <= 0.0:
            node.kind, node.action = "dead_end", None

    # -- merging --------------------------------------------------------------------------------

    def _handle(self, event: Any) -> None:
        if isinstance(event, JobDone):
            if event.result.job_id in self._warm_ups:
                self._warm_ups.discard(event.result.job_id)
                return
            self._merge(event.result)
        elif isinstance(event, JobLost):
            lease = self._leases.pop(event.job.job_id, None)
            if lease is not None:
                lease.node.lease = None
                lease.node.attempts += 1
                self.stats.jobs_lost += 1
                log.info("job %s lost (%s): back to the queue", event.job.job_id,
                         getattr(event, "reason", ""))
        self._changed()

    def _merge(self, result: RefinementResult) -> None:
        lease = self._leases.get(result.job_id)
        if lease is None or lease.job.attempt != result.attempt:
            # Not an answer to a job in flight (late, duplicated, or of another attempt): the
            # lease, if any, stays until its own answer or its loss.
            self.stats.stale_results += 1
            return
        del self._leases[result.job_id]
        self.stats.jobs_done += 1
        node = lease.node
        node.lease = None
        problem = self._malformed(result, lease)
        if problem is not None:
            log.warning("job %s: unusable answer (%s); counted as a failed try", result.job_id,
                        problem)
            self.stats.jobs_failed += 1
            node.failures += 1
            return
        # Merge the concretized prefix. A job owns its start node and the nodes its own merge
        # creates; when a step arrives at a node that existed before (an equal node reached
        # another way), that node keeps its own life (it may be leased to another job), so the
        # merge stops there, and so do this job's failure facts.
        current: DagNode | None = node
        merged = 0
        for conc, step in zip(result.concretizations, lease.path):
            if current is None or current.kind != "frontier" or current.action != step.action:
                current = None
                break
            outcomes = self.model.outcomes(current.abstract, current.action)
            before = len(self.dag.nodes)
            children = self.dag.refine(current, conc, outcomes, result.job_id, self._classify)
            merged += 1
            follow = next(c for o, c in zip(outcomes, children) if o.name == step.outcome)
            current = follow if follow.id >= before else None
        self.stats.refined_actions += merged
        if result.refined:
            return
        self.stats.jobs_failed += 1
        failure = result.failure
        depth = None if failure is None else failure.depth
        if depth is None or depth != merged or current is None or current.kind != "frontier":
            node.failures += 1 if merged == 0 else 0
            return
        facts = tuple(failure.facts) if failure is not None else ()
        try:
            state = self.model.with_facts(current.abstract, facts)
        except ValueError as exc:
            log.warning("job %s reported facts the abstraction cannot hold: %s", result.job_id, exc)
            state = current.abstract
        if state == current.abstract:
            current.failures += 1
            return
        new = tuple(f for f in facts if f not in self.stats.facts_learned)
        self.stats.facts_learned.extend(new)
        current.estimate = self._frontier_value(current)
        current.abstract = state
        edge = PrgEdge(current.plan_id, result.job_id, depth, facts,
                       failure.reason if failure is not None else "")
        if self.options.abstraction == "lazy":
            current.kind = "replanning"
            self._deferred.append((current, edge))
        else:
            self._replan(current, edge)

    def _malformed(self, result: RefinementResult, lease: _Lease) -> str | None:
        """Why a worker's answer cannot be merged as it stands (``None``: it can): each
        concretization must be of its step's action and name exactly the outcomes the
        abstract model expects, a ``refined`` answer must concretize every step, and a failure
        depth must match the prefix it comes with."""
        concs = result.concretizations
        if len(concs) > len(lease.path):
            return f"{len(concs)} concretizations for {len(lease.path)} steps"
        if result.refined and len(concs) != len(lease.path):
            return f"refined, but {len(concs)} concretizations for {len(lease.path)} steps"
        failure = result.failure
        if not result.refined and failure is not None and failure.depth is not None and (
            failure.depth != len(concs)
        ):
            return f"failure at depth {failure.depth} after {len(concs)} concretizations"
        state = lease.node.abstract
        for i, (conc, step) in enumerate(zip(concs, lease.path)):
            expected = self.model.action_ref(step.action)
            if conc.action != expected:
                return f"step {i}: a concretization of {conc.action.name}, not {expected.name}"
            outcomes = self.model.outcomes(state, step.action)
            names = sorted(o.name for o in outcomes)
            if sorted(o.name for o in conc.outcomes) != names:
                return (f"step {i}: outcomes {sorted(o.name for o in conc.outcomes)}, the model "
                        f"has {names}")
            state = next(o.successor for o in outcomes if o.name == step.outcome)
        return None

    # -- output ---------------------------------------------------------------------------------

    def summary(self) -> dict[str, Any]:
        """What ``stamp solve --json`` prints (the design's section 4 and more)."""
        snap = self.snapshot()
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
            "dag_nodes": len(self.dag.nodes),
            "dag_merges": self.dag.merges,
            "refined_actions": s.refined_actions,
            "jobs": {"submitted": s.jobs_submitted, "done": s.jobs_done, "failed": s.jobs_failed,
                     "lost": s.jobs_lost, "stale": s.stale_results},
            "replans": s.replans,
            "explorations": s.explorations,
            "facts_learned": list(s.facts_learned),
            "workers": snap.workers,
            "time_s": round(snap.elapsed, 4),
            "timeline": [list(p) for p in self.timeline],
        }
