"""What the routes depend on: the running service, and the bearer token when one is set."""

from __future__ import annotations

import hmac
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from coordinator.service.runtime import Service

_bearer = HTTPBearer(auto_error=False, description="the service's token (stamp serve --token)")


def get_service(request: Request) -> Service:
    return request.app.state.service


def require_token(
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
