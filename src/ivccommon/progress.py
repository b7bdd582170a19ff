"""The progress callback every long stage takes: ``progress(fraction, message)``, fraction in [0, 1]."""

from __future__ import annotations

from collections.abc import Callable

ProgressCallback = Callable[[float, str], None]
