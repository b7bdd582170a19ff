"""Content-addressed artifact store on a local directory shared by the API and the workers.

An object is stored once under ``objects/<first two hex digits>/<sha256>``; writing the same
bytes twice gives the same address, which makes retried tasks idempotent. Files arrive through a
temporary name in the same directory and are renamed into place, so a reader never sees half a
file. The interface (put, open, path, exists) is what an S3 store will implement later.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import tempfile
from pathlib import Path

CHUNK_BYTES = 1 << 20


class ArtifactStore:
    """Artifacts addressed by the SHA-256 of their bytes, under ``root``."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        (self.root / "objects").mkdir(parents=True, exist_ok=True)
        (self.root / "incoming").mkdir(parents=True, exist_ok=True)

    def path(self, digest: str) -> Path:
        """Where the object with ``digest`` lives (whether or not it exists)."""
        if len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
            raise ValueError(f"not a SHA-256 hex digest: {digest!r}")
        return self.root / "objects" / digest[:2] / digest

    def exists(self, digest: str) -> bool:
        return self.path(digest).is_file()

    def put_file(self, source: str | Path) -> tuple[str, int]:
        """Copy ``source`` into the store; returns (sha256 hex digest, size in bytes)."""
        digest = hashlib.sha256()
        size = 0
        handle, temporary = tempfile.mkstemp(dir=self.root / "incoming")
        try:
            with open(source, "rb") as reader, os.fdopen(handle, "wb") as writer:
                while chunk := reader.read(CHUNK_BYTES):
                    digest.update(chunk)
                    writer.write(chunk)
                    size += len(chunk)
                writer.flush()
                os.fsync(writer.fileno())
            target = self.path(digest.hexdigest())
            target.parent.mkdir(parents=True, exist_ok=True)
            if target.is_file():
                os.unlink(temporary)
            else:
                os.replace(temporary, target)
        finally:
            if os.path.exists(temporary):
                os.unlink(temporary)
        return digest.hexdigest(), size

    def copy_out(self, digest: str, destination: str | Path) -> Path:
        """Copy an object to ``destination`` (for a stage that needs a real file name)."""
        destination = Path(destination)
        shutil.copyfile(self.path(digest), destination)
        return destination
