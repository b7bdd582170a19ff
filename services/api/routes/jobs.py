"""Jobs: state and progress, cancellation, artifacts."""

from __future__ import annotations

from fastapi import APIRouter, Request, status
from fastapi.responses import FileResponse
from sqlalchemy import select

from services.api.deps import SessionDep, TenantDep
from services.api.routes.records import artifact_public, get_owned, job_public
from services.api.schemas import ArtifactPublic, ErrorPublic, JobPublic
from services.common.db import FINISHED_STATES, Artifact, Job, JobState, utcnow

router = APIRouter(prefix="/v1", tags=["jobs"])

ERRORS = {code: {"model": ErrorPublic} for code in (401, 404)}


@router.get("/jobs/{job_id}", response_model=JobPublic, responses=ERRORS)
def get_job(job_id: str, session: SessionDep, tenant: TenantDep) -> JobPublic:
    """State, current stage, progress 0–1, error message and artifacts of a job."""
    return job_public(session, get_owned(session, Job, job_id, tenant))


@router.delete("/jobs/{job_id}", status_code=status.HTTP_202_ACCEPTED, response_model=JobPublic, responses=ERRORS)
def cancel_job(job_id: str, request: Request, session: SessionDep, tenant: TenantDep) -> JobPublic:
    """Cancel a job; a running stage stops at its next progress report. Finished jobs are unchanged."""
    job = get_owned(session, Job, job_id, tenant)
    if job.state not in FINISHED_STATES:
        job.state, job.finished_at, job.message = JobState.cancelled.value, utcnow(), "cancelled by the user"
        session.commit()
        request.app.state.revoke(job)
    return job_public(session, job)


@router.get("/jobs/{job_id}/artifacts", response_model=list[ArtifactPublic], responses=ERRORS)
def list_artifacts(job_id: str, session: SessionDep, tenant: TenantDep) -> list[ArtifactPublic]:
    job = get_owned(session, Job, job_id, tenant)
    records = session.scalars(select(Artifact).where(Artifact.job_id == job.id).order_by(Artifact.created_at))
    return [artifact_public(a) for a in records]


@router.get("/artifacts/{artifact_id}", response_class=FileResponse,
            responses={**ERRORS, 200: {"content": {"application/octet-stream": {}}}, 206: {"description": "range"}})
def download_artifact(artifact_id: str, request: Request, session: SessionDep, tenant: TenantDep) -> FileResponse:
    """The artifact's bytes, with its content type and file name; Range requests are honoured."""
    artifact = get_owned(session, Artifact, artifact_id, tenant)
    path = request.app.state.store.path(artifact.sha256)
    return FileResponse(path, media_type=artifact.media_type, filename=artifact.filename,
                        headers={"ETag": f'"{artifact.sha256}"'})
