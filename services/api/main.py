"""The FastAPI application: routers, shared state, and the mapping of stage errors to HTTP.

Run with ``uvicorn services.api.main:app`` (``make serve``); configuration comes from ``IVC_*``
environment variables through :class:`services.common.settings.Settings`.
"""

from __future__ import annotations

from celery import chain
from fastapi import FastAPI, Request, status
from fastapi.responses import JSONResponse

from ivccommon import __version__
from ivccommon.errors import EmptyResultError, InvalidInputError
from ivccommon.storage import ArtifactStore
from services.api.routes import filters, health, jobs, placements, plans, studies
from services.api.uploads import UnsupportedUploadError, UploadTooLargeError
from services.common.db import Job, make_engine, make_sessionmaker
from services.common.settings import Settings
from services.worker.celery_app import STAGE_TASKS, make_celery

ERROR_STATUS = (
    (UploadTooLargeError, status.HTTP_413_CONTENT_TOO_LARGE),
    (UnsupportedUploadError, status.HTTP_415_UNSUPPORTED_MEDIA_TYPE),
    (InvalidInputError, status.HTTP_422_UNPROCESSABLE_CONTENT),
    (EmptyResultError, status.HTTP_422_UNPROCESSABLE_CONTENT),
)


def create_app(settings: Settings | None = None) -> FastAPI:
    """An app bound to ``settings`` (read from the environment when omitted)."""
    settings = settings or Settings()
    settings.ensure_dirs()
    app = FastAPI(
        title="IVC filter planning service",
        version=__version__,
        description="Upload a CT, segment the inferior vena cava and its tributaries, download the vessel "
        "surface. Coordinates are LPS millimetres; every request needs a Bearer token of a tenant.",
    )
    celery = make_celery(settings)
    app.state.settings = settings
    app.state.sessionmaker = make_sessionmaker(make_engine(settings.sqlalchemy_url))
    app.state.store = ArtifactStore(settings.artifact_dir)
    app.state.celery = celery

    def enqueue(job: Job) -> None:
        steps = [
            celery.signature(STAGE_TASKS[stage], args=(job.id,), immutable=True).set(task_id=task_id)
            for stage, task_id in zip(job.stages, job.task_ids, strict=True)
        ]
        chain(*steps).apply_async(retry=True, retry_policy={"max_retries": 2, "interval_start": 0.2})

    def revoke(job: Job) -> None:
        celery.control.revoke(list(job.task_ids))

    app.state.enqueue = enqueue
    app.state.revoke = revoke

    for error_type, code in ERROR_STATUS:
        app.add_exception_handler(error_type, _status_handler(code))
    app.include_router(health.router)
    app.include_router(studies.router)
    app.include_router(jobs.router)
    app.include_router(filters.router)
    app.include_router(placements.router)
    app.include_router(plans.router)
    return app


def _status_handler(code: int):
    async def handler(_request: Request, error: Exception) -> JSONResponse:
        return JSONResponse({"detail": str(error)}, status_code=code)

    return handler


def __getattr__(name: str):
    # ``uvicorn services.api.main:app`` builds the app on first use, not at import (tests make their own).
    if name == "app":
        return create_app()
    raise AttributeError(name)
