"""``/v1/domains``: the installed domains, their parameter schemas and named problems."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from coordinator.api.schemas import DomainPublic
from domains.registry import installed_domains

router = APIRouter(prefix="/domains", tags=["domains"])


@router.get("", response_model=list[DomainPublic], response_model_by_alias=True)
async def list_domains() -> Any:
    return [d.to_plain() for d in installed_domains().values()]
