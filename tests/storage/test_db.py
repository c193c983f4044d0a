"""Migrations carry a database forward without losing rows or links."""

import json
import math

import numpy as np
import pytest
import sqlalchemy as sa
from alembic import command
from alembic.config import Config
from hypothesis import given
from hypothesis import strategies as st

from server.core.errors import Invalid
from storage.db import MIGRATIONS, make_engine, read_json, session_factory, upgrade
from storage.models import Demo, DemoSamples, Observation, Recording, Target


def old_database(url: str):
    """An engine on a database at revision 0001 holding a demo, its recording, a target and an
    observation with explicit ids."""
    engine = make_engine(url)
    config = Config()
    config.set_main_option("script_location", str(MIGRATIONS))
    with engine.begin() as connection:
        config.attributes["connection"] = connection
        command.upgrade(config, "0001")
        samples = np.zeros((120, 5), "<f4")
        connection.execute(
            sa.text(
                "INSERT INTO demo (id, arm, rate_hz, source, status, task, tags, notes, segments, meta, created_at,"
                " data, shape) VALUES (7, 'left', 50, 'robot', 'new', 'grasp-cube', '[]', '', '[]', '{}',"
                " '2026-01-01 00:00:00', :data, :shape)"
            ),
            {"data": samples.tobytes(), "shape": json.dumps([120, 5])},
        )
        connection.execute(
            sa.text(
                "INSERT INTO recording (id, arm, rate_hz, source, task, status, demo_id, created_at)"
                " VALUES (3, 'left', 50, 'robot', 'grasp-cube', 'finished', 7, '2026-01-01 00:00:00')"
            )
        )
        connection.execute(
            sa.text(
                "INSERT INTO target (id, arm, notes, meta, created_at, data, shape)"
                " VALUES (4, 'left', '', '{}', '2026-01-01 00:00:00', :data, '[5]')"
            ),
            {"data": np.zeros(5, "<f4").tobytes()},
        )
        connection.execute(
            sa.text(
                "INSERT INTO observation (id, target_id, cx, cy, head_pitch, head_yaw, detected)"
                " VALUES (9, 4, 0.5, 0.3, 0.2, 0.1, true)"
            )
        )
    return engine


def test_an_old_database_gains_counts_and_keeps_every_row_and_link(tmp_path, database):
    engine = old_database(database or f"sqlite:///{tmp_path / 'old.db'}")
    upgrade(engine)
    with session_factory(engine)() as session:
        demo = session.get(Demo, 7)
        assert demo.sample_count == 120 and abs(demo.duration_s - 119 / 50) < 1e-12
        assert demo.array.shape == (120, 5) and not demo.array.any()  # the samples moved to their own table
        assert demo.created_at.tzinfo is not None
        assert session.get(Recording, 3).demo_id == 7  # links survive the table rebuilds
        assert session.get(Observation, 9).target_id == 4 and session.get(Target, 4) is not None
    engine.dispose()


JSON_VALUES = st.recursive(
    st.none()
    | st.booleans()
    | st.integers()
    | st.integers(-(2**80), 2**80)
    | st.floats(allow_nan=False)
    | st.text()
    | st.sampled_from(["\ud800", "a\udfff"]),  # lone surrogates, which st.text never makes
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12,
)


@pytest.mark.sqlite_only("read_json alone: no database involved")
@given(JSON_VALUES)
def test_a_stored_json_value_reads_back_as_the_stdlib_reads_it(value):
    stored = json.dumps(value)  # what the engine writes: integers beyond 64 bits and lone surrogates included
    expected = json.loads(stored)
    for read in (read_json(stored), read_json(stored.encode())):
        assert read == expected and repr(read) == repr(expected)  # an integer stays one, -0.0 keeps its sign


