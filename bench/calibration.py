"""A Pepper that is not its URDF: what calibration recovers, and what the served model reaches.

``recovery``: 20 random robot truths (encoder offsets ±0.035 rad, link lengths ±5 mm, camera mount
±0.035 rad, focal ±2 %), each taught on the 24-placement grid (every placement the robot reaches,
five head angles each, 0.3 px detection noise), calibrated; per parameter kind, how far the
fitted estimates are from the truth.

``served``: through the public API of live servers whose simulated robot has errors (``serve
--example --robot-errors SEED``: the example data taught on that robot): the default pipeline (no
calibrate job: it calibrates itself), the planner pinned to the URDF, and the default pipeline
again with every other target (and its demos) deleted; for each, the served model's grasp-point
error on that robot at the taught placements (new views and starts) and between them, the closed
loop and the hand selector's wrong arms.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from server.learning.calibration import ArmTargets, calibrate
from server.robot.robot_model import PARAMETERS, RobotModel
from server.sim.demonstrator import projected_targets
from tests.live import LiveServer

PIXEL_NOISE = 0.3


def recovery(truths: int = 20) -> list[tuple[str, str]]:
    errors: dict[str, list[float]] = {"joint offset": [], "link length": [], "camera mount": [], "focal": []}
    held: dict[str, int] = {}
    identified: list[float] = []  # joint offsets whose stated uncertainty is ≤ 0.005 rad
    residuals = {"before": [], "after": [], "leave one out": []}
    covered: dict[str, list[bool]] = {}  # per parameter: the truth within the stated 95 % interval
    started = time.perf_counter()
    for seed in range(truths):
        truth = RobotModel.random(1000 + seed)
        made = projected_targets(truth, np.random.default_rng(seed), pixel_noise=PIXEL_NOISE)
        result = calibrate([ArmTargets(arm, *made[arm]) for arm in made])  # type: ignore[arg-type]
        for p in PARAMETERS:
            if p.name not in result.free:
                held[p.name] = held.get(p.name, 0) + 1
                continue
            kind = {"rad": "camera mount" if p.group == "camera" else "joint offset", "m": "link length"}
            error = abs(result.robot.value(p.name) - truth.value(p.name))
            errors[kind.get(p.unit, "focal")].append(error)
            covered.setdefault(p.name, []).append(error <= result.interval(p.name))
            if p.group != "camera" and p.unit == "rad" and np.hypot(result.std[p.name], result.bias[p.name]) <= 0.005:
                identified.append(error)
        for arm in made:
            residuals["before"].append(float(np.median(result.residuals_before_mm[arm])))
            residuals["after"].append(float(np.median(result.residuals_after_mm[arm])))
            residuals["leave one out"].append(float(np.median(result.leave_one_out_mm[arm])))
    unit = {"joint offset": ("rad", 1), "camera mount": ("rad", 1), "link length": ("mm", 1000), "focal": ("%", 100)}
    rows = [
        (
            f"{kind} error (fitted ones)",
            f"median {np.median(v) * unit[kind][1]:.4f}, max {np.max(v) * unit[kind][1]:.4f} {unit[kind][0]} "
            f"({len(v)} estimates)",
        )
        for kind, v in errors.items()
        if v
    ]
    if identified:
        rows.append(
            (
                "joint offsets with stated uncertainty ≤ 0.005 rad",
                f"{len(identified)} estimates, error median {np.median(identified):.4f}, "
                f"max {np.max(identified):.4f} rad",
            )
        )
    everything = [c for cs in covered.values() for c in cs]
    worst = min(covered, key=lambda name: np.mean(covered[name]))
    rows.append(
        (
            "truth within the stated 95 % interval (std and held-parameter bias)",
            f"{np.mean(everything):.1%} of {len(everything)} estimates; the worst parameter {worst} "
            f"{sum(covered[worst])}/{len(covered[worst])}",
        )
    )
    rows.append((f"held at zero (of {truths} truths)", ", ".join(f"{k} {v}" for k, v in sorted(held.items()))))
    for name, values in residuals.items():
        rows.append(
            (f"hand-to-mark {name} (median per arm)", f"median {np.median(values):.2f} mm, max {np.max(values):.2f} mm")
        )
    rows.append(("time", f"{time.perf_counter() - started:.0f} s for {truths} truths"))
    return rows


def _job(client: httpx.Client, kind: str, params: dict) -> dict:
    response = client.post("/api/jobs", json={"kind": kind, "params": params})
    response.raise_for_status()
    job_id = response.json()["id"]
    while (job := client.get(f"/api/jobs/{job_id}").json())["status"] not in ("succeeded", "failed", "cancelled"):
        time.sleep(2)
    if job["status"] != "succeeded":
        raise RuntimeError(f"{kind} job {job_id}: {job['status']}: {job['message']}")
    return job


def _served(evaluation: dict) -> dict:
    """The figures of the model as it acts: refined where it refines."""
    return evaluation["refined"] or {"bench": evaluation["bench"], "end_effector_mm": evaluation["end_effector_mm"]}


def _pipeline_rows(client: httpx.Client, label: str, params: dict) -> list[tuple[str, str]]:
    """One pipeline job's served figures: per arm at the taught placements and between them, the
    closed loop and the hand selector's wrong arms."""
    job = _job(client, "pipeline", params)
    rows = [(f"{label}: robot model", job["result"]["robot_model"])]
    for model_id in job["result"]["model_ids"]:
        model = client.get(f"/api/models/{model_id}").json()
        if model["arm"] is None:
            loop = model["metrics"].get("closed_loop")
            if loop:
                on, off = loop["on_grid"]["overall"], loop["off_grid"]["overall"]
                rows.append(
                    (
                        f"{label}: closed loop",
                        f"grid {on['successes']}/{on['trials']}, between {off['successes']}/{off['trials']}; wrong "
                        f"arm {on['wrong_arm']} + {off['wrong_arm']}",
                    )
                )
            continue
        acting = _served(model["evaluation"])
        grid, between = acting["bench"]["grid_mm"], acting["bench"]["between_mm"]
        rows.append(
            (
                f"{label}: {model['arm']} arm",
                f"taught placements {grid['median']:.2f} / {grid['p90']:.2f} mm, between "
                f"{between['median']:.2f} / {between['p90']:.2f} mm (median / p90)",
            )
        )
    return rows


