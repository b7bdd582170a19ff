"""Injected dependencies: settings, database session, the caller's tenant."""

from __future__ import annotations

import hashlib
import hmac
from collections.abc import Iterator
from typing import Annotated

from fastapi import Depends, HTTPException, Request, status
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.orm import Session

from services.common.settings import Settings

bearer = HTTPBearer(auto_error=False, description="a token issued for your tenant (IVC_API_TOKENS)")


def get_settings(request: Request) -> Settings:
    return request.app.state.settings


def get_session(request: Request) -> Iterator[Session]:
    with request.app.state.sessionmaker() as session:
        yield session


def get_tenant(
    settings: Annotated[Settings, Depends(get_settings)],
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(bearer)],
) -> str:
    """The tenant of the Bearer token; 401 without a valid one."""
    if credentials is None or credentials.scheme.lower() != "bearer":
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "a Bearer token is required",
                            headers={"WWW-Authenticate": "Bearer"})
    presented = hashlib.sha256(credentials.credentials.encode()).hexdigest()
    for known, tenant in settings.token_tenants.items():
        if hmac.compare_digest(presented, known):
            return tenant
    raise HTTPException(status.HTTP_401_UNAUTHORIZED, "the token is not valid",
                        headers={"WWW-Authenticate": "Bearer"})


SettingsDep = Annotated[Settings, Depends(get_settings)]
SessionDep = Annotated[Session, Depends(get_session)]
TenantDep = Annotated[str, Depends(get_tenant)]
