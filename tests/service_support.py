"""Helpers for tests of the API and worker: settings on a temporary directory, real Redis."""

from __future__ import annotations

import contextlib
import os
import socket
import uuid
from collections.abc import Iterator

import pytest

from services.common.settings import Settings

REDIS_URL = os.environ.get("IVC_TEST_REDIS_URL", "redis://127.0.0.1:6379/11")
POSTGRES_SERVER = os.environ.get(
    "IVC_TEST_POSTGRES_SERVER", "postgresql+psycopg://ivc_test:ivc_test@127.0.0.1:5432"
)
TOKENS = {"alpha": "alpha-token-0001", "beta": "beta-token-0002"}


def auth(tenant: str = "alpha") -> dict[str, str]:
    return {"Authorization": f"Bearer {TOKENS[tenant]}"}


def port_open(host: str, port: int) -> bool:
    with socket.socket() as sock:
        sock.settimeout(0.5)
        return sock.connect_ex((host, port)) == 0


def require_redis() -> None:
    if not port_open("127.0.0.1", 6379):
        pytest.fail("Redis is not running on 127.0.0.1:6379; `make test` starts it")


def make_settings(data_dir, *, database_url: str = "", **overrides) -> Settings:
    """Settings on ``data_dir`` with a queue of their own, so no other test's worker takes the work."""
    return Settings(
        data_dir=data_dir,
        database_url=database_url,
        broker_url=REDIS_URL,
        queue=f"test-{uuid.uuid4().hex[:12]}",
        api_tokens=",".join(f"{tenant}:{token}" for tenant, token in TOKENS.items()),
        **overrides,
    )


@contextlib.contextmanager
def scratch_postgres_database() -> Iterator[str]:
    """A new, empty PostgreSQL database for one test (its URL); dropped afterwards."""
    from sqlalchemy import create_engine, text

    name = f"ivc_test_{uuid.uuid4().hex[:12]}"
    admin = create_engine(f"{POSTGRES_SERVER}/postgres", isolation_level="AUTOCOMMIT")
    with admin.connect() as connection:
        connection.execute(text(f'CREATE DATABASE "{name}"'))
    try:
        yield f"{POSTGRES_SERVER}/{name}"
    finally:
        with admin.connect() as connection:
            connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
        admin.dispose()


def drop_queue(settings: Settings) -> None:
    """Remove a test's queue from Redis (other runs on the same Redis keep theirs)."""
    import redis

    redis.Redis.from_url(REDIS_URL).delete(settings.queue)