def test_json_columns_written_with_nan_infinity_or_huge_integers_stay_readable(tmp_path, database):
    """The stdlib writes NaN and Infinity (SQLite keeps them; PostgreSQL's json refuses them),
    which orjson refuses, and integers beyond 64 bits, which orjson would read as floats. No row
    is written with such an integer now (the storage refuses it), but one from before, or from
    another program, reads back as it was."""
    engine = make_engine(database or f"sqlite:///{tmp_path / 'json.db'}")
    upgrade(engine)
    meta = {"huge": 2**70 + 1, "text": "ü", "values": [0.1, -0.0]}  # 2**70 + 1: no float equals it
    if engine.dialect.name == "sqlite":
        meta |= {"nan": float("nan"), "inf": float("inf")}
    with session_factory(engine)() as session:
        demo = Demo(arm="left", rate_hz=50.0, meta={})
        demo.array = np.zeros((3, 5), "<f4")
        session.add(demo)
        session.commit()
        demo_id = demo.id
        demo.meta = meta
        with pytest.raises(Invalid, match="demo.meta.huge"):
            session.commit()
        session.rollback()
        update = sa.text("UPDATE demo SET meta = :meta WHERE id = :id")
        session.execute(update, {"meta": json.dumps(meta), "id": demo_id})
        session.commit()
    with session_factory(engine)() as session:
        read = session.get(Demo, demo_id).meta
    assert {k: v for k, v in read.items() if k != "nan"} == {k: v for k, v in meta.items() if k != "nan"}
    assert engine.dialect.name != "sqlite" or math.isnan(read["nan"])
    engine.dispose()


@pytest.mark.sqlite_only("AUTOINCREMENT: PostgreSQL's sequences never hand an id out twice anyway")
def test_a_migrated_sqlite_database_never_hands_out_a_deleted_id_again(tmp_path):
    engine = old_database(f"sqlite:///{tmp_path / 'old.db'}")
    upgrade(engine)
    with session_factory(engine)() as session:
        session.delete(session.get(Demo, 7))
        session.commit()
        assert session.get(DemoSamples, 7) is None  # the database deleted the samples with their demo
        again = Demo(arm="left", rate_hz=50.0)
        again.array = np.zeros((3, 5))
        session.add(again)
        session.commit()
        assert again.id == 8  # the deleted id 7 is not handed out again
    with engine.connect() as connection:
        ddl = connection.exec_driver_sql("SELECT sql FROM sqlite_master WHERE name = 'demo'").scalar()
        assert "AUTOINCREMENT" in ddl
    engine.dispose()


@pytest.mark.sqlite_only("SQLite's one writer at a time; PostgreSQL locks rows")
@pytest.mark.sqlite_only("the writer queue is SQLite's: PostgreSQL locks rows")
def test_sqlite_writers_queue_for_the_lock_instead_of_failing_on_it(tmp_path):
    """With SQLite's own wait turned off, writers from many threads at once would fail with
    "database is locked"; queued on the writer lock, every one of them commits."""
    from concurrent.futures import ThreadPoolExecutor

    engine = make_engine(f"sqlite:///{tmp_path / 'queue.db'}")

    @sa.event.listens_for(engine, "connect")
    def _no_wait(connection, _record) -> None:
        connection.execute("PRAGMA busy_timeout = 0")

    with engine.begin() as connection:
        connection.exec_driver_sql("CREATE TABLE counter (id INTEGER PRIMARY KEY, n INTEGER)")
        connection.exec_driver_sql("INSERT INTO counter VALUES (1, 0)")

    def add_one(_: int) -> None:
        with engine.begin() as connection:  # read-modify-write: it holds the lock from its first write
            connection.exec_driver_sql("UPDATE counter SET n = n WHERE id = 1")
            n = connection.exec_driver_sql("SELECT n FROM counter WHERE id = 1").scalar()
            connection.exec_driver_sql("UPDATE counter SET n = ? WHERE id = 1", (n + 1,))

    with ThreadPoolExecutor(8) as pool:
        list(pool.map(add_one, range(200)))
    with engine.connect() as connection:
        assert connection.exec_driver_sql("SELECT n FROM counter").scalar() == 200
    engine.dispose()


