"""A lab's worth of clients: ``python -m bench.load`` (``make bench-load``).

Starts ``teachbench serve`` on a temporary data dir (the example data: 137 demos; a hand selector
and a GRU trained through the API with the web UI's defaults, so predict serves what a lab would),
then runs N clients for S seconds, each looping without think time over the mix a lab's browsers
make: list demos 25 %, get one demo 25 %, predict 20 %, label PATCH 15 %, health 15 %. Prints
requests/s and p50/p95/p99 per route, the errors, and the CPU the load generator and the server
each used (they share this machine).

Then predict alone from one client, and the 3D view's replay rate while the load runs: a viser
client (the browser's protocol over a websocket) ticks Play and counts the robot's updates.

``--versus CHECKOUT --data-dir DIR`` compares this version with another checkout's (``git worktree
add /tmp/before <commit>``): both serve copies of DIR, loaded in turn, blocks of seconds each.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import random
import resource
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import urlencode

import httpx
import numpy as np
import orjson

from server.robot.kinematics import arm_limits, rest_posture

MIX = (("list demos", 25), ("get demo", 25), ("predict", 20), ("PATCH labels", 15), ("health", 15))
DEMOS = 137  # the data dir the issue was measured on: the example's 96 and more
REQUEST_TIMEOUT_S = 30.0  # an answer later than this counts as an error
# What a lab serves: the web UI's defaults (the teachbench preset, 30,000 rows, 12 epochs; some two
# minutes here). A model trained for a couple of epochs leaves its final posture centimetres off
# the mark, and predict's refinement then takes twice the IK iterations a served model needs.
TRAINING = ({"model": "svm"}, {"model": "gru", "arm": "both"})


def reference_ms(runs: int = 5) -> float:
    """The median time (ms) of a fixed single-core workload, Python bytecode as a request's is: a
    rough gauge of the machine's speed when a run was made. This VM's speed moves two- to
    fourfold within minutes (the same code gave 361 and 1,368 requests/s half an hour apart); a
    gauge taken idle on one core does not see how busy the other core's host is."""
    times = []
    for _ in range(runs):
        began = time.perf_counter()
        total = 0
        for i in range(300_000):
            total += i * i
        times.append(time.perf_counter() - began)
    return 1000 * float(np.median(times))


def free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class Server:
    """``teachbench serve`` in its own process (as a user runs it), on a temporary data dir."""

    data_dir: Path
    checkout: Path | None = None  # serve this checkout's code (its server/ and storage/) instead of this one's
    port: int = field(default_factory=free_port)
    view_port: int = field(default_factory=free_port)
    process: subprocess.Popen | None = None
    log: Any = None

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}"

    def start(self) -> Server:
        env = {**os.environ, "TEACHBENCH_VISER_PORT": str(self.view_port)}
        if self.checkout is not None:
            env["PYTHONPATH"] = str(self.checkout.resolve())
        command = [sys.executable, "-m", "server.cli", "serve", "--example"]
        command += ["--data-dir", str(self.data_dir.resolve()), "--port", str(self.port)]
        self.data_dir.mkdir(parents=True, exist_ok=True)
        self.log = open(self.data_dir / "server.log", "wb")  # noqa: SIM115 (open while the server runs)
        self.process = subprocess.Popen(command, env=env, cwd=self.checkout, stdout=self.log, stderr=subprocess.STDOUT)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            if self.process.poll() is not None:
                raise RuntimeError(f"the server exited: {(self.data_dir / 'server.log').read_text()[-2000:]}")
            try:
                if httpx.get(f"{self.url}/api/health", timeout=2).status_code == 200:
                    return self
            except httpx.TransportError:
                pass
            time.sleep(0.3)
        raise RuntimeError("the server did not answer within 120 s")

    def cpu_seconds(self) -> float:
        """User + system CPU of the server and every process under it (uvicorn workers, job workers)."""
        assert self.process is not None
        return sum(_process_cpu(pid) for pid in _tree(self.process.pid))

    def api_pids(self) -> list[int]:
        """The processes answering the API: the primary and the API processes beside it (not the job workers)."""
        assert self.process is not None
        return [self.process.pid] + [
            pid for pid in _tree(self.process.pid) if b"server.processes" in Path(f"/proc/{pid}/cmdline").read_bytes()
        ]

    def stop(self) -> None:
        if self.process is not None:
            self.process.terminate()
            try:
                self.process.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.process.kill()
            self.log.close()


