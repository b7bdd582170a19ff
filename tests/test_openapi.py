from pathlib import Path

from services.api.openapi import openapi_document

COMMITTED = Path(__file__).resolve().parents[1] / "openapi" / "openapi.json"


def test_committed_openapi_matches_the_app():
    assert COMMITTED.read_text() == openapi_document(), "the API changed: run `make openapi` and commit the result"


def test_every_v1_route_requires_a_token():
    import json

    document = json.loads(COMMITTED.read_text())
    for path, operations in document["paths"].items():
        for method, operation in operations.items():
            if path.startswith("/v1/"):
                assert operation.get("security") == [{"HTTPBearer": []}], (method, path)
