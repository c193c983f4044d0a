"""A throwaway PostgreSQL server for the tests: Debian's binaries, a temp directory, a free port and
a Unix socket only; one fresh database per test. As root the server runs as the ``postgres`` user
(PostgreSQL refuses root), through ``runuser``."""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import tempfile
import uuid
from dataclasses import dataclass
from pathlib import Path

from tests.live import free_port


@dataclass
class PostgresServer:
    socket_dir: Path
    port: int

    def url(self, database: str = "postgres") -> str:
        return f"postgresql+psycopg://postgres@/{database}?host={self.socket_dir}&port={self.port}"

    def _admin(self, sql: str) -> None:
        import psycopg

        with psycopg.connect(host=str(self.socket_dir), port=self.port, user="postgres", autocommit=True) as c:
            c.execute(sql)

    def create_database(self) -> str:
        """A fresh, empty database's SQLAlchemy URL."""
        name = f"t_{uuid.uuid4().hex[:12]}"
        self._admin(f'CREATE DATABASE "{name}"')
        return self.url(name)

    def drop_database(self, url: str) -> None:
        name = url.split("/")[-1].split("?")[0]
        self._admin(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)')


def _binary(name: str) -> str:
    found = sorted(glob.glob(f"/usr/lib/postgresql/*/bin/{name}")) or [shutil.which(name) or ""]
    if not found[-1]:
        raise RuntimeError(f"PostgreSQL's {name} is not installed (Debian package postgresql; make test installs it)")
    return found[-1]


def _as_postgres(command: list[str]) -> list[str]:
    return ["runuser", "-u", "postgres", "--", *command] if os.geteuid() == 0 else command


def start_postgres() -> tuple[PostgresServer, tempfile.TemporaryDirectory]:
    """Initialise and start a server; the returned directory holds its data and socket."""
    home = tempfile.TemporaryDirectory(prefix="teachbench-pg-")
    root = Path(home.name)
    data, sockets = root / "data", root / "run"
    sockets.mkdir()
    if os.geteuid() == 0:
        shutil.chown(root, "postgres")
        shutil.chown(sockets, "postgres")
    quiet = {"check": True, "stdout": subprocess.DEVNULL, "stderr": subprocess.PIPE}
    subprocess.run(
        _as_postgres([_binary("initdb"), "-D", str(data), "-U", "postgres", "-A", "trust", "-E", "UTF8"]), **quiet
    )
    port = free_port()
    options = f"-p {port} -k {sockets} -c listen_addresses='' -c fsync=off -c max_connections=200"
    log = root / "server.log"
    subprocess.run(
        _as_postgres([_binary("pg_ctl"), "-D", str(data), "-o", options, "-l", str(log), "-w", "start"]), **quiet
    )
    return PostgresServer(sockets, port), home


def stop_postgres(home: tempfile.TemporaryDirectory) -> None:
    data = Path(home.name) / "data"
    subprocess.run(_as_postgres([_binary("pg_ctl"), "-D", str(data), "-m", "immediate", "stop"]), capture_output=True)
    home.cleanup()