def _tree(pid: int) -> list[int]:
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                parent = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, IndexError):
                continue
            children.setdefault(parent, []).append(int(entry.name))
    out, todo = [], [pid]
    while todo:
        current = todo.pop()
        out.append(current)
        todo += children.get(current, [])
    return out


def _process_cpu(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def prepare(url: str) -> dict:
    """Train what predict serves (through the API, as a user would) and gather the requests'
    ingredients: the demo ids and real camera sightings of the targets."""
    with httpx.Client(base_url=url, timeout=600) as api:
        trained = api.get("/api/models").json()["count"] > 0  # a data dir given again keeps its models
        for params in () if trained else TRAINING:
            job = api.post("/api/jobs", json={"kind": "train", "params": params}).json()
            while (status := api.get(f"/api/jobs/{job['id']}").json()["status"]) not in ("succeeded", "failed"):
                time.sleep(0.5)
            if status != "succeeded":
                raise RuntimeError(f"training {params} failed")
        demos = api.get("/api/demos", params={"limit": 500}).json()["data"]
        for i, demo in enumerate(demos[: max(0, DEMOS - len(demos))]):  # more demos, as a lab's are: varied copies
            detail = api.get(f"/api/demos/{demo['id']}").json()
            lower, upper = arm_limits(demo["arm"])
            samples = np.clip(np.array(detail["samples"]) + 0.001 * (i + 1), lower, upper).tolist()
            body = {"arm": demo["arm"], "rate_hz": demo["rate_hz"], "samples": samples, "source": "upload"}
            api.post("/api/demos", json=body).raise_for_status()
        demos = api.get("/api/demos", params={"limit": 500}).json()["data"]
        targets = api.get("/api/targets", params={"limit": 500}).json()["data"]
    rest = {f"{arm}_joints": rest_posture(arm).tolist() for arm in ("left", "right")}  # type: ignore[arg-type]
    sightings = [
        {"cx": o["cx"], "cy": o["cy"], "head_pitch": o["head_pitch"], "head_yaw": o["head_yaw"], **rest}
        for t in targets
        for o in t["observations"]
        if o["detected"]
    ]
    return {"demo_ids": [d["id"] for d in demos], "sightings": sightings}


class Connection:
    """One keep-alive HTTP/1.1 connection, spoken by hand: the load generator shares the server's
    two cores, so it must cost as little CPU per request as it can."""

    def __init__(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self.reader: asyncio.StreamReader | None = None
        self.writer: asyncio.StreamWriter | None = None

    async def request(self, method: str, target: str, body: bytes | None = None) -> tuple[int, bytes]:
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        head = f"{method} {target} HTTP/1.1\r\nHost: {self.host}:{self.port}\r\n"
        if body is not None:
            head += f"Content-Type: application/json\r\nContent-Length: {len(body)}\r\n"
        self.writer.write(head.encode() + b"\r\n" + (body or b""))
        assert self.reader is not None
        status_line = await self.reader.readline()
        if not status_line:
            raise ConnectionError("the server closed the connection")
        status = int(status_line.split()[1])
        length, chunked = 0, False
        while (line := await self.reader.readline()) not in (b"\r\n", b""):
            name, _, value = line.partition(b":")
            name = name.strip().lower()
            if name == b"content-length":
                length = int(value)
            elif name == b"transfer-encoding" and b"chunked" in value.lower():
                chunked = True
        if not chunked:
            return status, await self.reader.readexactly(length)
        parts = []
        while (size := int((await self.reader.readline()).strip(), 16)) > 0:
            parts.append(await self.reader.readexactly(size))
            await self.reader.readline()
        await self.reader.readline()
        return status, b"".join(parts)

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


def make_request(route: str, rng: random.Random, inputs: dict, serial: int) -> tuple[str, str, bytes | None]:
    demo_id = rng.choice(inputs["demo_ids"])
    if route == "list demos":
        query = {"limit": 25, "offset": rng.randrange(0, 100), "sort": rng.choice(["id", "-created_at", "arm"])}
        if rng.random() < 0.5:
            query["arm"] = rng.choice(["left", "right"])
        return "GET", "/api/demos?" + urlencode(query), None
    if route == "get demo":
        return "GET", f"/api/demos/{demo_id}", None
    if route == "predict":
        return "POST", "/api/predict", orjson.dumps(rng.choice(inputs["sightings"]))
    if route == "PATCH labels":
        return "PATCH", f"/api/demos/{demo_id}", orjson.dumps({"notes": f"checked under load ({serial})"})
    return "GET", "/api/health", None


async def run_clients(
    url: str, inputs: dict, clients: int, seconds: float, routes=MIX, calls: int | None = None
) -> dict[str, dict[str, list]]:
    """``clients`` connections looping over ``routes`` for ``seconds`` (or until ``calls`` were
    made); per route the latencies (s) and the failures (status or error)."""
    host, port = url.removeprefix("http://").split(":")
    names, weights = [r for r, _ in routes], [w for _, w in routes]
    latencies: dict[str, list[float]] = {name: [] for name in names}
    failures: dict[str, list[str]] = {name: [] for name in names}
    deadline = time.perf_counter() + seconds

    async def client(index: int) -> None:
        rng = random.Random(index)
        connection = Connection(host, int(port))
        serial = 0
        try:
            while time.perf_counter() < deadline and (calls is None or sum(map(len, latencies.values())) < calls):
                route = rng.choices(names, weights)[0]
                method, target, body = make_request(route, rng, inputs, serial := serial + 1)
                began = time.perf_counter()
                try:
                    status, _ = await asyncio.wait_for(connection.request(method, target, body), REQUEST_TIMEOUT_S)
                except (OSError, ConnectionError, asyncio.IncompleteReadError, ValueError, TimeoutError) as error:
                    failures[route].append(type(error).__name__)
                    connection.close()
                    connection = Connection(host, int(port))
                    continue
                latencies[route].append(time.perf_counter() - began)
                if status >= 400:
                    failures[route].append(str(status))
        finally:
            connection.close()

    await asyncio.gather(*(client(i) for i in range(clients)))
    return {"latencies": latencies, "failures": failures}


def load_table(result: dict, seconds: float) -> list[tuple[str, str]]:
    rows = []
    total = 0
    for route, times in result["latencies"].items():
        total += len(times)
        failed = len(result["failures"][route])
        if not times:
            rows.append((route, f"no answers, {failed} failures"))
            continue
        ms = 1000 * np.array(times)
        p50, p95, p99 = np.percentile(ms, [50, 95, 99])
        rows.append(
            (route, f"n {len(ms):6d}   p50 {p50:6.1f} ms   p95 {p95:6.1f} ms   p99 {p99:6.1f} ms   errors {failed}")
        )
    errors = sum(len(f) for f in result["failures"].values())
    rows.append(("all", f"{total} requests in {seconds:.0f} s: {total / seconds:.0f} requests/s, {errors} errors"))
    return rows


def view_replay_rate(view_port: int, url: str, demo_id: int, seconds: float) -> float:
    """Updates of the replayed robot per second, as a browser's viser client receives them: show
    a demo through the API, tick Play in the view's panel, count the frames that move the robot."""
    import msgspec
    import viser
    import websockets.sync.client
    import zstandard

    httpx.post(f"{url}/api/view/show", json={"what": "demo", "id": demo_id}, timeout=60).raise_for_status()
    decompress = zstandard.ZstdDecompressor()

    def messages(raw: bytes) -> list[dict]:
        size, compressed = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16], "little")
        inner = decompress.decompress(raw[16 : 16 + compressed], max_output_size=size)
        return msgspec.msgpack.decode(inner)["messages"]

    subprotocol = f"viser-v{viser.__version__}"
    with websockets.sync.client.connect(
        f"ws://127.0.0.1:{view_port}",
        subprotocols=[subprotocol],
        max_size=None,
        open_timeout=30,  # type: ignore[list-item]
    ) as socket:
        # A browser's viser client says where its camera is first; the view takes GUI input after that.
        camera = {"wxyz": (1.0, 0.0, 0.0, 0.0), "position": (1.0, 0.0, 0.5), "fov": 1.0, "near": 0.01, "far": 100.0}
        camera |= {"image_height": 480, "image_width": 640, "look_at": (0.0, 0.0, 0.0), "up_direction": (0, 0, 1.0)}
        socket.send(msgspec.msgpack.encode({"type": "ViewerCameraMessage", **camera}))
        play = None
        settle = time.monotonic() + 30
        while play is None and time.monotonic() < settle:
            for message in messages(socket.recv(timeout=30)):  # type: ignore[arg-type]
                if message["type"] == "GuiCheckboxMessage" and message["props"].get("label") == "Play":
                    play = message["uuid"]
        if play is None:
            raise RuntimeError("the view's panel has no Play box")
        update = {"type": "GuiUpdateMessage", "uuid": play, "updates": {"value": True}}
        socket.send(msgspec.msgpack.encode(update))
        frames, began = 0, None
        end = time.monotonic() + seconds + 2
        while time.monotonic() < end:
            try:
                raw = socket.recv(timeout=1)
            except TimeoutError:
                continue
            moved = any(m["type"] == "SetOrientationMessage" for m in messages(raw))  # type: ignore[arg-type]
            if moved:
                if began is None:
                    began = time.monotonic()
                    end = began + seconds
                frames += 1
        return frames / seconds if began is not None else 0.0


