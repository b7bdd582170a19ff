"""docker-compose.yml cannot run here (no Docker engine); check that it stays consistent with the code."""

from pathlib import Path

import yaml

from services.common.settings import Settings

ROOT = Path(__file__).resolve().parents[1]


def test_compose_wires_api_worker_broker_database_and_artifacts():
    compose = yaml.safe_load((ROOT / "docker-compose.yml").read_text())
    services = compose["services"]
    assert {"api", "worker", "redis", "postgres"} <= set(services)
    for name in ("api", "worker"):
        environment = services[name]["environment"]
        assert environment["IVC_BROKER_URL"].startswith("redis://redis:")
        assert environment["IVC_DATABASE_URL"].startswith("postgresql+psycopg://")
        assert f"artifacts:{environment['IVC_DATA_DIR']}" in services[name]["volumes"]
        unknown = {key[4:].lower() for key in environment} - set(Settings.model_fields)
        assert not unknown, f"{name} sets variables the settings do not know: {unknown}"
    assert "services.worker.tasks" in services["worker"]["command"]
    assert "services.api.main:app" in " ".join(services["api"]["command"])
    assert "artifacts" in compose["volumes"]
