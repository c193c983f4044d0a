"""What one client can cost the server, measured on a real server process from outside: many open
event streams, oversized and bomb-shaped uploads, long recordings, listings of huge demos."""

from __future__ import annotations

import asyncio
import io
import json
import os
import signal
import subprocess
import sys
import tempfile
import threading
import time
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np

from bench.api import _percentiles, _sweep
from tests.api.factories import png_declaring
from tests.live import free_port

SECRET = "hunter2-not-for-your-eyes"


@contextmanager
def server_process(data_dir: Path):
    port = free_port()
    env = {
        **os.environ,
        "TEACHBENCH_WORKERS": "0",
        "TEACHBENCH_VIEW": "false",
        "TEACHBENCH_EXAMPLE": "true",
        "BENCH_SECRET": SECRET,  # what a file that reads the server's environment would find
    }
    # One process: the memory and the responsiveness figures here are that process's.
    command = [sys.executable, "-m", "server.cli", "serve", "--processes", "1", "--data-dir", str(data_dir)]
    command += ["--port", str(port)]
    process = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    url = f"http://127.0.0.1:{port}"
    while True:
        try:
            httpx.get(f"{url}/api/health", timeout=1).raise_for_status()
            break
        except httpx.HTTPError:
            time.sleep(0.2)
    try:
        yield process, url
    finally:
        if process.poll() is None:
            process.kill()
        process.wait()


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return 0.0


def threads_and_fds(pid: int) -> tuple[int, int]:
    return len(os.listdir(f"/proc/{pid}/task")), len(os.listdir(f"/proc/{pid}/fd"))


@contextmanager
def sampling(sample, period_s: float):
    """Call ``sample()`` every ``period_s`` in a thread while the block runs."""
    stop = threading.Event()

    def run() -> None:
        while not stop.is_set():
            sample()
            time.sleep(period_s)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()


