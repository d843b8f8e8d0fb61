"""RTL-path concretization: one stateless job in, one result out.

:func:`refine_path` takes a :class:`~common.refinement.RefinementJob` (everything: problem key,
scene, start state, the steps with the outcome followed at each, seed, budget) and the worker's
:class:`~workers.world_cache.WorldCache`, and backtracks over the steps' refiners
(:func:`workers.concretize.concretize`). The answer is either the concretization of every step
(each with the successor of every outcome) or the depth of the first step that could not be
concretized, with the failure facts its refiner reported (see
:class:`~common.refinement.RefinementResult`).

Nothing survives a call but the cached worlds: the same job gives the same answer on any worker,
up to what the time budget lets the search reach (a job may run more than once; the coordinator
merges results by ``(job_id, attempt)``).
"""

from __future__ import annotations

import logging
import time

from common.refinement import (
    ActionConcretization,
    RefinementFailure,
    RefinementJob,
    RefinementResult,
)
from workers.concretize import concretize
from workers.refiner import StepCandidate, bind_step
from workers.world_cache import WorldCache

log = logging.getLogger(__name__)


class JobError(ValueError):
    """A job that cannot be run as stated (unknown schema or outcome): a coordinator bug."""


def refine_path(job: RefinementJob, world_cache: WorldCache) -> RefinementResult:
    """Concretize ``job.steps`` from ``job.start`` within ``job.budget`` (see module docstring).

    Raises :class:`JobError` when a step's schema has no refiner,
    :class:`~workers.world_cache.MissingScene` when the job names a scene the cache does not
    hold without carrying it; refiner programming errors
    (:class:`~workers.refiner.RefinerContractError`) propagate too.
    """
    t0 = time.perf_counter()
    loaded = world_cache.get(job)
    spec = loaded.scene.robot

    def config_of(state):
        return spec.vector_from_config(state.robot)

    refiners = []
    for depth, step in enumerate(job.steps):
        refiner = loaded.refiners.get(step.action.schema)
        if refiner is None:
            raise JobError(
                f"step {depth}: domain {job.domain!r} has no refiner for {step.action.schema!r}"
            )
        refiners.append(bind_step(refiner, step, seed=job.seed, depth=depth,
                                  motion_time=job.budget.motion_time, config_of=config_of))
    remaining = job.budget.max_time - (time.perf_counter() - t0)
    result = concretize(
        job.start,
        refiners,
        max_time=max(remaining, 1e-6),
        samples_per_action=job.budget.samples_per_action,
    )
    concretizations: tuple[ActionConcretization, ...] = tuple(
        c.concretization for c in result.concretizations if isinstance(c, StepCandidate)
    )
    failure = None
    if not result.refined:
        depth = result.failed_depth
        if depth is None:
            reason = "the time budget ran out before any action ran out of candidates"
        else:
            what = job.steps[depth].action.name
            details = "; ".join(result.reasons[:5]) or "no candidate"
            reason = f"{what} could not be concretized ({details})"
        failure = RefinementFailure(depth, result.facts, reason)
    elapsed = time.perf_counter() - t0
    log.info("job %s: %s in %.3f s, samples per depth %s", job.job_id, result.status, elapsed,
             result.samples_per_depth)
    return RefinementResult(
        job_id=job.job_id,
        attempt=job.attempt,
        status=result.status,
        concretizations=concretizations,
        failure=failure,
        samples_per_depth=result.samples_per_depth,
        time_s=elapsed,
        scenes=world_cache.digests(),
    )
