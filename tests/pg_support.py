"""A real PostgreSQL server for the tests: :mod:`himm_services.tools.postgres_server`.

Where there are no PostgreSQL binaries and we are not root, the tests that need a
server skip with the reason; as root they fail (.ci/run installs the ``postgresql``
package first).
"""

from __future__ import annotations

from himm_services.tools.postgres_server import PASSWORD, USER, PostgresServer, find_binaries

__all__ = ["PASSWORD", "USER", "PostgresServer", "find_binaries"]