class PeakRss:
    """The largest resident size a process reaches, above where it began."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.base = self.peak = rss_mb(pid)

    def sample(self) -> None:
        self.peak = max(self.peak, rss_mb(self.pid))

    @property
    def increase_mb(self) -> float:
        return self.peak - self.base


class HealthProbe:
    """Latencies of /api/health, one call per sample."""

    def __init__(self, url: str, client: httpx.Client) -> None:
        self.url, self.client, self.times = url, client, []

    def sample(self) -> None:
        began = time.perf_counter()
        self.client.get(f"{self.url}/api/health")
        self.times.append(time.perf_counter() - began)


def event_streams(streams: int = 200, seconds: float = 60.0) -> list[tuple[str, str]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp, server_process(Path(tmp)) as (process, url):
        job = httpx.post(f"{url}/api/jobs", json={"kind": "train", "params": {"epochs": 3}}).json()  # stays queued
        before = threads_and_fds(process.pid)

        async def hold() -> tuple[int, int]:
            async with httpx.AsyncClient(timeout=120, limits=httpx.Limits(max_connections=streams + 10)) as client:
                opened = [client.stream("GET", f"{url}/api/jobs/{job['id']}/events") for _ in range(streams)]
                # Keep each line iterator: a dropped one is closed when collected, closing its stream.
                lines = [(await s.__aenter__()).aiter_lines() for s in opened]
                for line in lines:
                    await anext(line)
                probe = HealthProbe(url, httpx.Client(timeout=60))
                with sampling(probe.sample, 0.05):
                    other = [await client.get(f"{url}/api/demos", params={"limit": 50}) for _ in range(20)]
                    await asyncio.sleep(seconds)
                during = threads_and_fds(process.pid)
                rows.append(
                    (f"/api/health with {streams} event streams open for {seconds:g} s", _percentiles(probe.times))
                )
                rows.append(("other requests meanwhile", f"{sum(r.status_code == 200 for r in other)}/20 answered 200"))
                for s in opened:
                    await s.__aexit__(None, None, None)
                return during

        during = asyncio.run(hold())
        time.sleep(3)
        after = threads_and_fds(process.pid)
        rows.append(("threads / fds: before, with streams, after", f"{before} → {during} → {after}"))

        async def terminate() -> float:
            async with httpx.AsyncClient(timeout=120, limits=httpx.Limits(max_connections=streams + 10)) as client:
                opened = [client.stream("GET", f"{url}/api/jobs/{job['id']}/events") for _ in range(streams)]
                for s in opened:
                    await s.__aenter__()
                began = time.perf_counter()
                process.send_signal(signal.SIGTERM)
                await asyncio.to_thread(process.wait)
                return time.perf_counter() - began

        rows.append((f"SIGTERM with {streams} streams open: stopped after", f"{asyncio.run(terminate()):.1f} s"))
    return rows


def _npz(**arrays) -> bytes:
    out = io.BytesIO()
    np.savez_compressed(out, **arrays)
    return out.getvalue()


def _reaching_files() -> dict[str, tuple[str, Any, bytes]]:
    """Files that reach outside the upload or inflate past what they say (issue 23), made here."""
    import zipfile

    import h5py

    from server.core.records import DemoRecord
    from server.exchange.files import export_file
    from server.robot.kinematics import rest_posture
    from tests.exchange.test_hostile_files import edit_info, lerobot_zip, long_episode, mcap_with_chunk, robomimic_with

    def external(obs):
        obs.create_dataset("joint_pos", shape=(200, 5), dtype="<f8", external=[("/proc/self/environ", 0, 8000)])

    def linked(obs):
        obs["joint_pos"] = h5py.ExternalLink("/etc/hostname", "joint_pos")

    rest = np.tile(rest_posture("left"), (100, 1))
    rng = np.random.default_rng(0)
    # 25 NPZ files of 90,000 noisy samples, each under the upload limit: 2.25 M samples in one request.
    noisy = np.tile(rest_posture("left"), (90_000, 1)) + rng.uniform(-1e-3, 1e-3, (90_000, 5))
    one = zipfile.ZipFile(io.BytesIO(export_file("npz", [(DemoRecord("left", 50.0, noisy), {})])))
    npz_files = [(f"demo-{i}.npz", one.read(one.namelist()[0])) for i in range(25)]
    nested = io.BytesIO()
    with zipfile.ZipFile(nested, "w") as archive:
        archive.writestr("inner.csv", export_file("csv", [(DemoRecord("left", 50.0, rest), {})]))
    return {
        "HDF5 with external storage on /proc/self/environ": ("files", "evil.hdf5", robomimic_with(external)),
        "HDF5 with an external link": ("files", "link.hdf5", robomimic_with(linked)),
        "25 NPZ files in one request, 2.25 M samples": ("files", npz_files, b"".join(d for _, d in npz_files)),
        "zip inside a zip named inner.csv": ("files", "outer.zip", nested.getvalue()),
        "LeRobot zip, one 100,000-frame episode": ("files", "long.zip", lerobot_zip(long_episode)),
        "LeRobot zip, fps 1e9": ("files", "fps.zip", lerobot_zip(edit_info(fps=1e9))),
        "MCAP chunk declaring 1 TiB, no index": ("files", "huge.mcap", mcap_with_chunk(2**40, b"x")),
        "MCAP chunk inflating 10,000× past its size": ("files", "liar.mcap", mcap_with_chunk(1000, bytes(10**7))),
    }


def hostile_uploads() -> list[tuple[str, str]]:
    scalars = {"arm": np.array("left"), "rate_hz": np.array(50.0)}
    attacks = {
        **_reaching_files(),
        "NPZ inflating to 2.16 GB": ("files", "bomb.npz", _npz(samples=np.zeros((54_000_000, 5)), **scalars)),
        "NPZ of 10 M samples": ("files", "long.npz", _npz(samples=np.zeros((10_000_000, 5)), **scalars)),
        "JSON demo of 120 MB": (
            "json",
            "",
            b'{"arm": "left", "samples": [' + b"[0.1,0.2,0.3,0.4,0.5]," * 5_000_000 + b"[0,0,0,0,0]]}",
        ),
        "PNG declaring 20000×20000": ("image", "big.png", png_declaring(20_000, 20_000)),
    }
    rows = []
    with (
        tempfile.TemporaryDirectory() as tmp,
        server_process(Path(tmp)) as (process, url),
        httpx.Client(timeout=300) as client,
    ):
        count = client.get(f"{url}/api/demos").json()["count"]
        before = rss_mb(process.pid)
        leaked = 0
        for name, (kind, filename, data) in attacks.items():
            memory, probe = PeakRss(process.pid), HealthProbe(url, httpx.Client(timeout=60))
            with sampling(memory.sample, 0.01), sampling(probe.sample, 0.05):
                began = time.perf_counter()
                if kind == "files":
                    named = filename if isinstance(filename, list) else [(filename, data)]
                    response = client.post(f"{url}/api/demos/import", files=[("files", f) for f in named])
                elif kind == "json":
                    response = client.post(
                        f"{url}/api/demos", content=data, headers={"content-type": "application/json"}
                    )
                else:
                    response = client.post(f"{url}/api/robot/detect", files={"image": (filename, data, "image/png")})
                took = time.perf_counter() - began
            leaked += SECRET in response.text
            detail = json.loads(response.text).get("detail", "")[:60]
            rows.append(
                (
                    f"{name} ({len(data) / 2**20:.1f} MB sent)",
                    f"{response.status_code} in {took:.2f} s, +{memory.increase_mb:.0f} MB, "
                    f"health max {1000 * max(probe.times or [0]):.0f} ms: {detail}",
                )
            )
        stored = client.get(f"{url}/api/demos").json()["count"] - count
        rows.append(
            (
                "after all of them",
                f"RSS {rss_mb(process.pid) - before:+.0f} MB, {stored} demos stored, {leaked} answers with the secret",
            )
        )
    return rows


def recording_and_listing(chunks: int = 3000) -> list[tuple[str, str]]:
    rows = []
    with (
        tempfile.TemporaryDirectory() as tmp,
        server_process(Path(tmp)) as (_, url),
        httpx.Client(base_url=url, timeout=60) as client,
    ):
        recording = client.post("/api/recordings", json={"arm": "left"}).json()["id"]
        samples = _sweep("left", 25).tolist()
        times = []
        for seq in range(chunks):
            began = time.perf_counter()
            client.post(
                f"/api/recordings/{recording}/samples", json={"seq": seq, "samples": samples}
            ).raise_for_status()
            times.append(time.perf_counter() - began)
        rows.append(("append chunks 1-100 (25 samples each)", _percentiles(times[:100])))
        rows.append((f"append chunks {chunks - 100}-{chunks}", _percentiles(times[-100:])))
        listing = []
        for _ in range(50):
            began = time.perf_counter()
            client.get("/api/recordings").raise_for_status()
            listing.append(time.perf_counter() - began)
        rows.append((f"list recordings (one open with {chunks} chunks)", _percentiles(listing)))
        client.post(f"/api/recordings/{recording}/finish").raise_for_status()  # a demo of 75,000 samples
        probe = HealthProbe(url, httpx.Client(timeout=60))  # is the event loop free meanwhile?
        with sampling(probe.sample, 0.05):
            big = client.post(
                "/api/demos/import",
                files=[
                    (
                        "files",
                        (
                            "big.npz",
                            _npz(
                                samples=_sweep("left", 900_000).astype(np.float32),
                                arm=np.array("left"),
                                rate_hz=np.array(500.0),
                            ),
                        ),
                    )
                ],
            ).json()
        rows.append(
            ("import of a 900,000-sample NPZ: slowest /api/health meanwhile", f"{1000 * max(probe.times):.0f} ms")
        )
        big_id = big["data"][0]["id"]
        for label, path, params in (
            ("list demos (page holding a 900,000-sample demo)", "/api/demos", {"sort": "-id", "limit": 50}),
            ("demo detail, 900,000 samples, max_points=2000", f"/api/demos/{big_id}", {"max_points": 2000}),
            ("demo detail, 900,000 samples, all of them", f"/api/demos/{big_id}", {}),
        ):
            times, probe = [], HealthProbe(url, httpx.Client(timeout=60))
            with sampling(probe.sample, 0.05):
                for _ in range(5 if not params.get("max_points") and "limit" not in params else 30):
                    began = time.perf_counter()
                    client.get(path, params=params).raise_for_status()
                    times.append(time.perf_counter() - began)
            rows.append(
                (label, f"{_percentiles(times)}; slowest /api/health meanwhile {1000 * max(probe.times):.0f} ms")
            )
    return rows


def races(rounds: int = 100) -> list[tuple[str, str]]:
    """The races of issue 23, each ``rounds`` times against a server process: what was
    acknowledged and then lost, and how many answers were 5xx."""
    from concurrent.futures import ThreadPoolExecutor
    from functools import partial
    from threading import Barrier

    def together(*calls):
        start = Barrier(len(calls))
        with ThreadPoolExecutor(len(calls)) as pool:
            return list(pool.map(lambda call: (start.wait(), call())[1], calls))

    def fivexx(*answers) -> int:
        return sum(a.status_code >= 500 for a in answers)

    samples = _sweep("left", 50).tolist()
    demo_body = {"arm": "left", "rate_hz": 50, "samples": samples}
    rows = []
    with (
        tempfile.TemporaryDirectory() as tmp,
        server_process(Path(tmp)) as (_, url),
        httpx.Client(base_url=url, timeout=60, limits=httpx.Limits(max_connections=32)) as client,
    ):
        lost = errors = 0
        for _ in range(rounds):
            chunks = f"/api/recordings/{client.post('/api/recordings', json={'arm': 'left'}).json()['id']}"
            client.post(f"{chunks}/samples", json={"seq": 0, "samples": samples[:25]})
            append, finish = together(
                partial(client.post, f"{chunks}/samples", json={"seq": 1, "samples": samples[25:]}),
                partial(client.post, f"{chunks}/finish"),
            )
            errors += fivexx(append, finish)
            kept = client.get(f"/api/demos/{finish.json()['id']}").json()["sample_count"]
            lost += append.status_code == 200 and kept != 50
        rows.append((f"finish racing an append, {rounds} rounds", f"{lost} acknowledged chunks lost, {errors} × 5xx"))

        wrong = errors = 0
        for _ in range(rounds):
            chunks = f"/api/recordings/{client.post('/api/recordings', json={'arm': 'left'}).json()['id']}"
            answers = together(*[partial(client.post, f"{chunks}/samples", json={"seq": 0, "samples": samples})] * 4)
            errors += fivexx(*answers)
            wrong += client.get(chunks).json()["samples"] != 50
        rows.append((f"one chunk sent 4× at once, {rounds} rounds", f"{wrong} stored other than once, {errors} × 5xx"))

        demo = f"/api/demos/{client.post('/api/demos', json=demo_body).json()['id']}"
        lost = errors = 0
        for r in range(rounds):
            tags = [f"r{r}-{i}" for i in range(20)]
            bulk = [{"ids": [int(demo.rsplit("/", 1)[1])], "add_tags": [t]} for t in tags]
            answers = together(*[partial(client.post, "/api/demos/bulk", json=b) for b in bulk])
            errors += fivexx(*answers)
            stored = set(client.get(demo).json()["tags"])
            lost += sum(a.status_code == 200 and t not in stored for a, t in zip(answers, tags, strict=True))
            client.patch(demo, json={"tags": []})
        rows.append((f"20 bulk tag additions at once, {rounds} rounds", f"{lost} acknowledged lost, {errors} × 5xx"))

        rounds_off = errors = 0
        for r in range(rounds):
            match = {"If-Match": client.get(demo).headers["etag"]}
            answers = together(
                *[partial(client.patch, demo, json={"notes": f"{r}-{i}"}, headers=match) for i in range(20)]
            )
            errors += fivexx(*answers)
            rounds_off += sum(a.status_code == 200 for a in answers) != 1
        rows.append(
            (f"20 PATCHes on one ETag at once, {rounds} rounds", f"{rounds_off} without one winner, {errors} × 5xx")
        )

        errors = 0
        for _ in range(rounds):
            kept, doomed = (client.post("/api/demos", json=demo_body).json()["id"] for _ in range(2))
            bulk, deleted = together(
                partial(client.post, "/api/demos/bulk", json={"ids": [kept, doomed], "add_tags": ["x"]}),
                partial(client.delete, f"/api/demos/{doomed}"),
            )
            errors += fivexx(bulk, deleted)
        rows.append((f"bulk tag racing a delete, {rounds} rounds", f"{errors} × 5xx"))
    return rows
