"""Export and import speed of every format for 1,000 stored demos (goal: ≤ 2 s each way for
LeRobot), through the same domain calls the API and the CLI make, on a SQLite database."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from server.domain.demos import export_demos, import_demo_files
from server.exchange.files import EXPORT_FORMATS
from server.robot.kinematics import arm_limits, rest_posture
from storage.db import make_engine, session_factory, upgrade
from storage.models import Demo

DEMOS = 1000
SAMPLES = 200  # 4 s at 50 Hz, a typical taught grasp


def _sessions(directory: Path):
    engine = make_engine(f"sqlite:///{directory / 'bench.db'}")
    upgrade(engine)
    return session_factory(engine)


def _store_demos(sessions) -> None:
    rng = np.random.default_rng(0)
    rest, (lower, upper) = rest_posture("left"), arm_limits("left")
    with sessions() as session:
        for i in range(DEMOS):
            reach = rng.uniform(-0.4, 0.4, 5) * np.linspace(0, 1, SAMPLES)[:, None]
            demo = Demo(arm="left", rate_hz=50.0, task="grasp-cube", status="accepted", tags=[f"b{i % 7}"])
            demo.array = np.clip(rest + reach, lower, upper)
            session.add(demo)
        session.commit()


def export_import_speed() -> list[tuple[str, str]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        source = _sessions(Path(tmp))
        _store_demos(source)
        for format, (_, suffix) in EXPORT_FORMATS.items():
            with source() as session:
                start = time.perf_counter()
                data = export_demos(session, format, None)
                out_s = time.perf_counter() - start
            target = _sessions(Path(tempfile.mkdtemp(dir=tmp)))
            with target() as session:
                start = time.perf_counter()
                imported = import_demo_files(session, [(f"export.{suffix}", data)])
                in_s = time.perf_counter() - start
            assert len(imported) == DEMOS
            rows.append((f"{format}: export / import", f"{out_s:.2f} s / {in_s:.2f} s ({len(data) / 1e6:.1f} MB)"))
    return [(f"{DEMOS} demos × {SAMPLES} samples", ""), *rows]


if __name__ == "__main__":
    for name, value in export_import_speed():
        print(f"{name:<34} {value}")
