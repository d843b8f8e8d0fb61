"""``/v1/problems``: submit, list, read, follow (Server-Sent Events), fetch the policy of, and
cancel problems."""

from __future__ import annotations

import json
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Depends, Header, HTTPException, Query, Request, Response, status
from fastapi.sse import EventSourceResponse, ServerSentEvent

from coordinator.api.deps import ServiceDep
from coordinator.api.schemas import ProblemCreate, ProblemPage, ProblemPublic, ProblemStatus
from coordinator.api.views import dag_view
from coordinator.service.requests import RequestError
from coordinator.service.runtime import Conflict

router = APIRouter(prefix="/problems", tags=["problems"])

STREAM_WAIT_S = 5.0
"""How long an event stream waits for news before it looks whether its client is still there."""


def _not_found(problem_id: str) -> HTTPException:
    return HTTPException(status.HTTP_404_NOT_FOUND, detail=f"Problem {problem_id} not found")


async def existing(problem_id: str, service: ServiceDep) -> str:
    """The id of a problem the service knows (404 otherwise)."""
    if service.hub is None or service.hub.get(problem_id) is None:
        raise _not_found(problem_id)
    return problem_id


ExistingId = Annotated[str, Depends(existing)]


@router.post("", status_code=status.HTTP_201_CREATED, response_model=ProblemPublic,
             responses={422: {"description": "the domain, problem, a parameter or an option is "
                                             "refused (the detail names the field)"},
                        413: {"description": "the body is over 1 MiB"}})
def create_problem(body: ProblemCreate, service: ServiceDep, response: Response) -> Any:
    """Queue a problem; it is stored before this answers."""
    try:
        view = service.submit(body.model_dump())
    except RequestError as exc:
        raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=[{
            "loc": ["body", *exc.field], "msg": str(exc), "type": "value_error",
            "input": body.model_dump().get(exc.field[0]) if exc.field else None}]) from None
    response.headers["Location"] = f"/v1/problems/{view['id']}"
    return view


@router.get("", response_model=ProblemPage)
async def list_problems(service: ServiceDep,
                  status_: Annotated[ProblemStatus | None, Query(alias="status")] = None,
                  limit: Annotated[int, Query(ge=1, le=1000)] = 50,
                  offset: Annotated[int, Query(ge=0)] = 0) -> Any:
    """The problems, newest first, optionally of one status."""
    assert service.hub is not None
    items, total = service.hub.listing(status_, limit, offset)
    return {"items": items, "total": total, "limit": limit, "offset": offset}


@router.get("/{problem_id}", response_class=Response,
            responses={200: {"model": ProblemPublic, "description": "the problem"},
                       404: {"description": "no such problem"}})
async def get_problem(problem_id: ExistingId, service: ServiceDep) -> Response:
    """The problem as it stands: status, coverage, paths, timeline, times, errors. (Served
    from the hub's cached JSON: this is the route clients poll.)"""
    assert service.hub is not None
    body = service.hub.view_json(problem_id)
    if body is None:
        raise _not_found(problem_id)
    return Response(body, media_type="application/json")


@router.delete("/{problem_id}", response_model=ProblemPublic,
               responses={404: {"description": "no such problem"},
                          409: {"description": "the problem has already ended"}})
def cancel_problem(problem_id: ExistingId, service: ServiceDep) -> Any:
    """Cancel a problem that has not ended: its jobs stop being handed out and late answers are
    dropped; what was refined stays (its policy, its timeline)."""
    try:
        return service.cancel(problem_id)
    except Conflict as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None


@router.get("/{problem_id}/policy", response_class=Response,
            responses={200: {"content": {"application/json": {}},
                             "description": "the stamp-policy/2 file as it stands"},
                       404: {"description": "no such problem"},
                       409: {"description": "no policy yet (the root solve has not ended)"}})
def get_policy(problem_id: ExistingId, service: ServiceDep) -> Response:
    """The ``stamp-policy/2`` file at any moment: while the solve runs, the refined part so
    far (``stamp validate`` passes on it, with ``covered_probability`` the coverage of that
    moment); once it has ended, the final one."""
    try:
        body = service.policy(problem_id)
    except Conflict as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None
    return Response(body, media_type="application/json")


@router.get("/{problem_id}/scene", responses={404: {"description": "no such problem"}})
def get_scene(problem_id: ExistingId, service: ServiceDep) -> dict[str, Any]:
    """The problem's scene as plain data (bodies, shapes, poses, robot), for drawing it."""
    try:
        return service.scene(problem_id)
    except Conflict as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None


@router.get("/{problem_id}/dag", responses={404: {"description": "no such problem"},
                                            409: {"description": "no policy yet"}})
def get_dag(problem_id: ExistingId, service: ServiceDep) -> dict[str, Any]:
    """The policy DAG without its motions: nodes (leaf kind, depth) and edges (action, outcome,
    probability), refined ones marked."""
    try:
        return dag_view(json.loads(service.policy(problem_id)))
    except Conflict as exc:
        raise HTTPException(status.HTTP_409_CONFLICT, detail=str(exc)) from None


@router.get("/{problem_id}/events", response_class=EventSourceResponse,
            responses={404: {"description": "no such problem"}})
async def follow_problem(problem_id: ExistingId, service: ServiceDep, request: Request,
                         last_event_id: Annotated[str | None, Header()] = None
                         ) -> AsyncIterator[ServerSentEvent]:
    """Server-Sent Events: ``status`` (every change), ``snapshot`` (every coverage change, at
    most 20 per second) and a final ``done``; ids count from 1, and ``Last-Event-ID`` resumes
    after the event it names. A client that comes after the end still gets the final snapshot,
    status and ``done``."""
    hub = service.hub
    assert hub is not None
    cursor = _event_id(last_event_id)
    while True:
        events, done = hub.events_after(problem_id, cursor)
        for event in events:
            yield ServerSentEvent(data=event.data, event=event.kind, id=str(event.id))
            cursor = event.id
        if done:
            return
        if await request.is_disconnected():
            return
        await hub.wait(problem_id, cursor, STREAM_WAIT_S)


def _event_id(text: str | None) -> int:
    """The event id a resuming client names (0: from the start, also for one it cannot have)."""
    try:
        value = int(text or 0)
    except ValueError:
        return 0
    return max(value, 0)