def compare(checkout: Path, data_dir: Path, clients: int, rounds: int, seconds: float) -> None:
    """This version against ``checkout``'s, each serving its own copy of ``data_dir`` (trained
    once, here), both up at once and loaded in turn: ``rounds`` blocks of the mix each, the order
    alternating, then 200 predicts alone. This VM's speed drifts within minutes, so only blocks
    run seconds apart compare; the medians of the per-round ratios say which version is faster."""
    import shutil
    import statistics

    import uvloop

    with tempfile.TemporaryDirectory() as tmp:
        first = Server(data_dir).start()  # trains the models once, if they are not there yet
        try:
            prepare(first.url)
        finally:
            first.stop()
        servers = {}
        for name, tree in (("this", None), ("versus", checkout)):
            copy = Path(tmp) / name
            shutil.copytree(data_dir, copy, ignore=shutil.ignore_patterns("*.lock", "server.log"))
            servers[name] = Server(copy, checkout=tree).start()
        try:
            inputs = {name: prepare(server.url) for name, server in servers.items()}
            results: dict[str, list[tuple[float, float, float, int]]] = {name: [] for name in servers}
            for turn in range(rounds):
                for name in ("this", "versus") if turn % 2 == 0 else ("versus", "this"):
                    url = servers[name].url
                    mix = uvloop.run(run_clients(url, inputs[name], clients, seconds))
                    alone = uvloop.run(run_clients(url, inputs[name], 1, 60, (("predict", 1),), 200))
                    answered = sum(map(len, mix["latencies"].values()))
                    worst_p99 = max(np.percentile(times, 99) for times in mix["latencies"].values() if times)
                    errors = sum(map(len, mix["failures"].values()))
                    predict_p50 = float(np.percentile(alone["latencies"]["predict"], 50))
                    results[name].append((answered / seconds, 1000 * worst_p99, 1000 * predict_p50, errors))
                this, versus = results["this"][-1], results["versus"][-1]
                print(
                    f"round {turn + 1}: this {this[0]:.0f} req/s (worst p99 {this[1]:.0f} ms, predict alone p50 "
                    f"{this[2]:.1f} ms), versus {versus[0]:.0f} req/s ({versus[1]:.0f} ms, {versus[2]:.1f} ms)",
                    flush=True,
                )
        finally:
            for server in servers.values():
                server.stop()
    for index, what in ((0, "requests/s"), (1, "worst route's p99 (ms)"), (2, "predict alone p50 (ms)")):
        ratios = [a[index] / b[index] for a, b in zip(results["this"], results["versus"], strict=True)]
        medians = [statistics.median(r[index] for r in results[name]) for name in ("this", "versus")]
        print(
            f"{what}: median this {medians[0]:.1f}, versus {medians[1]:.1f}; this/versus per round: median "
            f"{statistics.median(ratios):.3f} (from {min(ratios):.3f} to {max(ratios):.3f})"
        )
    print(f"errors: this {sum(r[3] for r in results['this'])}, versus {sum(r[3] for r in results['versus'])}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--predict-calls", type=int, default=1000)
    parser.add_argument("--data-dir", type=Path, help="serve this data dir (kept) instead of a temporary one")
    parser.add_argument("--no-view", action="store_true", help="skip the 3D view's replay check")
    parser.add_argument(
        "--profile",
        help="record each API process under the load with py-spy (GIL holder only): PROFILE.<pid>, collapsed stacks",
    )
    parser.add_argument(
        "--versus",
        type=Path,
        help="compare with the server of this other checkout (a git worktree of another commit) instead",
    )
    parser.add_argument("--rounds", type=int, default=12, help="with --versus: blocks of the mix per version")
    parser.add_argument("--block-seconds", type=float, default=8.0, help="with --versus: each block's length")
    args = parser.parse_args()
    if args.versus is not None:
        if args.data_dir is None:
            parser.error("--versus needs --data-dir (trained once there, then copied for each version)")
        compare(args.versus, args.data_dir, args.clients, args.rounds, args.block_seconds)
        return
    import uvloop

    with tempfile.TemporaryDirectory() as tmp:
        server = Server(args.data_dir or Path(tmp)).start()
        try:
            print(f"cores: {os.cpu_count()}; server {server.url}, preparing (training the served models)", flush=True)
            inputs = prepare(server.url)
            print(f"{len(inputs['demo_ids'])} demos, {len(inputs['sightings'])} camera sightings", flush=True)

            speed_before = reference_ms()
            alone = uvloop.run(run_clients(server.url, inputs, 1, 600, (("predict", 1),), args.predict_calls))
            ms = 1000 * np.array(alone["latencies"]["predict"])
            print(
                f"\npredict alone, 1 client: p50 {np.percentile(ms, 50):.1f} ms, p99 {np.percentile(ms, 99):.1f} ms "
                f"({len(ms)} calls, {len(alone['failures']['predict'])} errors)"
            )

            replay: dict[str, float] = {}
            if not args.no_view:
                import threading

                def watch() -> None:
                    replay["rate"] = view_replay_rate(
                        server.view_port, server.url, inputs["demo_ids"][0], args.seconds - 6
                    )

                watcher = threading.Thread(target=watch)
            mine = resource.getrusage(resource.RUSAGE_SELF)
            theirs = server.cpu_seconds()
            began = time.perf_counter()
            if not args.no_view:
                watcher.start()
            profilers = [
                subprocess.Popen(
                    [
                        str(Path(sys.executable).with_name("py-spy")),  # the venv's, on PATH or not
                        "record",
                        "--pid",
                        str(pid),
                        "--gil",
                        "--rate",
                        "200",
                        "--duration",
                        str(int(args.seconds)),
                        "--format",
                        "raw",
                        "--output",
                        f"{args.profile}.{pid}",
                        "--nonblocking",
                    ],
                    stdout=subprocess.DEVNULL,
                )  # fmt: skip
                for pid in (server.api_pids() if args.profile else [])
            ]
            result = uvloop.run(run_clients(server.url, inputs, args.clients, args.seconds))
            wall = time.perf_counter() - began
            after = resource.getrusage(resource.RUSAGE_SELF)
            if not args.no_view:
                watcher.join()
            for profiler in profilers:
                profiler.wait()
            own = (after.ru_utime + after.ru_stime) - (mine.ru_utime + mine.ru_stime)
            served = server.cpu_seconds() - theirs
            print(f"\n{args.clients} clients × {args.seconds:.0f} s, the mix {', '.join(f'{r} {w} %' for r, w in MIX)}")
            width = max(len(r) for r, _ in MIX) + 2
            for route, figures in load_table(result, wall):
                print(f"  {route:<{width}} {figures}")
            print(
                f"  CPU over {wall:.1f} s: load generator {own / wall:.0%} of a core, server {served / wall:.0%} "
                f"(of {os.cpu_count() * 100} %)"
            )
            if replay:
                print(f"  3D view replay during the load: {replay['rate']:.1f} updates/s")
            print(
                f"\nthe machine's speed: a fixed single-core workload took {speed_before:.1f} ms before the runs "
                f"and {reference_ms():.1f} ms after them (idle; lower is faster)"
            )
        finally:
            server.stop()


if __name__ == "__main__":
    main()
