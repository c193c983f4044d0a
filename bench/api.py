"""HTTP API benchmarks on a live server: predict and list latency, bulk import, many recorders."""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

from server.bridge import CHUNK_SAMPLES, RATE_HZ, ChunkOutbox
from server.core.records import DemoRecord, demo_to_csv
from server.robot.kinematics import rest_posture
from storage.models import Demo as DemoRow
from tests.live import LiveServer


def _percentiles(seconds: list[float]) -> str:
    ms = 1000 * np.array(seconds)
    return f"p50 {np.percentile(ms, 50):.1f} ms, p99 {np.percentile(ms, 99):.1f} ms ({len(ms)} calls)"


def _wait(client: httpx.Client, job_id: int) -> None:
    while client.get(f"/api/jobs/{job_id}").json()["status"] not in ("succeeded", "failed"):
        time.sleep(0.3)


def _sweep(arm: str, samples: int) -> np.ndarray:
    start = rest_posture(arm)
    return np.linspace(start, start + np.array([-0.4, 0.2, 0.1, 0.1, 0.2]) * (1 if arm == "left" else -1), samples)


def api_figures() -> list[tuple[str, str]]:
    rows: list[tuple[str, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        server = LiveServer(Path(tmp), example=True, workers=1, view=False).start()
        client = httpx.Client(base_url=server.url, timeout=60)
        try:
            for params in ({"rows": 600, "epochs": 1, "input_mode": "pixel"}, {"model": "svm"}):
                _wait(client, client.post("/api/jobs", json={"kind": "train", "params": params}).json()["id"])
            body = _observed_request(client)
            times = []
            for _ in range(1000):
                began = time.perf_counter()
                client.post("/api/predict", json=body).raise_for_status()
                times.append(time.perf_counter() - began)
            rows.append(("predict (SVM + GRU + safety filter) over HTTP", _percentiles(times)))

            with server.app.state.sessions() as session:
                for i in range(10_000 - 96):
                    demo = DemoRow(arm="left" if i % 2 else "right", rate_hz=50.0, source="upload", task="grasp-cube")
                    demo.array = _sweep(demo.arm, 150)
                    session.add(demo)
                session.commit()
            times = []
            for i in range(300):
                began = time.perf_counter()
                client.get("/api/demos", params={"arm": "left", "sort": "-id", "offset": (i * 50) % 4000, "limit": 50})
                times.append(time.perf_counter() - began)
            rows.append(("list demos (10,000 rows; filter, sort, page of 50)", _percentiles(times)))

            files = [
                # lengths differ so that no file repeats another's motion (that would be refused)
                (
                    "files",
                    (f"d{i}.csv", demo_to_csv(DemoRecord("left", 50.0, _sweep("left", 150 + i % 100))), "text/csv"),
                )
                for i in range(1000)
            ]
            began = time.perf_counter()
            for batch in range(0, 1000, 100):
                # 100 lengths of one sweep: a motion repeats every 100 files, and is kept each time.
                imported = client.post(
                    "/api/demos/import", files=files[batch : batch + 100], params={"allow_duplicates": "true"}
                )
                imported.raise_for_status()
            rows.append(
                (
                    "import 1,000 demo files (CSV, 150–249 samples each, 10 requests)",
                    f"{time.perf_counter() - began:.1f} s",
                )
            )
            rows.append(("sustained recording, 10 robots at 50 Hz for 20 s", _recorders(client, Path(tmp), 10, 20.0)))
            rows.append(("cancel a running thesis-size training job: until cancelled", _cancel_latency(client)))
        finally:
            client.close()
            server.stop()
    return rows


def _cancel_latency(client: httpx.Client) -> str:
    job = client.post("/api/jobs", json={"kind": "train", "params": {"epochs": 60, "patience": 60}}).json()
    while client.get(f"/api/jobs/{job['id']}").json()["status"] != "running":
        time.sleep(0.05)
    time.sleep(2.0)  # inside the first epoch
    began = time.perf_counter()
    client.post(f"/api/jobs/{job['id']}/cancel")
    while client.get(f"/api/jobs/{job['id']}").json()["status"] != "cancelled":
        time.sleep(0.05)
    return f"{time.perf_counter() - began:.2f} s"


def _observed_request(client: httpx.Client) -> dict:
    """A predict request from a real render: the cube at placement 20 seen by the mouth camera."""
    pitch, yaw = 0.137, 0.397
    image = client.get("/api/robot/camera.png", params={"head_pitch": pitch, "head_yaw": yaw, "placement": 20})
    mark = client.post("/api/robot/detect", files={"image": ("r.png", image.content, "image/png")}).json()
    arms = {f"{arm}_joints": rest_posture(arm).tolist() for arm in ("left", "right")}
    return {"cx": mark["cx"], "cy": mark["cy"], "head_pitch": pitch, "head_yaw": yaw, **arms}


def _recorders(client: httpx.Client, tmp: Path, robots: int, seconds: float) -> str:
    """Each robot samples at 50 Hz and sends chunks through the bridge's outbox; count losses."""
    sent, recordings = [0] * robots, []

    def robot(index: int) -> None:
        http = httpx.Client(base_url=str(client.base_url), timeout=10)
        recording = http.post("/api/recordings", json={"arm": "left", "rate_hz": RATE_HZ}).json()["id"]
        recordings.append(recording)

        def post(recording_id: int, seq: int, samples: list, times: list | None) -> None:
            chunk = {"seq": seq, "samples": samples, "times": times}
            http.post(f"/api/recordings/{recording_id}/samples", json=chunk).raise_for_status()

        outbox = ChunkOutbox(tmp / f"outbox{index}", post)
        path = _sweep("left", int(seconds * RATE_HZ))
        next_tick = began = time.monotonic()
        chunk, times, seq = [], [], 0
        for sample in path:
            chunk.append(sample.tolist())
            times.append(next_tick - began)  # seconds from the start on the sampling clock, as the bridge stamps
            sent[index] += 1
            if len(chunk) == CHUNK_SAMPLES:
                outbox.put(recording, seq, chunk, times)
                chunk, times, seq = [], [], seq + 1
            next_tick += 1 / RATE_HZ
            time.sleep(max(0.0, next_tick - time.monotonic()))
        if chunk:
            outbox.put(recording, seq, chunk, times)
        outbox.flush(60)
        outbox.close()
        http.close()

    threads = [threading.Thread(target=robot, args=(i,)) for i in range(robots)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    stored = sum(client.post(f"/api/recordings/{r}/finish").json()["sample_count"] for r in recordings)
    return f"{sum(sent):,} samples sent, {sum(sent) - stored} lost"
