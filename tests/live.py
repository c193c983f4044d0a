"""The whole app in a background thread on real ports (browser and bridge tests, benchmarks)."""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import uvicorn

from server.app import create_app
from server.bridge import connect_robot
from server.config import Settings
from server.robot.naoqi import ROBOT_PASSWORD_ENV, RobotLogin
from tests.waits import until


def free_port() -> int:
    """A TCP port nobody listens on right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LiveServer:
    def __init__(self, data_dir: Path, **settings) -> None:
        self.port = free_port()
        self.settings = Settings(data_dir=data_dir, port=self.port, **settings)
        self.server: uvicorn.Server | None = None
        self.thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> LiveServer:
        self.app = create_app(self.settings)
        config = uvicorn.Config(
            self.app, host="127.0.0.1", port=self.port, log_level="warning", timeout_graceful_shutdown=3
        )
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        # On a busy machine the app's start (the example data, the 3D view) can take minutes.
        until(lambda: self.server.started or not self.thread.is_alive(), "the live server starting")
        assert self.server.started, "the live server's thread ended before it served"
        return self

    def stop(self) -> None:
        if self.server is not None:
            self.server.should_exit = True
            self.thread.join(timeout=15)
            self.server = None


NAOQI_29_LOGIN = RobotLogin("nao", "tb-test-password")  # the account of a virtual NAOqi 2.9 robot


@contextmanager
def virtual_pepper(*flags: str, naoqi: str = "2.5") -> Iterator[tuple[str, subprocess.Popen]]:
    """A virtual Pepper in its own process (as a robot is), up and answering; yields its URL and
    process. ``flags``: the command's options (``--refuse-compliance``, ``--body-type nao``);
    ``naoqi`` "2.9": on tcps:// with a self-signed certificate and the login NAOQI_29_LOGIN."""
    login = NAOQI_29_LOGIN if naoqi == "2.9" else None
    url = f"{'tcps' if login else 'tcp'}://127.0.0.1:{free_port()}"
    command = [sys.executable, "-m", "server.cli", "virtual-pepper", "--listen", url, "--naoqi", naoqi]
    command += ["--no-teacher", *flags]
    env = {**os.environ, ROBOT_PASSWORD_ENV: login.password} if login else None
    if login:
        command += ["--user", login.user]
    robot = subprocess.Popen(command, stdout=subprocess.DEVNULL, env=env)
    try:
        # It plans its demonstrations before it listens.
        connect_robot(url, attempts=40, login=login, insecure=True).close()
        yield url, robot
    finally:
        robot.kill()
        robot.wait(timeout=10)


def train_served_models(url: str) -> None:
    """A hand selector and a quick generator per arm (minimum-distance lookup), trained through the
    API of the live server at ``url``: what predict then serves."""
    from tests.api.test_jobs import wait_for
    from tests.waits import HANG_S

    with httpx.Client(base_url=url, timeout=HANG_S) as api:
        for params in ({"model": "svm"}, {"model": "mdc", "arm": "both", "rows": 200, "synthesise": 0.0}):
            job = api.post("/api/jobs", json={"kind": "train", "params": params}).json()
            assert wait_for(api, job["id"])["status"] == "succeeded"


def left_arm_before_the_cube(motion, hand) -> None:
    """The robot as the served models' plans expect it: the left arm stiff at rest, the cube on
    placement 20 and the head turned to see its mark."""
    from server.robot.kinematics import arm_joint_names, rest_posture

    motion.setStiffnesses("LArm", 1.0)
    motion.angleInterpolationWithSpeed(arm_joint_names("left"), rest_posture("left").tolist(), 1.0)  # blocks
    hand.placeCube(20)
    hand.turnHead(0.137, 0.397)


@contextmanager
def listener(answer: bytes | None):
    """A port on loopback that accepts and then says ``answer`` (garbage), or nothing (silent)."""
    sock = socket.create_server(("127.0.0.1", 0))
    held: list[socket.socket] = []

    def serve() -> None:
        with contextlib.suppress(OSError):
            while True:
                connection, _ = sock.accept()
                held.append(connection)
                if answer is not None:
                    connection.sendall(answer)

    threading.Thread(target=serve, daemon=True).start()
    try:
        yield sock.getsockname()[1]
    finally:
        sock.close()
        for connection in held:
            connection.close()
