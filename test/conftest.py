"""pytest fixtures for the system tests (the helpers live in agvpm_testing).

System tests (marker ``system``) start real processes and measure them on whatever else the
machine is doing; one that fails is run once more (pytest-rerunfailures) and reported as a
rerun, so a load spike on a shared 2-core machine does not fail CI while a real fault, which
fails twice, still does.
"""

from collections.abc import Iterator

import pytest

from agvpm_testing import Procs


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        if item.get_closest_marker('system') is not None \
                and item.get_closest_marker('flaky') is None:
            item.add_marker(pytest.mark.flaky(reruns=1, reruns_delay=2))


@pytest.fixture
def procs() -> Iterator[Procs]:
    p = Procs()
    try:
        yield p
    finally:
        p.stop_all()
