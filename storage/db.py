"""Engine and sessions: SQLite (WAL, foreign keys) by default, any SQLAlchemy URL otherwise.

The schema is Alembic's: ``upgrade`` brings a database to the newest revision at start.
"""

from __future__ import annotations

import asyncio
import fcntl
import json
import os
import re
import sqlite3
import threading
import time
import weakref
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import orjson
from alembic import command
from alembic.config import Config
from sqlalchemy import Engine, Executable, Result, create_engine, event, inspect, select, text
from sqlalchemy.orm import Session, sessionmaker

from server.core.errors import Invalid
from server.core.values import value_problem
from storage.models import storable_id

MIGRATIONS = Path(__file__).parent / "migrations"


def make_engine(url: str) -> Engine:
    # A connection for each of the thread pool's 40 workers and then some: an API process's
    # requests must not queue for one (SQLAlchemy's default allows 15 in all).
    pool = {"pool_size": 10, "max_overflow": 40}
    connect_args = {"timeout": 30} if url.startswith("sqlite") else {}
    engine = create_engine(url, connect_args=connect_args, json_deserializer=read_json, **pool)
    if url.startswith("sqlite"):

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(connection, _record) -> None:
            cursor = connection.cursor()
            cursor.execute("PRAGMA journal_mode=WAL")  # readers do not block the job writers
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.close()

        if (database := sqlite_file(engine)) is not None:
            queue_writers(engine, Path(database).with_suffix(".writer.lock"))
    return engine


def sqlite_file(engine: Engine) -> str | None:
    """The path of the SQLite file ``engine`` opens; None for another database or one in memory
    (the writer queue and the commit watch need a file that every connection shares)."""
    database = engine.url.database
    return database if engine.dialect.name == "sqlite" and database not in (None, "", ":memory:") else None


# 19 digits in a row may be an integer beyond 64 bits, which orjson would read as a float
# (json.dumps writes a float with at most 17 digits).
MAYBE_BEYOND_64_BITS = re.compile(r"\d{19}")


def read_json(stored: str | bytes) -> Any:
    """A JSON column's value as stored, as ``json.loads`` reads it. orjson reads a demo's four
    small lists in a twentieth of the stdlib's time (a list page decodes a hundred of them);
    what it refuses (NaN, Infinity, lone surrogates, all of which the stdlib writes) or would
    read otherwise (integers beyond 64 bits) the stdlib reads, so every stored value reads back
    the same."""
    text = stored if isinstance(stored, str) else bytes(stored).decode()
    if not MAYBE_BEYOND_64_BITS.search(text):
        try:
            return orjson.loads(text)
        except orjson.JSONDecodeError:
            pass
    return json.loads(text)


WRITE = re.compile(r"\s*(INSERT|UPDATE|DELETE|REPLACE|CREATE|DROP|ALTER|VACUUM)\b", re.IGNORECASE)


def queue_writers(engine: Engine, lock_path: Path) -> None:
    """SQLite has one writer at a time; a connection that finds the write lock taken polls for it
    with growing sleeps (up to 100 ms each), so under many writers some wait for a second while
    the lock is mostly free. Here a connection first queues for an exclusive ``flock`` on
    ``lock_path`` (the kernel wakes the next waiter the moment it is released, in any process of
    this server, its API processes and its job workers alike) at its transaction's first write,
    and lets it go when it goes back to the pool."""

    @event.listens_for(engine, "connect")
    def _open_lock(_connection, record) -> None:
        record.info["writer_lock"] = os.open(lock_path, os.O_RDWR | os.O_CREAT, 0o644)

    @event.listens_for(engine, "close")
    def _close_lock(_connection, record) -> None:  # closing the descriptor also lets a held lock go
        if "writer_lock" in record.info:
            os.close(record.info.pop("writer_lock"))
            record.info.pop("writing", None)

    @event.listens_for(engine, "before_cursor_execute")
    def _queue(connection, _cursor, statement, _parameters, _context, _executemany) -> None:
        info = connection.connection.info  # the pooled connection's, kept across checkouts
        if not info.get("writing") and WRITE.match(statement):
            fcntl.flock(info["writer_lock"], fcntl.LOCK_EX)
            info["writing"] = True

    def _release(info: dict) -> None:
        if info.pop("writing", False):
            fcntl.flock(info["writer_lock"], fcntl.LOCK_UN)

    # At checkin, not at the commit event (which comes before the commit itself): a session hands
    # its connection back as its transaction ends, so that is when the next writer may go.
    event.listen(engine, "checkin", lambda _connection, record: _release(record.info))


