"""Print the app's OpenAPI document (``make openapi`` writes it to ``openapi/openapi.json``)."""

from __future__ import annotations

import json
import sys
import tempfile

from services.api.main import create_app
from services.common.settings import Settings


def openapi_document() -> str:
    """The schema as committed: sorted keys, two-space indent, trailing newline."""
    with tempfile.TemporaryDirectory() as data_dir:
        app = create_app(Settings(data_dir=data_dir, database_url=f"sqlite:///{data_dir}/schema.sqlite3"))
        return json.dumps(app.openapi(), indent=2, sort_keys=True, ensure_ascii=False) + "\n"


if __name__ == "__main__":
    sys.stdout.write(openapi_document())
