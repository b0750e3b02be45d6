"""pytest fixtures for the system tests (the helpers live in agvpm_testing)."""

from collections.abc import Iterator

import pytest

from agvpm_testing import Procs


@pytest.fixture
def procs() -> Iterator[Procs]:
    p = Procs()
    try:
        yield p
    finally:
        p.stop_all()
