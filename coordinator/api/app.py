"""The FastAPI application of ``stamp serve``: the routers under ``/v1``, health checks, the
OpenAPI document at ``/openapi.json`` and the dashboard at ``/``.

With a token, every route but ``/healthz`` needs ``Authorization: Bearer <token>`` (401
otherwise), ``/openapi.json`` included. The dashboard's static files (``/``, ``/static/...``)
are the one exception: they hold no data, and a browser cannot put a bearer header on a page
it navigates to; the page asks for the token and sends it with every request it makes.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import Depends, FastAPI, Request, status
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

from coordinator.api.deps import require_token
from coordinator.api.limits import MAX_BODY_BYTES, BodySizeLimit
from coordinator.api.routers import domains, executions, health, problems, workers
from coordinator.service.runtime import Service, Unavailable

DASHBOARD = Path(__file__).resolve().parent / "dashboard"
API_VERSION = "1"


def create_app(service: Service, token: str | None = None,
               max_body: int = MAX_BODY_BYTES) -> FastAPI:
    """The application over a started ``service``; ``token``: the bearer token every route
    but ``/healthz`` then requires."""
    app = FastAPI(title="stamp", version=API_VERSION,
                  description="A distributed, anytime solver for stochastic task and motion "
                              "planning: submit problems, follow their coverage, fetch "
                              "their policies.",
                  docs_url=None, redoc_url=None, openapi_url=None)
    app.state.service = service
    app.state.token = token
    app.add_middleware(BodySizeLimit, limit=max_body)
    secured = [Depends(require_token)]
    for router in (problems.router, executions.router, workers.router, domains.router):
        app.include_router(router, prefix="/v1", dependencies=secured)
    app.include_router(health.router)

    @app.exception_handler(Unavailable)
    async def unavailable(request: Request, exc: Unavailable) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status.HTTP_503_SERVICE_UNAVAILABLE)

    @app.get("/openapi.json", include_in_schema=False, dependencies=secured)
    def openapi() -> dict[str, Any]:
        return app.openapi()

    @app.get("/", include_in_schema=False)
    def dashboard() -> FileResponse:
        return FileResponse(DASHBOARD / "index.html")

    app.mount("/static", StaticFiles(directory=DASHBOARD), name="static")
    return app
