"""The whole app in a background thread on real ports, for browser and bridge tests."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import uvicorn

from server.app import create_app
from server.config import Settings
from tests.api.factories import free_port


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
        config = uvicorn.Config(create_app(self.settings), host="127.0.0.1", port=self.port, log_level="warning")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.thread.start()
        deadline = time.time() + 60
        while not self.server.started and time.time() < deadline:
            time.sleep(0.1)
        return self

    def stop(self) -> None:
        if self.server is not None:
            self.server.should_exit = True
            self.thread.join(timeout=15)
            self.server = None
