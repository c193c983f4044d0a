"""Large artefacts (datasets, checkpoints, reports, images), referenced from their rows by relative
path and sha256; a file is removed only with its row.

``ArtifactStore`` keeps them as files under ``<data_dir>/artifacts`` (one machine: the default).
``DatabaseArtifacts`` keeps them in the database's ``artifact`` table, for a server and workers on
machines that share a database but no disk; ``<data_dir>/artifacts`` is then each machine's cache.
Either way a job writes into a local workspace directory, and its files become artefacts only when
``publish`` adds them to the transaction that records the job's results, so a killed worker never
leaves half an artefact.
"""

from __future__ import annotations

import hashlib
import shutil
import uuid
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import Engine, delete, or_, select
from sqlalchemy.orm import Session, sessionmaker

from server.core.files import atomic_write
from storage.db import make_engine, session_factory, upgrade
from storage.models import Artifact


class ArtifactStore:
    """Artefacts as files; ``path`` is where one is."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self.root.mkdir(parents=True, exist_ok=True)

    def new_dir(self, kind: str) -> str:
        """A fresh relative directory name for one job's outputs, e.g. ``models/3f2a…``."""
        return f"{kind}/{uuid.uuid4().hex}"

    def write(self, relative: str, data: bytes) -> str:
        """Store ``data`` at ``relative``; returns its sha256."""
        return atomic_write(self.local(relative), data)

    def local(self, relative: str) -> Path:
        path = (self.root / relative).resolve()
        if not path.is_relative_to(self.root.resolve()):
            raise ValueError(f"artifact path {relative!r} leaves the store")
        return path

    def path(self, relative: str) -> Path:
        """A local file or directory holding the artefact(s) at ``relative``."""
        return self.local(relative)

    def publish(self, session: Session, relative: str) -> None:
        """Make the files a job wrote under ``relative`` artefacts, with ``session``'s commit."""

    def remove(self, relative: str) -> None:
        path = self.local(relative)
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)


class DatabaseArtifacts(ArtifactStore):
    """Artefacts as rows of the ``artifact`` table; ``root`` caches them as files on this machine.
    Artefacts never change once written (each job has a fresh directory), so a cached copy stays
    right until it is removed."""

    def __init__(self, root: Path, sessions: sessionmaker[Session]) -> None:
        super().__init__(root)
        self.sessions = sessions

    def write(self, relative: str, data: bytes) -> str:
        with self.sessions() as session:
            session.merge(_row(relative, data))
            session.commit()
        return super().write(relative, data)

    def path(self, relative: str) -> Path:
        local = self.local(relative)
        if local.is_file():
            return local
        # A directory (a report) may be cached in part (one of its checkpoints, fetched alone):
        # fetch whichever of its files this machine lacks, each written atomically.
        with self.sessions() as session:
            names = session.scalars(select(Artifact.path).where(_at_or_under(relative))).all()
            for name in names:
                data = (
                    None
                    if self.local(name).is_file()
                    else session.scalar(select(Artifact.data).where(Artifact.path == name))
                )
                if data is not None:  # None: on disk already, or removed since the listing
                    atomic_write(self.local(name), data)
        return local

    def publish(self, session: Session, relative: str) -> None:
        workspace = self.local(relative)
        for file in sorted(workspace.rglob("*")):
            if file.is_file():
                session.merge(_row(file.relative_to(self.root.resolve()).as_posix(), file.read_bytes()))

    def remove(self, relative: str) -> None:
        with self.sessions() as session:
            session.execute(delete(Artifact).where(_at_or_under(relative)))
            session.commit()
        super().remove(relative)


def _at_or_under(relative: str):
    """The artefact at ``relative``, or every one in the directory ``relative``."""
    return or_(Artifact.path == relative, Artifact.path.startswith(f"{relative.rstrip('/')}/", autoescape=True))


def _row(relative: str, data: bytes) -> Artifact:
    return Artifact(path=relative, data=data, sha256=hashlib.sha256(data).hexdigest(), size=len(data))


def open_artifacts(store: str, db_url: str, root: Path, sessions: sessionmaker[Session]) -> ArtifactStore:
    """The store ``store`` names (``directory``, ``database``, or ``auto``: the database for
    PostgreSQL, whose clients may be on other machines; files for SQLite, whose are not)."""
    if store == "database" or (store == "auto" and db_url.startswith("postgresql")):
        return DatabaseArtifacts(root, sessions)
    return ArtifactStore(root)


@dataclass(frozen=True)
class Storage:
    engine: Engine
    sessions: sessionmaker[Session]
    artifacts: ArtifactStore


def open_storage(db_url: str, store: str, root: Path, migrate: bool = True) -> Storage:
    """The database (brought to the newest schema unless ``migrate`` is False: a worker leaves that
    to the server) and its artefact store, opened the one way the server, the job workers and the
    CLI open them."""
    engine = make_engine(db_url)
    if migrate:
        upgrade(engine)
    sessions = session_factory(engine)
    return Storage(engine, sessions, open_artifacts(store, db_url, root, sessions))
