"""Shared test helpers."""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator

import pytest
from hypothesis import settings

# Deterministic property tests: every run draws the same examples (derived from each
# test's name), so CI's verdict is the code's, not the draw's. HYPOTHESIS_PROFILE=explore
# draws fresh ones (and remembers failures in .hypothesis/) to look further.
settings.register_profile("himm", derandomize=True, database=None, print_blob=True)
settings.register_profile("explore", derandomize=False, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "himm"))


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption(
        "--console-figure",
        default=None,
        metavar="PNG",
        help="tests/stack/test_console.py also saves its console screenshot here "
        "(the README's: docs/figures/console.png)",
    )


def free_port() -> int:
    """A TCP port on loopback that nothing listens on right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(autouse=True, scope="session")
def _own_state_home(tmp_path_factory: pytest.TempPathFactory) -> Iterator[None]:
    """The stacks tests start write their state file (``himm up``'s, for the monitors)
    under a folder of the run's own, never over a developer's ``~/.local/state/himm``;
    XDG_STATE_HOME, not HIMM_STACK_FILE, since some tests clear every HIMM_ variable."""
    before = os.environ.get("XDG_STATE_HOME")
    os.environ["XDG_STATE_HOME"] = str(tmp_path_factory.mktemp("state"))
    yield
    if before is None:
        os.environ.pop("XDG_STATE_HOME", None)
    else:
        os.environ["XDG_STATE_HOME"] = before


@pytest.fixture
def zenoh_port() -> int:
    return free_port()


@pytest.fixture(scope="session")
def postgres_server() -> Iterator[object]:
    """A real PostgreSQL server for the session (tests/pg_support.py); skipped, with the
    reason, only where there are no PostgreSQL binaries and we are not root."""
    from pg_support import PostgresServer, find_binaries

    binaries = find_binaries()
    if binaries is None:
        if os.geteuid() != 0:
            pytest.skip("no PostgreSQL binaries (initdb, pg_ctl, postgres): apt-get install postgresql")
        pytest.fail("no PostgreSQL binaries although root: .ci/run installs Debian's postgresql package")
    server = PostgresServer(binaries, free_port())
    try:
        server.start()
        yield server
    finally:
        server.stop()


@pytest.fixture
def postgres_url(postgres_server) -> str:
    """The URL (with its password) of a new, empty database on the session's server."""
    return postgres_server.new_database()


@pytest.fixture(params=["sqlite", "postgres"])
def make_repo(request: pytest.FixtureRequest, tmp_path) -> Iterator[object]:
    """``make(**options)``: a repository of the backend the test runs on (SQLite in
    ``tmp_path``, or a new database on the session's PostgreSQL server), the same
    storage each call; closed after the test. ``make.backend`` names it."""
    made: list = []
    if request.param == "sqlite":
        from himm_services.archive.storage import SQLiteRepository

        path = tmp_path / "a" / "archive.sqlite3"

        def make(**options: object) -> object:
            made.append(SQLiteRepository(path, **options))
            return made[-1]
    else:
        from himm_services.archive.postgres import PostgresRepository

        url = request.getfixturevalue("postgres_url")

        def make(**options: object) -> object:
            made.append(PostgresRepository(url, **options))
            return made[-1]

    make.backend = request.param
    yield make
    for repo in made:
        repo.close()
