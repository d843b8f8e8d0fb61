"""``/healthz`` (the process answers; never needs the token) and ``/readyz`` (problems are
being scheduled: 503 otherwise)."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Response, status

from coordinator.api.deps import ServiceDep, require_token
from coordinator.api.schemas import Health

router = APIRouter(tags=["health"])


@router.get("/healthz", response_model=Health)
async def healthz() -> Any:
    return {"status": "ok"}


@router.get("/readyz", response_model=Health, dependencies=[Depends(require_token)],
            responses={503: {"model": Health, "description": "the scheduler does not run"}})
def readyz(service: ServiceDep, response: Response) -> Any:
    if not service.ready:
        response.status_code = status.HTTP_503_SERVICE_UNAVAILABLE
        return {"status": "unavailable"}
    assert service.hub is not None
    return {"status": "ok", "workers": len(service.workers()),
            "problems": service.hub.listing(None, 1, 0)[1]}
