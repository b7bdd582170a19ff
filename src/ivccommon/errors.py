"""Typed errors raised by stages.

Every error says what input was wrong and how to fix it. Callers map them: the CLI to a one-line
message and a non-zero exit, the API to a 4xx response, the worker to a failed job record.
"""


class IvcError(Exception):
    """Base class of every error a stage raises on purpose."""


class InvalidInputError(IvcError, ValueError):
    """The caller's input (file, parameter, seed) is unusable; the message says why."""


class ImageReadError(InvalidInputError):
    """An image file or DICOM series cannot be read as a volume."""


class SeedError(InvalidInputError):
    """A seed point lies outside the volume or not in the structure to segment."""


class EmptyResultError(IvcError):
    """A stage produced nothing (for example no surface in an empty label map)."""


class MeshingError(IvcError):
    """The volume mesher failed on this geometry; the message says where."""