def _keep_every_other_target(client: httpx.Client) -> int:
    """Delete every other taught target of each arm (in the order they were taught) and the demos
    that grasp it: a lab that taught half the placements. Returns the targets left per arm."""
    left = 0
    for arm in ("left", "right"):
        targets = client.get("/api/targets", params={"arm": arm}).json()["data"]
        for target in targets[1::2]:
            for demo in client.get(f"/api/targets/{target['id']}/demos").json()["data"]:
                client.delete(f"/api/demos/{demo['id']}").raise_for_status()
            client.delete(f"/api/targets/{target['id']}").raise_for_status()
        left = len(targets[0::2])
    return left


def served(seeds: tuple[int, ...] = (2, 5), off_grid: int = 48) -> list[tuple[str, str]]:
    """For each robot truth: the default pipeline (no calibrate job), the planner pinned to the
    URDF, then the default pipeline again after deleting every other target."""
    rows: list[tuple[str, str]] = []
    for seed in seeds:
        os.environ["TEACHBENCH_ROBOT_ERRORS"] = str(seed)  # the worker processes simulate the same robot
        with tempfile.TemporaryDirectory() as tmp:
            server = LiveServer(Path(tmp), example=True, workers=1, view=False, robot_errors=str(seed)).start()
            client = httpx.Client(base_url=server.url, timeout=120)
            try:
                rows += _pipeline_rows(client, f"robot {seed}, default pipeline", {"off_grid": off_grid})
                urdf = {"robot_model": "urdf", "off_grid": off_grid}
                rows += _pipeline_rows(client, f"robot {seed}, planner on the URDF", urdf)
                per_arm = _keep_every_other_target(client)
                label = f"robot {seed}, default pipeline, {per_arm} targets per arm"
                rows += _pipeline_rows(client, label, {"off_grid": off_grid})
            finally:
                client.close()
                server.stop()
                del os.environ["TEACHBENCH_ROBOT_ERRORS"]
    return rows
