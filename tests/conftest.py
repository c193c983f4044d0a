"""Shared fixtures: expensive robot set-ups are computed once per test session."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

from server.robot import workbench as wb
from server.robot.kinematics import ARMS
from server.sim.demonstrator import solve_grasp_postures
from server.sim.scene import Scene

# The virtual robots the tests start listen on free ports of loopback, not NAOqi's: the servers the
# tests start (and the ones they start in processes, which inherit this) may reach them. A test of
# the allow-list itself sets its own.
os.environ.setdefault("TEACHBENCH_ROBOT_ADDRESSES", '["127.0.0.1:*"]')

# The same examples on every run and machine: a property test never passes today and fails tomorrow.
settings.register_profile("teachbench", derandomize=True, database=None, deadline=None)
settings.load_profile("teachbench")


def side_placements(arm: str) -> list[int]:
    return [p for p in range(len(wb.PLACEMENTS)) if wb.arm_for_side(wb.PLACEMENTS[p][1]) == arm]


@pytest.fixture(scope="session")
def grasp_postures() -> dict[str, dict[int, np.ndarray]]:
    """J_T for every placement, per arm (the demonstrator's IK)."""
    return {arm: solve_grasp_postures(arm, side_placements(arm)) for arm in ARMS}


@pytest.fixture(scope="session")
def scene():
    with Scene() as s:
        yield s


@pytest.fixture(scope="module")
def robot_url():
    """The virtual Pepper (``--no-teacher``) for a module's tests; the test's own hand guides it."""
    from tests.live import virtual_pepper

    with virtual_pepper() as (url, _):
        yield url


@pytest.fixture(scope="session")
def postgres():
    """One throwaway PostgreSQL server for the whole run (``tests.postgres``)."""
    from tests.postgres import start_postgres, stop_postgres

    server, home = start_postgres()
    yield server
    stop_postgres(home)


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """The marks ``make test-fast`` leaves out, from what a test needs: ``browser`` for the ones
    in tests/e2e, ``postgres`` for those on a PostgreSQL server (the ``postgres`` fixture, or the
    ``database`` fixture's PostgreSQL half), ``live`` for those on the virtual Pepper (``robot_url``:
    a robot in a process of its own). ``trains``, ``fuzz`` and any other ``live`` a test or its
    module sets itself."""
    for item in items:
        if "e2e" in item.path.parts:
            item.add_marker(pytest.mark.browser)
        if "robot_url" in getattr(item, "fixturenames", ()):
            item.add_marker(pytest.mark.live)
        params = getattr(item, "callspec", None)
        if "postgres" in getattr(item, "fixturenames", ()) or (
            params is not None and params.params.get("database") == "postgresql"
        ):
            item.add_marker(pytest.mark.postgres)


@pytest.fixture(params=["sqlite", "postgresql"])
def database(request, monkeypatch):
    """The database a test's server uses: its data dir's SQLite file, or a fresh PostgreSQL
    database (through TEACHBENCH_DATABASE_URL, which servers and workers the test starts inherit).
    A test marked ``sqlite_only`` checks what only SQLite has and runs once."""
    if request.param == "sqlite":
        yield None
        return
    marker = request.node.get_closest_marker("sqlite_only")
    if marker:
        pytest.skip(f"SQLite only: {marker.args[0]}")
    server = request.getfixturevalue("postgres")
    url = server.create_database()
    monkeypatch.setenv("TEACHBENCH_DATABASE_URL", url)
    yield url
    server.drop_database(url)
