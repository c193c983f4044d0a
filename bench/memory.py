"""What one ``teachbench serve`` holds in memory, measured from outside: ``python -m bench memory``.

Starts ``teachbench serve`` as a user does (the example data; one API process per core, at most
4, so two on this machine, beside the primary and its job worker), trains what predict serves
through the API (``bench.load.prepare``), then reads every process's proportional set size (PSS:
shared pages divided among the processes sharing them, so the figures add up) from
``/proc/PID/smaps_rollup``: at rest (the worker that trained has made way for a fresh one, as
it does ``REST_AFTER_S`` after its last job) after the first 1,000 requests of the lab mix (50
clients, no think time; warm: every route has run and the served models are loaded), and again
after 10,000 more.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import uvloop

from bench.load import MIX, Server, _tree, prepare, run_clients
from server.jobs.runner import REST_AFTER_S

CLIENTS = 50
WARM_REQUESTS = 1_000
SOAK_REQUESTS = 10_000


def pss_mb(pid: int) -> float:
    """The process's proportional set size in MB (0 once it has exited)."""
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return 0.0


def roles(server: Server) -> dict[int, str]:
    """Every process of the server by what it does: the primary, the API processes, the job
    workers (and whatever they started), and multiprocessing's resource tracker."""
    assert server.process is not None
    api = server.api_pids()[1:]
    named = {server.process.pid: "primary"} | {pid: f"API process {i + 1}" for i, pid in enumerate(api)}
    for pid in _tree(server.process.pid):
        if pid not in named:
            tracker = b"resource_tracker" in Path(f"/proc/{pid}/cmdline").read_bytes()
            named[pid] = "multiprocessing's resource tracker" if tracker else "job worker"
    return named


def snapshot(server: Server) -> dict[str, float]:
    figures: dict[str, float] = {}
    for pid, role in roles(server).items():
        figures[role] = figures.get(role, 0.0) + pss_mb(pid)
    return figures


def wait_for_rest(server: Server) -> None:
    """Until the job worker that trained is gone and a fresh one stands in its place."""
    trained = {pid for pid, role in roles(server).items() if role == "job worker"}
    deadline = time.monotonic() + REST_AFTER_S + 120
    while time.monotonic() < deadline:
        workers = {pid for pid, role in roles(server).items() if role == "job worker"}
        if workers and not workers & trained:
            return
        time.sleep(1)
    raise RuntimeError(f"the job worker did not rest within {REST_AFTER_S + 120:.0f} s")


def soak(server: Server, inputs: dict, requests: int) -> tuple[int, int]:
    """``requests`` of the lab mix from ``CLIENTS`` connections; (answered, errors)."""
    result = uvloop.run(run_clients(server.url, inputs, CLIENTS, 3600, MIX, requests))
    return sum(map(len, result["latencies"].values())), sum(map(len, result["failures"].values()))


def memory_figures() -> list[tuple[str, str]]:
    with tempfile.TemporaryDirectory() as tmp:
        server = Server(Path(tmp) / "data").start()
        try:
            inputs = prepare(server.url)
            wait_for_rest(server)
            soak(server, inputs, WARM_REQUESTS)
            warm = snapshot(server)
            answered, errors = soak(server, inputs, SOAK_REQUESTS)
            after = snapshot(server)
        finally:
            server.stop()
    rows = []
    for role in sorted(warm | after, key=lambda name: (name != "primary", name)):
        before_mb, after_mb = warm.get(role, 0.0), after.get(role, 0.0)
        rows.append((f"{role} PSS", f"{before_mb:.0f} MB warm, {after_mb:.0f} MB after the soak"))
    total_warm, total_after = sum(warm.values()), sum(after.values())
    change = 100 * (total_after - total_warm) / total_warm
    rows.append(
        ("whole server PSS", f"{total_warm:.0f} MB warm, {total_after:.0f} MB after the soak ({change:+.1f} %)")
    )
    rows.append(("soak", f"{answered} requests of the lab mix from {CLIENTS} clients, {errors} errors"))
    return rows