# Another writer's label edit holds the turn for a millisecond or two: waiting that long on the
# loop costs the loop less than the trip through a worker thread and back, which under load waits
# a whole round of the loop's other work. A longer writer (an import) is waited for in a thread.
LOOP_WAIT_S = 0.005
LOOP_POLL_S = 0.0002


async def writer_turn(session: Session) -> None:
    """Take SQLite's writer queue (``queue_writers``) for ``session``'s transaction, holding up the
    event loop for at most ``LOOP_WAIT_S``. A route on the loop calls this just before it writes,
    and then writes on the loop: in a worker thread, a write beside a busy loop waits for the GIL at
    every SQLite call (one PATCH took 30 s beside a loop that never idled). A turn that does not
    come that soon is waited for in a worker thread, which passes it straight on, and the loop
    tries again: a turn taken in the thread would be held idle until the busy loop came back to
    it, stalling every other process's writers meanwhile. Does nothing without a queue
    (PostgreSQL)."""
    info = session.connection().connection.info
    if "writer_lock" not in info or info.get("writing"):
        return
    lock = info["writer_lock"]
    deadline = time.monotonic() + LOOP_WAIT_S
    while True:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            if time.monotonic() < deadline:
                time.sleep(LOOP_POLL_S)
                continue
            await asyncio.to_thread(_wait_for_turn, lock)
            deadline = time.monotonic() + LOOP_WAIT_S
        else:
            info["writing"] = True
            return


def _wait_for_turn(lock: int) -> None:
    fcntl.flock(lock, fcntl.LOCK_EX)
    fcntl.flock(lock, fcntl.LOCK_UN)


def upgrade(engine: Engine) -> None:
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    sqlite = engine.dialect.name == "sqlite"
    with engine.connect() as connection:
        if sqlite:
            # Migrations rebuild tables; with foreign keys on, dropping the old copy would cascade
            # deletes and null links. SQLite only changes this pragma outside a transaction.
            connection.exec_driver_sql("PRAGMA foreign_keys=OFF")
            connection.commit()
        with connection.begin():
            config.attributes["connection"] = connection
            command.upgrade(config, "head")
            if sqlite and connection.exec_driver_sql("PRAGMA foreign_key_check").first() is not None:
                raise RuntimeError("the migrated database has dangling references; nothing was changed")
        if sqlite:
            connection.exec_driver_sql("PRAGMA foreign_keys=ON")
            connection.commit()


def lock_rows(session: Session, model, ids: list[int]) -> None:
    """Hold the write lock on ``model``'s rows ``ids`` until ``session`` commits, so that a
    read-modify-write started after this sees every commit before it and none during it: two
    appends to one recording, or two tag edits of one demo, then run one after the other. On
    PostgreSQL these rows' locks; on SQLite, which has one writer, the database's write lock, taken
    now rather than at the first write (Python's sqlite3 begins a transaction before a write)."""
    if session.get_bind().dialect.name == "sqlite":
        session.execute(text(f"UPDATE {model.__tablename__} SET id = id WHERE 0"))
    else:
        storable = [i for i in ids if storable_id(i)]  # no row has another id; PostgreSQL refuses to compare
        session.execute(select(model.id).where(model.id.in_(storable)).with_for_update())


def read_rows(session: Session, statement: Executable, parameters: dict[str, Any] | None = None) -> Result:
    """``statement`` (a Core read) run on ``session``'s connection, in its transaction. The ORM's
    handling of a statement (its compile state, autoflush, its events) cost about 40 µs a
    statement (two reads of a demo: 225 µs through the session, 143 µs on its connection); a read
    that builds no ORM object needs none of it. It does not flush: the session must have no
    changes the read should see."""
    return session.connection().execute(statement, parameters)