@pytest.mark.sqlite_only("the writer queue is SQLite's: PostgreSQL locks rows")
def test_a_writer_on_the_event_loop_queues_without_holding_the_loop_up(tmp_path):
    """``writer_turn`` takes the writer lock at once when it is free; while another writer holds
    it, the loop goes on (had it blocked, the holder would let go only after HANG_S, with the
    turn already taken), and the turn comes once the holder commits."""
    import asyncio
    import threading

    from storage.db import writer_turn
    from tests.waits import HANG_S

    engine = make_engine(f"sqlite:///{tmp_path / 'turn.db'}")
    with engine.begin() as connection:
        connection.exec_driver_sql("CREATE TABLE counter (id INTEGER PRIMARY KEY, n INTEGER)")
        connection.exec_driver_sql("INSERT INTO counter VALUES (1, 0)")
    sessions = session_factory(engine)
    holding, let_go = threading.Event(), threading.Event()

    def holder() -> None:  # another writer: holds the lock until told (or, if never told, HANG_S)
        with engine.begin() as connection:
            connection.exec_driver_sql("UPDATE counter SET n = 10 WHERE id = 1")
            holding.set()
            let_go.wait(HANG_S)

    async def scenario() -> bool:
        with sessions() as session:
            turn = asyncio.ensure_future(writer_turn(session))
            for _ in range(3):
                await asyncio.sleep(0)  # the loop runs on
            waited = not turn.done()
            let_go.set()
            await turn
            session.execute(sa.text("UPDATE counter SET n = n + 1 WHERE id = 1"))
            session.commit()
        with sessions() as session:
            await writer_turn(session)  # free now: taken at once
            session.execute(sa.text("UPDATE counter SET n = n + 1 WHERE id = 1"))
            session.commit()
        return waited

    thread = threading.Thread(target=holder)
    thread.start()
    assert holding.wait(HANG_S)
    assert asyncio.run(scenario()) is True
    thread.join()
    with engine.connect() as connection:
        assert connection.exec_driver_sql("SELECT n FROM counter").scalar() == 12  # the holder's 10, then both
    engine.dispose()


def test_a_kept_read_is_read_again_after_any_commit_from_any_connection_or_process(tmp_path, database):
    """``kept_until_commit`` gives what its read gave, without the session beginning a
    transaction, for as long as nothing is committed: a commit through another session, or from
    another process, has it read again; so does a session already in a transaction. Without a
    way to tell (PostgreSQL) it reads every time."""
    import subprocess
    import sys

    from storage.db import kept_until_commit

    url = database or f"sqlite:///{tmp_path / 'kept.db'}"
    engine = make_engine(url)
    with engine.begin() as connection:
        connection.exec_driver_sql("CREATE TABLE counter (id INTEGER PRIMARY KEY, n INTEGER)")
        connection.exec_driver_sql("INSERT INTO counter VALUES (1, 0)")
    sessions = session_factory(engine)
    reads = []

    def read(session) -> int:
        reads.append(1)
        return session.execute(sa.text("SELECT n FROM counter")).scalar_one()

    def kept() -> tuple[int, int]:
        with sessions() as session:
            value = kept_until_commit(session, read)
            return value, len(reads)

    def commit(n: int) -> None:
        with sessions() as session:
            session.execute(sa.text("UPDATE counter SET n = :n"), {"n": n})
            session.commit()

    if database is not None:  # PostgreSQL: nothing tells of another's commit cheaply
        assert [kept(), kept()] == [(0, 1), (0, 2)]
        engine.dispose()
        return
    assert kept() == (0, 1)
    with sessions() as session:
        assert kept_until_commit(session, read) == 0 and len(reads) == 1
        assert not session.in_transaction()  # the database was not touched
    commit(1)
    assert [kept(), kept()] == [(1, 2), (1, 2)]
    other = f"import sqlite3; sqlite3.connect({str(tmp_path / 'kept.db')!r}, isolation_level=None)"
    writer = f"{other}.execute('UPDATE counter SET n = 2')"
    subprocess.run([sys.executable, "-c", writer], check=True)
    assert [kept(), kept()] == [(2, 3), (2, 3)]
    with sessions() as session:
        session.execute(sa.text("SELECT 1"))  # its own snapshot
        assert kept_until_commit(session, read) == 2 and len(reads) == 4
    engine.dispose()
