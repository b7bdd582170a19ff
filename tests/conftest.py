"""Shared fixtures."""

import pytest

from tests.synthetic import tube_volume


@pytest.fixture
def tube():
    return tube_volume()
