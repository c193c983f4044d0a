"""Job event streams on a real server process: many open streams hold no connection, thread or
session each; the server keeps answering, gives its resources back, and stops on SIGTERM."""

import asyncio
import os
import signal
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from tests.api.factories import demo_body
from tests.live import free_port
from tests.waits import http, until, until_answering

# Starts robots, servers or workers as processes of their own: make test-fast leaves it out.
pytestmark = pytest.mark.live


def resources(pid: int) -> tuple[int, int]:
    """(threads, open file descriptors) of a process."""
    return len(os.listdir(f"/proc/{pid}/task")), len(os.listdir(f"/proc/{pid}/fd"))


@pytest.fixture
def server_process(tmp_path):
    port = free_port()
    env = {**os.environ, "TEACHBENCH_WORKERS": "0", "TEACHBENCH_VIEW": "false"}
    # One process: what is measured here (threads, descriptors, the shutdown) is that process's.
    command = [sys.executable, "-m", "server.cli", "serve", "--processes", "1", "--data-dir", str(tmp_path)]
    command += ["--port", str(port)]
    process = subprocess.Popen(command, env=env, cwd=Path(__file__).parents[2], stderr=subprocess.PIPE, text=True)
    url = f"http://127.0.0.1:{port}"
    until_answering(url, process)
    yield process, url
    if process.poll() is None:
        process.kill()
        process.communicate()


async def open_streams(url: str, job_id: int, count: int):
    """``count`` open event streams, each having received the job's first state."""
    client = httpx.AsyncClient(timeout=60, limits=httpx.Limits(max_connections=count + 10))
    streams = []
    for _ in range(count):
        stream = client.stream("GET", f"{url}/api/jobs/{job_id}/events")
        response = await stream.__aenter__()
        streams.append((stream, response))
    # Keep each line iterator: a dropped one is closed when collected, and it closes its stream.
    lines = [response.aiter_lines() for _, response in streams]
    for line in lines:
        assert await anext(line) == "event: job"
    return client, [(stream, line) for (stream, _), line in zip(streams, lines, strict=True)]


async def close_streams(client, streams) -> None:
    for stream, _ in streams:
        await stream.__aexit__(None, None, None)
    await client.aclose()


def test_many_open_streams_leave_the_server_answering_and_give_everything_back(server_process):
    process, url = server_process
    job = http.post(f"{url}/api/jobs", json={"kind": "train", "params": {"epochs": 3}}).json()  # stays queued

    async def scenario():
        client, streams = await open_streams(url, job["id"], 1)  # warm: the poller's thread exists
        await close_streams(client, streams)
        await asyncio.sleep(1)
        baseline = resources(process.pid)
        client, streams = await open_streams(url, job["id"], 100)  # far more than the pool's 15
        during = resources(process.pid)
        async with httpx.AsyncClient(timeout=30) as other:
            assert (await other.get(f"{url}/api/health")).status_code == 200
            assert (await other.post(f"{url}/api/demos", json=demo_body())).status_code == 201
            assert (await other.get(f"{url}/api/demos")).json()["count"] == 1
            assert (await other.get(f"{url}/api/jobs")).json()["count"] == 1
        await close_streams(client, streams)
        return baseline, during

    baseline, during = asyncio.run(scenario())
    assert during[0] <= baseline[0] + 2, (baseline, during)  # no thread per stream
    until(lambda: resources(process.pid)[1] <= baseline[1] + 2, f"the streams' descriptors given back to {baseline}")


def test_sigterm_stops_the_server_with_streams_open(server_process):
    process, url = server_process
    job = http.post(f"{url}/api/jobs", json={"kind": "train", "params": {"epochs": 3}}).json()

    async def scenario():
        client, streams = await open_streams(url, job["id"], 50)
        process.send_signal(signal.SIGTERM)
        await asyncio.to_thread(until, lambda: process.poll() is not None, "the server stopping on SIGTERM")
        await client.aclose()

    asyncio.run(scenario())
    assert "Finished server process" in process.communicate()[1]  # the shutdown ran to its end
    # After its graceful shutdown uvicorn re-raises the signal it caught, so the exit status says SIGTERM.
    assert process.returncode == -signal.SIGTERM
