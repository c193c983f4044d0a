import pytest
from playwright.sync_api import expect

from tests.live import LiveServer, free_port
from tests.waits import PAGE_S


@pytest.fixture
def live_server(tmp_path):
    """The whole app (example data, one worker, the 3D view) on free ports; yields its URL."""
    viser_port = free_port()
    # plain lighting: Chromium draws the 3D view in software here (see Settings.view_lighting)
    server = LiveServer(tmp_path, example=True, workers=1, viser_port=viser_port, view_lighting="plain").start()
    yield server.url, viser_port
    server.stop()


# A page on a busy 2-core machine (both cores taken by other work) can take seconds to answer; an
# expectation waits for the event it names, up to this long, and a fast machine waits no longer.
expect.set_options(timeout=PAGE_S * 1000)
