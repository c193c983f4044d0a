"""The server's job workers die with it (issue: kill -9 of the server leaves its workers running)."""

import os
import signal
import subprocess
import sys
from pathlib import Path

from tests.waits import until

PARENT = """
import sys, time
from server.jobs.runner import JobRunner
from storage.db import make_engine, upgrade
upgrade(make_engine(sys.argv[1]))  # a worker needs the schema to poll for jobs
runner = JobRunner(sys.argv[1], sys.argv[2], "directory", 1)
runner.start()
print(runner.processes[0].pid, flush=True)
time.sleep(600)
"""


def alive(pid: int) -> bool:
    """Running, and not a zombie waiting for a reaper (a container's init may never reap it)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"


def test_a_worker_exits_when_its_server_is_killed(tmp_path):
    db = f"sqlite:///{tmp_path / 'teachbench.db'}"
    parent = subprocess.Popen(
        [sys.executable, "-c", PARENT, db, str(tmp_path / "artifacts")], stdout=subprocess.PIPE, text=True
    )
    worker = int(parent.stdout.readline())
    assert alive(worker)
    os.kill(parent.pid, signal.SIGKILL)
    parent.wait()
    until(lambda: not alive(worker), "the worker exiting after its server was killed")
