"""What the routes depend on: the running service, and the bearer token when one is set.

Dependencies, and routes that never wait (reads of the hub's records), are ``async``: a plain
function would be run in a worker thread for every request, which costs more than the route
itself (measured: a third of the requests per second). Routes that wait for the scheduler's
thread are plain functions, so the event loop never blocks."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from coordinator.service.runtime import Service

_bearer = HTTPBearer(auto_error=False, description="the service's token (stamp serve --token)")


async def get_service(request: Request) -> Service:
    return request.app.state.service


async def require_token(
    request: Request,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
) -> None:
    """401 unless the request carries ``Authorization: Bearer <token>`` (when the service has
    a token; without one every request passes)."""
    token: str | None = request.app.state.token
    if token is None:
        return
    given = "" if credentials is None else credentials.credentials
    if credentials is None or credentials.scheme.lower() != "bearer" or not hmac.compare_digest(
            given.encode(), token.encode()):
        raise HTTPException(status.HTTP_401_UNAUTHORIZED,
                            detail="missing or wrong bearer token (Authorization: Bearer ...)",
                            headers={"WWW-Authenticate": "Bearer"})


ServiceDep = Annotated[Service, Depends(get_service)]
