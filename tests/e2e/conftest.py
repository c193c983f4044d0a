import threading
import time

import pytest
import uvicorn

from server.app import create_app
from server.config import Settings
from tests.api.factories import free_port


@pytest.fixture
def live_server(tmp_path):
    """The whole app (example data, one worker, the 3D view) on free ports; yields its base URL."""
    port, viser_port = free_port(), free_port()
    settings = Settings(data_dir=tmp_path, example=True, workers=1, port=port, viser_port=viser_port)
    server = uvicorn.Server(uvicorn.Config(create_app(settings), host="127.0.0.1", port=port, log_level="warning"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    deadline = time.time() + 60
    while not server.started and time.time() < deadline:
        time.sleep(0.2)
    yield f"http://127.0.0.1:{port}", viser_port
    server.should_exit = True
    thread.join(timeout=15)
