"""``/v1/problems/{id}/executions`` and ``/v1/executions``: a robot executing a problem's
policy while it is refined (``coordinator.service.executions``).

A step is ``act`` (the refined action at the robot's node: its trajectory, its outcomes, the
node's state, in the policy file's forms), ``done`` (a leaf: ``reached_goal`` says whether it
is the goal) or, with status 202, ``waiting`` (for the coverage to reach ``start_at``, or for
the node to be refined: ``for`` and ``reason`` say which; ask ``/next`` again). A step request
waits up to ``wait`` seconds before it answers ``waiting``."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Query, Response, status
from pydantic import BaseModel, ConfigDict, Field

from coordinator.api.deps import ServiceDep
from coordinator.service.executions import ExecutionError
from coordinator.service.runtime import Conflict, NotFound

router = APIRouter(tags=["executions"])

MAX_WAIT_S = 120.0


class ExecutionCreate(BaseModel):
    """When to start, and whether the branches it cannot reach are refined meanwhile."""

    model_config = ConfigDict(extra="forbid")

    start_at: float = Field(default=0.6, gt=0.0, le=1.0,
                            description="the robot starts acting once this fraction of the "
                                        "goal probability is covered")
    whole_policy: bool = Field(default=False, description="refine every branch while this "
                               "execution runs, not only those below where it is")


class Observation(BaseModel):
    """The outcome the robot observed, by name (as in the policy file)."""

    model_config = ConfigDict(extra="forbid")

    outcome: str = Field(min_length=1, max_length=200)
    wait: float = Field(default=30.0, ge=0.0, le=MAX_WAIT_S,
                        description="seconds to wait for the next node to be refined")


WaitQuery = Annotated[float, Query(ge=0.0, le=MAX_WAIT_S,
                                   description="seconds to wait while the step is waiting")]


def _missing(what: str, name: str) -> HTTPException:
    return HTTPException(status.HTTP_404_NOT_FOUND, detail=f"{what} {name} not found")


def _step(answer: dict[str, Any], response: Response) -> dict[str, Any]:
    if answer["status"] == "waiting":
        response.status_code = status.HTTP_202_ACCEPTED
    return answer


@router.post("/problems/{problem_id}/executions", status_code=status.HTTP_201_CREATED,
             responses={404: {"description": "no such problem"},
                        409: {"description": "the problem ended without a policy"}})
def create_execution(problem_id: str, body: ExecutionCreate, service: ServiceDep,
                     response: Response) -> dict[str, Any]:
    """Open an execution of the problem's policy (several may run on one problem)."""
    try:
        execution = service.open_execution(problem_id, body.start_at, body.whole_policy)
    except NotFound:
        raise _missing("Problem", problem_id) from None
    except Conflict as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None
    response.headers["Location"] = f"/v1/executions/{execution['id']}"
    return execution


@router.get("/executions/{eid}", responses={404: {"description": "no such execution"}})
async def get_execution(eid: str, service: ServiceDep) -> dict[str, Any]:
    """The execution: where it is, its history (nodes, actions, outcomes) and its waits."""
    execution = service.executions.get(eid)
    if execution is None:
        raise _missing("Execution", eid)
    return execution.to_plain()


@router.get("/executions/{eid}/next", responses={
    202: {"description": "waiting: for coverage, or for the node to be refined"},
    404: {"description": "no such execution"}})
def next_step(eid: str, service: ServiceDep, response: Response,
              wait: WaitQuery = 30.0) -> dict[str, Any]:
    """The step at the robot's node (it waits up to ``wait`` seconds while it cannot act)."""
    try:
        return _step(service.execution_next(eid, wait), response)
    except NotFound:
        raise _missing("Execution", eid) from None


@router.post("/executions/{eid}/observe", responses={
    202: {"description": "waiting for the node the outcome leads to to be refined"},
    404: {"description": "no such execution"},
    409: {"description": "an outcome the model does not predict here, or the execution has "
                         "ended or is not at an action"}})
def observe(eid: str, body: Observation, service: ServiceDep, response: Response
            ) -> dict[str, Any]:
    """Report the outcome the robot observed; the step where it leads."""
    try:
        return _step(service.execution_observe(eid, body.outcome, body.wait), response)
    except NotFound:
        raise _missing("Execution", eid) from None
    except ExecutionError as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None


@router.delete("/executions/{eid}", responses={404: {"description": "no such execution"}})
def close_execution(eid: str, service: ServiceDep) -> dict[str, Any]:
    """End the execution where it is (``leaf`` ``closed``): its problem is refined whole again."""
    try:
        return service.close_execution(eid)
    except NotFound:
        raise _missing("Execution", eid) from None
