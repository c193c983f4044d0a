import io
import time

import numpy as np
from PIL import Image

from tests.e2e.browser import browser_page


def test_the_viewer_shows_the_robot_in_a_real_browser(live_server, tmp_path):
    _, viser_port = live_server
    with browser_page(webgl=True) as page:
        page.goto(f"http://127.0.0.1:{viser_port}/")
        page.wait_for_selector("canvas", timeout=60_000)
        time.sleep(6)  # the scene streams in over the websocket, then renders in software
        shot = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)
    Image.fromarray(shot.astype(np.uint8)).save(tmp_path / "viewer.png")
    # Not blank: many distinct colours; the bench (wood brown) and the robot (its black tablet,
    # eyes and joints: the only near-black things in the scene) are in the middle of the view.
    assert len(np.unique(shot.reshape(-1, 3) // 16, axis=0)) > 30
    middle = shot[150:650, 300:900]
    wood = ((middle[..., 0] - middle[..., 2] > 40) & (middle[..., 0] > 150)).sum()
    dark = (middle.max(axis=2) < 70).sum()
    assert wood > 5000, wood
    assert dark > 300, dark
