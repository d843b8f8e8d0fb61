"""``/v1/workers``: the workers the coordinator knows."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from coordinator.api.deps import ServiceDep
from coordinator.api.schemas import WorkerPublic

router = APIRouter(prefix="/workers", tags=["workers"])


@router.get("", response_model=list[WorkerPublic])
def list_workers(service: ServiceDep) -> Any:
    """Every worker: id, host, pid, state, the problem whose job it holds, jobs done, busy
    time."""
    return service.workers()