class CommitWatch:
    """Whether anything has been committed to a SQLite database file since an earlier look, by any
    connection of any process, for a few microseconds a look: ``PRAGMA data_version`` on a
    connection of the watch's own, which never writes (SQLite changes the value a connection sees
    whenever another connection has committed since it last looked)."""

    def __init__(self, path: str) -> None:
        self._connection = sqlite3.connect(path, check_same_thread=False, isolation_level=None)
        self._lock = threading.Lock()  # one connection for every thread of the process

    def version(self) -> int:
        with self._lock:
            return self._connection.execute("PRAGMA data_version").fetchone()[0]


T = TypeVar("T")


class _KeptReads:
    """An engine's ``kept_until_commit`` results: per read, the watch's version it was made at."""

    def __init__(self, watch: CommitWatch) -> None:
        self.watch = watch
        self.lock = threading.Lock()
        self.reads: dict[Callable, tuple[int, Any]] = {}


_KEPT: weakref.WeakKeyDictionary[Engine, _KeptReads | None] = weakref.WeakKeyDictionary()
_KEPT_LOCK = threading.Lock()


def _kept_reads(engine: Engine) -> _KeptReads | None:
    with _KEPT_LOCK:
        if engine not in _KEPT:
            database = sqlite_file(engine)
            _KEPT[engine] = None if database is None else _KeptReads(CommitWatch(database))
        return _KEPT[engine]


def kept_until_commit(session: Session, read: Callable[[Session], T]) -> T:
    """``read(session)``; or, while nothing has been committed to the database since it last ran,
    what it gave then, without the session touching the database (a fresh session's first read
    is a connection from the pool, a transaction and SQLAlchemy's result handling: predict's
    lookup of what serves cost it about half a millisecond of its 2.6 that way). Only on a SQLite
    file, which has a ``CommitWatch``, and only for a session that has not begun a transaction:
    one that has may hold changes of its own, or a snapshot the answer must agree with. ``read``
    returns what no caller changes, from the database alone."""
    kept = _kept_reads(session.get_bind())  # type: ignore[arg-type]
    if kept is None or session.in_transaction():
        return read(session)
    # Looked at before the read: a commit during it makes the next look differ, never the reverse.
    version = kept.watch.version()
    with kept.lock:
        seen = kept.reads.get(read)
    if seen is not None and seen[0] == version:
        return seen[1]
    value = read(session)
    with kept.lock:
        kept.reads[read] = (version, value)
    return value


def session_factory(engine: Engine) -> sessionmaker[Session]:
    factory = sessionmaker(engine, expire_on_commit=False)
    event.listen(factory, "before_flush", _refuse_unkeepable_values)
    return factory


def _refuse_unkeepable_values(session: Session, _context, _instances) -> None:
    """The last line behind the API's guard and the file readers, for what reaches the tables
    another way (a parquet's strings, the 3D view, the bridge): what no database can store (a
    lone surrogate, a NUL, an integer past 64 bits) is refused with the column's name, before
    the insert could fail on it. (The full text rule is the boundary's: ``server.core.values``.)"""
    for row in (*session.new, *session.dirty):
        state = inspect(row)
        for attribute in state.mapper.column_attrs:
            value = state.dict.get(attribute.key)  # what was loaded or set: nothing is read here
            if value is None or isinstance(value, bytes | float | bool):
                continue
            refused = value_problem(value, finite=False, storable_only=True)
            if refused is not None:
                where = ".".join(map(str, (state.mapper.persist_selectable.name, attribute.key, *refused.loc)))
                raise Invalid(f"{where} {refused.problem}", code="value_refused")


def compact(engine: Engine, free_fraction: float = 0.25) -> dict[str, int]:
    """Give space back on SQLite: fold the WAL into the file and truncate it; VACUUM when more than
    ``free_fraction`` of the file is free pages (after deletes). Returns the page counts seen."""
    if engine.dialect.name != "sqlite":
        return {}
    with engine.connect() as connection:
        connection.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
        pages = connection.exec_driver_sql("PRAGMA page_count").scalar() or 0
        free = connection.exec_driver_sql("PRAGMA freelist_count").scalar() or 0
        if pages and free / pages > free_fraction:
            connection.exec_driver_sql("VACUUM")
            connection.exec_driver_sql("PRAGMA wal_checkpoint(TRUNCATE)")
        return {"pages": int(pages), "free_pages": int(free)}
