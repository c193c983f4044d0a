import io
import time

import numpy as np
from PIL import Image

from tests.e2e.browser import browser_page
from tests.waits import PAGE_S


def scene_features(shot: np.ndarray) -> tuple[int, int, int]:
    """Distinct colours, wood-brown pixels and near-black pixels in the middle of a screenshot."""
    middle = shot[150:650, 300:900]
    wood = ((middle[..., 0] - middle[..., 2] > 40) & (middle[..., 0] > 150)).sum()
    dark = (middle.max(axis=2) < 70).sum()
    return len(np.unique(shot.reshape(-1, 3) // 16, axis=0)), int(wood), int(dark)


def rendered(features: tuple[int, int, int]) -> bool:
    # Not blank: many distinct colours; the bench (wood brown) and the robot (its black tablet,
    # eyes and joints: the only near-black things in the scene) are in the middle of the view.
    colours, wood, dark = features
    return colours > 30 and wood > 5000 and dark > 300


def test_the_viewer_shows_the_robot_in_a_real_browser(live_server, tmp_path):
    _, viser_port = live_server
    with browser_page(webgl=True) as page:
        page.goto(f"http://127.0.0.1:{viser_port}/")
        page.wait_for_selector("canvas")
        # The scene streams in over the websocket, then renders in software: as slowly as this
        # machine does it, so look until it is there (PAGE_S only ends a failure).
        deadline = time.monotonic() + PAGE_S
        while True:
            shot = np.asarray(Image.open(io.BytesIO(page.screenshot())).convert("RGB")).astype(int)
            features = scene_features(shot)
            if rendered(features) or time.monotonic() > deadline:
                break
            time.sleep(1)
    Image.fromarray(shot.astype(np.uint8)).save(tmp_path / "viewer.png")
    assert rendered(features), features
