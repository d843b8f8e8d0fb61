"""The HTTP API (FastAPI, JSON under ``/v1``, OpenAPI at ``/openapi.json``) and the dashboard,
over a running ``coordinator.service.runtime.Service``: one router per resource
(``routers/``), ``...Create``/``...Public`` bodies (``schemas``), dependencies through
``Depends`` (``deps``)."""
