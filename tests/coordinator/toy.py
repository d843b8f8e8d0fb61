"""A toy STAMP problem family and an in-process dispatcher with scripted refiners, for testing
the coordinator's loop without geometry.

The refiner is fake (the loop is what is under test): it "concretizes" an action by applying its
named outcome effects to the abstract atoms carried in the concrete state's ``atoms`` flag, so
equal abstract histories give equal concrete states (the DAG merges them), and a script decides
which actions fail and with which facts.
"""

from __future__ import annotations

import random
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from common.concrete_state import ConcreteState, RobotConfig
from common.pick_place import pick_place_scene
from common.problem import Goal, ProblemInstance, problem_key
from common.refinement import (
    ActionConcretization,
    ActionRef,
    Effect,
    GroundOutcome,
    OutcomeState,
    RefinementFailure,
    RefinementJob,
    RefinementResult,
    Segment,
)
from coordinator.events import JobDone, JobLost
from coordinator.scheduler import Problem, Scheduler
from coordinator.solve_state import SolveState
from coordinator.solve_types import CoverageSnapshot, SolveOptions

DOMAIN = """
(define (domain toy)
  (:requirements :typing :negative-preconditions :probabilistic-effects)
  (:types loc traj coin)
  (:constants s h t - loc)
  (:predicates (at ?l - loc) (link ?a - loc ?b - loc ?r - traj) (slow ?r - traj)
               (blocked ?r - traj) (tossed) (flipped ?c - coin) (up ?c - coin))
  (:action move
    :parameters (?a - loc ?b - loc ?r - traj)
    :precondition (and (at ?a) (link ?a ?b ?r) (not (blocked ?r)) (not (slow ?r)))
    :effect (and (not (at ?a)) (at ?b)))
  (:action crawl
    :parameters (?a - loc ?b - loc ?r - traj)
    :precondition (and (at ?a) (link ?a ?b ?r) (not (blocked ?r)) (slow ?r))
    :effect (and (not (at ?a)) (at ?b)))
  (:action toss
    :parameters ()
    :precondition (and (at s) (not (tossed)))
    :effect (and (tossed) (not (at s)) (probabilistic 0.8 (at h) 0.2 (at t))))
  (:action flip
    :parameters (?c - coin)
    :precondition (not (flipped ?c))
    :effect (and (flipped ?c) (probabilistic 0.5 (up ?c)))))
"""

DOMAIN_SIZES = {"move": 1, "crawl": 100, "toss": 2, "flip": 3}


def problem(name: str, objects: str, init: str, goal: str) -> str:
    return (f"(define (problem {name}) (:domain toy) (:objects {objects}) "
            f"(:init {init}) (:goal {goal}))")


def outcomes(action: ActionRef) -> tuple[GroundOutcome, ...]:
    """The refiner's named outcomes, as the PPDDL above has them."""
    if action.schema in ("move", "crawl"):
        a, b, _ = action.args
        return (GroundOutcome("ok", 1.0, Effect(add=(f"(at {b})",), delete=(f"(at {a})",))),)
    if action.schema == "toss":
        return (
            GroundOutcome("heads", 0.8, Effect(add=("(tossed)", "(at h)"), delete=("(at s)",))),
            GroundOutcome("tails", 0.2, Effect(add=("(tossed)", "(at t)"), delete=("(at s)",))),
        )
    (c,) = action.args
    return (
        GroundOutcome("up", 0.5, Effect(add=(f"(flipped {c})", f"(up {c})"))),
        GroundOutcome("down", 0.5, Effect(add=(f"(flipped {c})",))),
    )


SCENE = pick_place_scene().scene
HOME = SCENE.robot.home
"""The robot stands still at home: the toy's concrete states differ in their flags only."""


def state_of(atoms) -> ConcreteState:
    return ConcreteState.make(RobotConfig(HOME), flags={"atoms": " ".join(sorted(atoms))})


def atoms_of(state: ConcreteState) -> list[str]:
    text = str(state.flag("atoms", ""))
    return [] if not text else ["(" + a for a in text[1:].split(" (")]




def instance(name: str, objects: str, init: list[str], goal: str,
             fluents: list[str], *, domain: str = DOMAIN,
             named_outcomes: Callable[[ActionRef], tuple[GroundOutcome, ...]] = outcomes,
             sizes: dict[str, int] = DOMAIN_SIZES) -> ProblemInstance:
    """A toy instance; ``fluents`` are the init atoms that can change (the concrete state).
    Another ``domain`` (named ``toy``) comes with its refiners' ``named_outcomes`` and generator
    domain ``sizes``."""
    text = problem(name, objects, " ".join(init), goal)
    return ProblemInstance(
        domain="toy", name=name, key=problem_key("toy", name, {}, 0), domain_pddl=domain,
        problem_pddl=text, scene=SCENE, start=state_of(fluents), refiners="toy",
        refiner_params={}, outcomes=named_outcomes, domain_sizes=sizes,
        goal=Goal(atoms=()), open_predicates=("blocked",))


FailScript = Callable[[ActionRef, int], tuple[str, ...] | None]
"""``(action, times this action was tried) -> facts`` to fail with (empty: no facts), or
``None`` to succeed."""


