"""The README's screenshots, taken from a fresh server with the example data and a short pipeline,
in the headless Chromium the browser tests use: ``python -m bench.screenshots [OUT_DIR]`` (default
``webui/screenshots``)."""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import httpx

from tests.e2e.browser import browser_page
from tests.live import LiveServer, free_port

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


def take(out: Path) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as data:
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
            shots = [
                ("demos", "#/demos?demo=3", "#detail h2"),
                ("targets", "#/targets", "svg.residual-map"),
                ("pipeline", "#/pipeline", "form.job"),
                ("jobs", f"#/jobs/{job['id']}", "#loss svg"),
                ("models", f"#/models/{model}", "img.figure"),
                ("camera", "#/camera", "#camera"),
                ("view3d", "#/3d", "#viewer"),
            ]
            written = []
            with browser_page(webgl=True) as page:
                for name, route, ready in shots:
                    page.goto(f"{base}/{route}")
                    page.locator(ready).first.wait_for(timeout=60_000)
                    page.wait_for_load_state("networkidle")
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
