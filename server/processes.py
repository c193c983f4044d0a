"""The API served by several processes on one port, and the primary beside them.

One Python process spends most of a request in FastAPI, pydantic and SQLAlchemy, holding the GIL,
so it serves about one core's worth of requests however many cores there are. Here every API
process listens on the same port (SO_REUSEPORT: the kernel spreads the connections over them).
The primary holds what exists once (the 3D view, the robot link, the job runner and the
housekeeping) and listens on loopback only; the API processes answer from the database and
forward the view's and the link's requests to it. ``teachbench serve`` starts them all and stops
them together.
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

import uvicorn

from server.app import Primary, create_app
from server.config import Settings

PARENT_CHECK_S = 1.0  # how soon an API process notices that its primary is gone
READY = b"ready"  # what an API process tells the primary, on its stdout, once it listens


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
        """Start them and wait until each listens: until then the kernel would hand every new
        connection to the primary, and a browser's keep-alive connections stay where they landed."""
        env = {**os.environ, **settings_environment(self.settings)}
        for _ in range(self.count):
            ready, told = os.pipe()
            command = [sys.executable, "-m", "server.processes", self.primary_url, str(view_port or ""), str(told)]
            command += [str(os.getpid())] + (["--access-log"] if self.access_log else [])
            self.processes.append(subprocess.Popen(command, env=env, pass_fds=[told]))
            os.close(told)
            with os.fdopen(ready, "rb") as said:
                if said.readline().strip() != READY:  # end of file: it exited first
                    self.stop()
                    raise RuntimeError(f"an API process did not start (exit status {self.processes[-1].wait()})")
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


def run_api_process(primary_url: str, view_port: int | None, ready_fd: int, primary_pid: int, access_log: bool) -> None:
    """One API process (its settings from the environment ``settings_environment`` wrote); it
    writes READY to ``ready_fd`` once it listens, and ends when the primary does, however that ends."""
    settings = Settings()
    app = create_app(settings, primary=Primary(primary_url, view_port))
    log_level = "info" if access_log else "warning"
    server = uvicorn.Server(
        uvicorn.Config(app, timeout_graceful_shutdown=3, access_log=access_log, log_level=log_level)
    )

    def end_with_parent() -> None:  # also when the primary was gone before this process got here
        while os.getppid() == primary_pid:
            time.sleep(PARENT_CHECK_S)
        server.should_exit = True

    def say_when_ready() -> None:
        while not server.started and not server.should_exit:
            time.sleep(0.05)
        if server.started:
            with os.fdopen(ready_fd, "wb") as primary:
                primary.write(READY + b"\n")

    threading.Thread(target=end_with_parent, daemon=True).start()
    threading.Thread(target=say_when_ready, daemon=True).start()
    server.run(sockets=[listening_socket(settings.host, settings.port)])


if __name__ == "__main__":
    url, view_port, ready_fd, primary_pid = sys.argv[1:5]
    port = int(view_port) if view_port else None
    run_api_process(url, port, int(ready_fd), int(primary_pid), "--access-log" in sys.argv)
