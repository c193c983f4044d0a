"""The README's screenshots, taken from a fresh server with the example data and a short pipeline,
in the headless Chromium the browser tests use: ``python -m bench.screenshots [OUT_DIR]`` (default
``webui/screenshots``)."""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import httpx

from server.bridge import connect_robot
from tests.e2e.browser import browser_page
from tests.live import LiveServer, free_port, virtual_pepper

PIPELINE = {"kind": "pipeline", "params": {"rows": 3000, "epochs": 4, "off_grid": 4}}
CALIBRATE = {"kind": "calibrate", "params": {}}


def wait_for_job(base: str, job_id: int, timeout_s: float = 1800) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        job = httpx.get(f"{base}/api/jobs/{job_id}").json()
        if job["status"] in ("succeeded", "failed", "cancelled", "interrupted"):
            return job
        time.sleep(2)
    raise TimeoutError(f"job {job_id} still running after {timeout_s:.0f} s")


def show_robot_at_the_cube(base: str, robot_url: str) -> None:
    """The virtual Pepper connected, looking at the cube, a teaching session set and a plan made."""
    session = connect_robot(robot_url)
    hand = session.service("VirtualPepperHand")
    hand.placeCube(20)
    hand.turnHead(0.137, 0.397)
    session.close()
    httpx.post(f"{base}/api/link", json={"url": robot_url}, timeout=60).raise_for_status()
    teaching = {"arm": "left", "task": "grasp-cube", "tags": ["session-1"]}
    httpx.put(f"{base}/api/link/teaching", json=teaching).raise_for_status()
    httpx.post(f"{base}/api/link/predict", timeout=60).raise_for_status()


def take(out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as data, virtual_pepper() as (robot_url, _):
        server = LiveServer(Path(data), example=True, workers=1, viser_port=free_port()).start()
        base = server.url
        try:
            job = wait_for_job(base, httpx.post(f"{base}/api/jobs", json=PIPELINE).json()["id"])
            if job["status"] != "succeeded":
                raise RuntimeError(f"the pipeline {job['status']}: {job['message']}")
            calibration = wait_for_job(base, httpx.post(f"{base}/api/jobs", json=CALIBRATE).json()["id"])
            if calibration["status"] != "succeeded":
                raise RuntimeError(f"the calibration {calibration['status']}: {calibration['message']}")
            model = job["result"]["model_ids"][0]
            httpx.patch(f"{base}/api/models/{model}", json={"decision": "accepted", "decision_note": "smooth"})
            httpx.patch(f"{base}/api/demos/3", json={"status": "accepted", "tags": ["smooth"]}).raise_for_status()
            show_robot_at_the_cube(base, robot_url)
            shots = [
                ("demos", "#/demos?demo=3", "#detail h2"),
                ("targets", "#/targets", "svg.residual-map"),
                ("pipeline", "#/pipeline", "form.job"),
                ("jobs", f"#/jobs/{job['id']}", "#loss svg"),
                ("models", f"#/models/{model}", "img.figure"),
                ("camera", "#/camera", "#camera"),
                ("robot", "#/robot", "#sight-text:has-text('mark at')"),
                ("view3d", "#/3d", "#viewer"),
            ]
            written = []
            with browser_page(webgl=True) as page:
                for name, route, ready in shots:
                    page.goto(f"{base}/{route}")
                    page.locator(ready).first.wait_for(timeout=60_000)
                    if name != "robot":  # the Robot page polls the link: never idle
                        page.wait_for_load_state("networkidle")
                    else:
                        time.sleep(2)  # the joint plot fills in
                    if name == "view3d":
                        page.frame_locator("#viewer").locator("canvas").first.wait_for(timeout=60_000)
                        time.sleep(3)  # the robot's meshes load after the canvas
                    path = out / f"{name}.png"
                    page.screenshot(path=path, full_page=name == "models")
                    written.append(path)
                view = httpx.get(f"{base}/api/health").json()["viser_port"]
                page.goto(f"http://127.0.0.1:{view}/")
                page.locator("canvas").first.wait_for(timeout=60_000)
                time.sleep(3)
                page.screenshot(path=out / "viewer.png")
                written.append(out / "viewer.png")
            return written
        finally:
            server.stop()


if __name__ == "__main__":
    for path in take(Path(sys.argv[1]) if len(sys.argv) > 1 else Path("webui/screenshots")):
        print(path)
