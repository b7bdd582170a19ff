"""Filter designs: the built-in generic catalog plus each tenant's own uploads (mm, device frame).

Catalog designs are generic (inspired by public facts, not a manufacturer's geometry) and visible to
every tenant; an uploaded design is visible to its tenant only (others get 404). Names are unique
across the catalog and the tenant's own designs (409 otherwise).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from fastapi import APIRouter, HTTPException, Request, Response, status
from sqlalchemy import select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from ivccommon.devices.model import (
    DesignSummary,
    FilterDesign,
    catalog_design,
    catalog_names,
    design_from_dict,
    design_from_json,
    design_summary,
)
from services.api.deps import SessionDep, TenantDep
from services.api.schemas import ErrorPublic
from services.api.uploads import UnsupportedUploadError, UploadTooLargeError
from services.common.db import FilterDesignRecord

router = APIRouter(prefix="/v1", tags=["filters"])

MAX_DESIGN_BYTES = 1 << 20

ERRORS = {code: {"model": ErrorPublic} for code in (401, 404)}
UPLOAD_ERRORS = {code: {"model": ErrorPublic} for code in (401, 409, 413, 415, 422)}
DESIGN_BODY = {
    "requestBody": {
        "required": True,
        "description": f"a filter design (JSON, at most {MAX_DESIGN_BYTES >> 10} KiB); mm, device axis +z, "
        "apex at the origin",
        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/FilterDesign"}}},
    }
}


def _own_record(session: Session, tenant: str, name: str) -> FilterDesignRecord | None:
    return session.scalars(select(FilterDesignRecord).where(
        FilterDesignRecord.tenant == tenant, FilterDesignRecord.name == name)).first()


def find_design(session: Session, tenant: str, name: str) -> tuple[FilterDesign, str]:
    """The catalog design or the tenant's own design called ``name`` and its source; 404 otherwise."""
    if name in catalog_names():
        return catalog_design(name), "catalog"
    record = _own_record(session, tenant, name)
    if record is None:
        raise HTTPException(status.HTTP_404_NOT_FOUND, f"no filter design {name}")
    return design_from_dict(record.design, source=name), "tenant"


@router.get("/filters", response_model=list[DesignSummary], responses=ERRORS)
def list_filters(session: SessionDep, tenant: TenantDep) -> list[DesignSummary]:
    """The built-in generic designs, then the calling tenant's own designs (by name)."""
    summaries = [design_summary(catalog_design(name)) for name in catalog_names()]
    records = session.scalars(select(FilterDesignRecord).where(FilterDesignRecord.tenant == tenant)
                              .order_by(FilterDesignRecord.name))
    summaries += [design_summary(design_from_dict(r.design, source=r.name), source="tenant") for r in records]
    return summaries


@router.get("/filters/{name}", response_model=FilterDesign, responses=ERRORS)
def get_filter(name: str, session: SessionDep, tenant: TenantDep) -> FilterDesign:
    """The full design: nodes, members with sections, rigid parts, features."""
    return find_design(session, tenant, name)[0]


@router.post("/filters", status_code=status.HTTP_201_CREATED, response_model=DesignSummary,
             openapi_extra=DESIGN_BODY, responses=UPLOAD_ERRORS)
async def upload_filter(request: Request, response: Response, session: SessionDep,
                        tenant: TenantDep) -> DesignSummary:
    """Add a design of your own; it is validated (422 names the field) and visible to your tenant only."""
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if content_type != "application/json":
        raise UnsupportedUploadError(f"a filter design must be sent as application/json, got {content_type or 'none'}")
    body = await _read_limited(request, MAX_DESIGN_BYTES)
    design = await run_in_threadpool(design_from_json, body, source="the design")
    if design.name in catalog_names():
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"{design.name} is a built-in catalog design; choose another name")
    if _own_record(session, tenant, design.name) is not None:
        raise HTTPException(status.HTTP_409_CONFLICT, f"you already have a filter design called {design.name}")
    session.add(FilterDesignRecord(tenant=tenant, name=design.name, design=design.model_dump(mode="json")))
    try:
        session.commit()
    except IntegrityError:
        session.rollback()
        raise HTTPException(status.HTTP_409_CONFLICT,
                            f"you already have a filter design called {design.name}") from None
    response.headers["Location"] = f"/v1/filters/{design.name}"
    return design_summary(design, source="tenant")


@router.get("/filters/{name}/surface.stl", responses={**ERRORS, 200: {"content": {"model/stl": {}}}},
            response_class=Response)
def filter_surface(name: str, session: SessionDep, tenant: TenantDep) -> Response:
    """The design's watertight surface as binary STL (mm, device frame)."""
    from ivccommon.devices.export import export_design

    design, _ = find_design(session, tenant, name)
    with tempfile.TemporaryDirectory() as scratch:
        path = export_design(design, Path(scratch) / f"{design.name}.stl")
        content = path.read_bytes()
    return Response(content, media_type="model/stl",
                    headers={"Content-Disposition": f'attachment; filename="{design.name}.stl"'})


async def _read_limited(request: Request, limit: int) -> bytes:
    """The request body, refused (413) once it is larger than ``limit`` bytes, declared or received."""
    declared = request.headers.get("content-length")
    if declared is not None and declared.isdigit() and int(declared) > limit:
        raise UploadTooLargeError(f"a filter design may be at most {limit} bytes, this one is {declared}")
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise UploadTooLargeError(f"a filter design may be at most {limit} bytes")
        chunks.append(chunk)
    return b"".join(chunks)
