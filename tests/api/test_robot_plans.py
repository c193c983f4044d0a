"""A plan on the robot names the models that made it, and runs only while they serve."""

from __future__ import annotations

import httpx
import pytest

from server.bridge import connect_robot
from tests.api.test_jobs import wait_for
from tests.live import LiveServer, left_arm_before_the_cube, train_served_models
from tests.waits import HANG_S, http, until

# Trains models: make test-fast leaves it out.
pytestmark = pytest.mark.trains


def test_a_plan_names_its_models_and_a_stale_one_is_refused(robot_url, tmp_path):
    server = LiveServer(tmp_path / "data", workers=1, view=False, example=True).start()
    session = connect_robot(robot_url)
    motion, hand = session.service("ALMotion"), session.service("VirtualPepperHand")
    url = server.url
    try:
        train_served_models(url)
        left_arm_before_the_cube(motion, hand)
        http.post(f"{url}/api/link", json={"url": robot_url}).raise_for_status()
        plan = http.post(f"{url}/api/link/predict").json()
        generator = http.get(f"{url}/api/models/{plan['generator_id']}").json()
        selector = http.get(f"{url}/api/models/{plan['selector_id']}").json()
        assert plan["generator_name"] == f"mdc #{generator['id']} (left)" and generator["arm"] == "left"
        assert plan["selector_name"] == f"svm #{selector['id']}"

        params = {"model": "mdc", "arm": "left", "rows": 200, "synthesise": 0.0}
        job = http.post(f"{url}/api/jobs", json={"kind": "train", "params": params}).json()
        with httpx.Client(base_url=url, timeout=HANG_S) as api:
            assert wait_for(api, job["id"])["status"] == "succeeded"
        newer = http.get(f"{url}/api/models", params={"kind": "mdc", "arm": "left"}).json()["data"][0]
        assert newer["id"] != generator["id"] and newer["serving"]
        refused = http.post(f"{url}/api/link/run", json={"plan_id": plan["id"], "confirm": True})
        answer = refused.json()
        assert refused.status_code == 409 and answer["code"] == "stale_plan", answer
        assert plan["generator_name"] in answer["detail"] and f"mdc #{newer['id']} (left)" in answer["detail"]
        assert http.get(f"{url}/api/link").json()["motion"] is False  # nothing moved

        # The newer model rejected, the plan's own serves again: the plan may run.
        http.patch(f"{url}/api/models/{newer['id']}", json={"decision": "rejected"}).raise_for_status()
        started = http.post(f"{url}/api/link/run", json={"plan_id": plan["id"], "confirm": True})
        assert started.json() == {"started": True}
        assert until(lambda: http.get(f"{url}/api/link").json()["last_run"], "the trial")["outcome"] == "completed"
    finally:
        http.delete(f"{url}/api/link")
        session.close()
        server.stop()