def fake_refine(job: RefinementJob, fail: FailScript, tries: dict[str, int],
                max_steps: int | None = None) -> RefinementResult:
    """Refine ``job`` the fake way (see the module docstring): every outcome the step names gets
    the successor its effect gives."""
    atoms = atoms_of(job.start)
    concs = []
    for depth, step in enumerate(job.steps):
        if max_steps is not None and depth >= max_steps:
            return RefinementResult(job.job_id, job.attempt, "timeout", tuple(concs),
                                    RefinementFailure(None, (), "fake budget"))
        tries[step.action.name] = tries.get(step.action.name, 0) + 1
        facts = fail(step.action, tries[step.action.name])
        if facts is not None:
            return RefinementResult(job.job_id, job.attempt, "failed", tuple(concs),
                                    RefinementFailure(depth, facts, "scripted failure"))
        outs = tuple(
            OutcomeState(o.name, o.probability, o.effect, state_of(o.effect.apply(atoms)))
            for o in step.outcomes
        )
        concs.append(ActionConcretization(step.action, (), (Segment((HOME, HOME)),), outs))
        atoms = list(next(o for o in outs if o.name == step.outcome).effect.apply(atoms))
    return RefinementResult(job.job_id, job.attempt, "refined", tuple(concs))


@dataclass
class FakeDispatcher:
    """In-process workers: ``submit`` holds a job, ``events`` answers a random subset of the jobs
    in flight (or loses one, with ``lose_probability``)."""

    fail: FailScript = lambda action, n: None
    workers_count: int = 1
    seed: int = 0
    lose_probability: float = 0.0
    max_steps: int | None = None
    on_submit: Callable[[RefinementJob], None] | None = None
    corrupt: Callable[[RefinementResult], RefinementResult | None] | None = None
    """Applied to each answer until it returns something: the first answer it changes is sent
    in its place (and, for a changed attempt, the job is then lost, as the pool does when the
    real answer never comes)."""
    hold: bool | Callable[[RefinementJob], bool] = False
    """No job is answered while this is true (or true of the job): they stay in flight."""
    inject: list = field(default_factory=list)
    """Events the next ``events`` call returns first (answers nobody asked for)."""
    in_flight: dict[str, tuple[str, RefinementJob]] = field(default_factory=dict)
    submitted: list[RefinementJob] = field(default_factory=list)
    tries: dict[str, int] = field(default_factory=dict)
    max_in_flight: int = 0

    def __post_init__(self) -> None:
        self.rng = random.Random(self.seed)

    def workers(self) -> list[str]:
        return [f"w{i}" for i in range(self.workers_count)]

    def worker_count(self) -> int:
        return self.workers_count

    def idle_workers(self) -> list[str]:
        busy = {w for w, _ in self.in_flight.values()}
        return [w for w in self.workers() if w not in busy]

    def submit(self, job: RefinementJob, *, worker_id: str | None = None,
               avoid=()) -> str | None:
        idle = [w for w in self.idle_workers() if worker_id in (None, w)]
        if not idle:
            return None
        self.in_flight[job.job_id] = (idle[0], job)
        if job.steps:
            self.submitted.append(job)
        self.max_in_flight = max(self.max_in_flight, len(self.in_flight))
        if self.on_submit is not None:
            self.on_submit(job)
        return idle[0]

    def events(self, timeout: float) -> list:
        injected, self.inject = self.inject, []
        held = self.hold if callable(self.hold) else (lambda job: bool(self.hold))
        ids = [job_id for job_id, (_, job) in self.in_flight.items() if not held(job)]
        if not ids:
            if not injected:  # nothing to say: wait a little, as a real pool would
                time.sleep(min(timeout, 0.001))
            return injected
        chosen = self.rng.sample(ids, self.rng.randint(1, len(ids)))
        out = []
        for job_id in chosen:
            worker, job = self.in_flight.pop(job_id)
            if self.rng.random() < self.lose_probability:
                out.append(JobLost(worker, job, "fake loss"))
                continue
            result = fake_refine(job, self.fail, self.tries, self.max_steps)
            changed = None if self.corrupt is None or not job.steps else self.corrupt(result)
            if changed is None:
                out.append(JobDone(worker, result))
                continue
            self.corrupt = None
            out.append(JobDone(worker, changed))
            if changed.attempt != job.attempt:
                out.append(JobLost(worker, job, "no answer within the budget"))
        return injected + out


def submit(problem: ProblemInstance, dispatcher, model=None,
           **options) -> tuple[Scheduler, Problem]:
    """A scheduler on ``dispatcher`` with ``problem`` submitted (time limit 20 s unless given)."""
    scheduler = Scheduler(dispatcher)
    submitted = scheduler.submit(problem, SolveOptions(**{"time_limit": 20.0, **options}),
                                 model=model)
    return scheduler, submitted


def run(problem: ProblemInstance, dispatcher, model=None,
        **options) -> tuple[SolveState, list[CoverageSnapshot]]:
    """Solve ``problem`` to the end on ``dispatcher``: the solve and its snapshots."""
    scheduler, submitted = submit(problem, dispatcher, model, **options)
    snaps = list(scheduler.follow(submitted.id))
    return submitted.state, snaps


def run_all(scheduler: Scheduler, timeout: float = 60.0) -> list[tuple[Problem, CoverageSnapshot]]:
    """Run turns until every problem of ``scheduler`` has ended; the snapshots published (the
    test fails after ``timeout`` seconds)."""
    published = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        published += scheduler.advance()
        if all(p.state.finished for p in scheduler.problems()):
            return published
        scheduler.wait()
    raise AssertionError(f"not ended after {timeout} s: "
                         f"{[(p.id, p.state.status) for p in scheduler.problems()]}")
