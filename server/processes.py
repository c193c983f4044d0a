"""The API served by several processes on one port, and the primary beside them.

One Python process spends most of a request in FastAPI, pydantic and SQLAlchemy, holding the GIL,
so it serves about one core's worth of requests however many cores there are. Here every API
process listens on the same port (SO_REUSEPORT: the kernel spreads the connections over them),
and all begin to answer together, once each is ready.
The primary holds what exists once (the 3D view, the robot link, the simulated scene, the job
runner and the housekeeping) and listens on loopback only; the API processes answer from the
database and forward the view's, the link's and the camera's requests to it. ``teachbench serve``
starts them all and stops them together.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import BinaryIO

import uvicorn
from fastapi import FastAPI

from server.app import Primary, create_app
from server.config import Settings
from server.primary_only import keep_primary_only_out

PARENT_CHECK_S = 1.0  # how soon an API process notices that its primary is gone
READY = b"ready"  # what an API process tells the primary once it listens
GO = b"g"  # what the primary tells each API process once all are ready: answer now


def listening_socket(host: str, port: int, shared: bool = True) -> socket.socket:
    """A TCP socket listening on ``host``:``port``; ``shared``: other processes may listen on the
    same port (SO_REUSEPORT) and the kernel spreads new connections over all of them."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    if shared:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEPORT, 1)
    sock.bind((host, port))
    sock.listen(2048)
    return sock


def settings_environment(settings: Settings) -> dict[str, str]:
    """``settings`` as the TEACHBENCH_* variables that give an API process the same ones (the token
    stays out of the process list); it runs no 3D view, no job workers and imports no example."""
    env = {}
    for name, value in settings.model_dump().items():
        if value is None:
            continue
        if isinstance(value, Path):
            value = str(value.resolve())
        env[f"TEACHBENCH_{name.upper()}"] = value if isinstance(value, str) else json.dumps(value)
    return env | {"TEACHBENCH_VIEW": "false", "TEACHBENCH_WORKERS": "0", "TEACHBENCH_EXAMPLE": "false"}


class ApiProcesses:
    """``count`` API processes beside the primary, started once the primary serves (the database
    is migrated, the example data loaded, the view's port known) and stopped with it."""

    def __init__(self, settings: Settings, count: int, primary_url: str, access_log: bool = False) -> None:
        self.settings, self.count, self.primary_url, self.access_log = settings, count, primary_url, access_log
        self.processes: list[subprocess.Popen] = []

    def start(self, view_port: int | None) -> None:
        """Start them side by side and let them answer together: each listens on the port, says
        READY, and waits for GO, which comes once every one is ready. The kernel spreads
        connections over the listening processes only; had the first answered alone, every
        connection opened meanwhile (a browser's keep-alive ones, a client's whole pool) would stay
        on it."""
        env = {**os.environ, **settings_environment(self.settings)}
        go_wait, go = os.pipe()
        answers: list[BinaryIO] = []
        try:
            for _ in range(self.count):
                ready, told = os.pipe()
                answers.append(os.fdopen(ready, "rb"))
                command = [sys.executable, "-m", "server.processes", self.primary_url, str(view_port or "")]
                command += [str(told), str(go_wait), str(os.getpid())] + (["--access-log"] if self.access_log else [])
                self.processes.append(subprocess.Popen(command, env=env, pass_fds=[told, go_wait]))
                os.close(told)
            for process, answer in zip(self.processes, answers, strict=True):
                if answer.readline().strip() != READY:  # end of file: it exited first
                    self.stop()
                    raise RuntimeError(f"an API process did not start (exit status {process.wait()})")
            os.write(go, GO * self.count)
        finally:
            os.close(go_wait)
            os.close(go)  # a GO never written reads as the end of the pipe: the processes give up
            for answer in answers:
                answer.close()
        where = f"http://{self.settings.host}:{self.settings.port}/"
        view = f"; the 3D view on port {view_port}" if view_port else ""
        print(f"teachbench: serving {where} from {self.count} processes{view}", flush=True)

    def stop(self) -> None:
        for process in self.processes:
            process.terminate()
        for process in self.processes:
            try:
                process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                process.kill()


def serve_in_processes(settings: Settings, processes: int, access_log: bool) -> None:
    """``processes`` API processes on the port, and the primary in this process beside them,
    reached by them over loopback: the 3D view and the robot link then have a process (and a
    GIL) of their own, whatever load the API is under."""
    with listening_socket(settings.host, settings.port, shared=False):
        pass  # taken by another program: say so here, not from every API process
    internal = listening_socket("127.0.0.1", 0, shared=False)
    primary_url = f"http://127.0.0.1:{internal.getsockname()[1]}"
    app = create_app(settings, companions=ApiProcesses(settings, processes, primary_url, access_log))
    config = uvicorn.Config(app, timeout_graceful_shutdown=3, access_log=access_log, log_level="warning")
    uvicorn.Server(config).run(sockets=[internal])


def api_process_app(settings: Settings, primary: Primary) -> FastAPI:
    """An API process's app: the primary's libraries kept out of this process from here on (a
    request that needs one is answered by ``primary``)."""
    keep_primary_only_out()
    return create_app(settings, primary=primary)


def run_api_process(
    primary_url: str, view_port: int | None, ready_fd: int, go_fd: int, primary_pid: int, access_log: bool
) -> None:
    """One API process (its settings from the environment ``settings_environment`` wrote). It
    listens, writes READY to ``ready_fd``, answers once GO comes on ``go_fd`` (connections queue
    on its socket meanwhile), and ends when the primary does, however that ends."""
    settings = Settings()
    app = api_process_app(settings, Primary(primary_url, view_port))
    log_level = "info" if access_log else "warning"
    server = uvicorn.Server(
        uvicorn.Config(app, timeout_graceful_shutdown=3, access_log=access_log, log_level=log_level)
    )

    def end_with_parent() -> None:  # also when the primary was gone before this process got here
        while os.getppid() == primary_pid:
            time.sleep(PARENT_CHECK_S)
        server.should_exit = True

    sock = listening_socket(settings.host, settings.port)
    try:
        with os.fdopen(ready_fd, "wb") as primary:
            primary.write(READY + b"\n")
    except BrokenPipeError:
        return  # the primary is gone
    answer = os.read(go_fd, len(GO))  # unbuffered: each process takes its own GO from the pipe, no more
    os.close(go_fd)
    if answer != GO:
        return  # the primary gave up (another process failed) or is gone
    threading.Thread(target=end_with_parent, daemon=True).start()
    server.run(sockets=[sock])


if __name__ == "__main__":
    url, view_port, ready_fd, go_fd, primary_pid = sys.argv[1:6]
    port = int(view_port) if view_port else None
    run_api_process(url, port, int(ready_fd), int(go_fd), int(primary_pid), "--access-log" in sys.argv)
