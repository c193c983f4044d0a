"""The Robot page's link against the virtual Pepper over libqi, through the public API of a live
server: how long connecting takes, how far the 3D view's twin lags the robot, how soon a recorded
demo is in the Demos list after Stop (and whether any sample is missing), and how soon STOP ends
a running motion. ``python -m bench.robot_link``."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import httpx
import numpy as np

from server.bridge import connect_robot
from server.robot.kinematics import arm_joint_names, rest_posture
from tests.live import LiveServer, free_port, listener, train_served_models, virtual_pepper

CONNECTS = 10
TWIN_MOVES = 100
RECORDINGS = 5
STOPS = 10


def percentiles(values_s: list[float]) -> str:
    ms = 1000 * np.array(values_s)
    return f"median {np.median(ms):.0f} ms, p95 {np.percentile(ms, 95):.0f} ms, max {ms.max():.0f} ms (n {len(ms)})"


def until(condition, timeout_s: float = 60.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        time.sleep(0.001)
    raise TimeoutError("the link never got there")


def link_figures() -> list[tuple[str, str]]:
    rows = []
    with tempfile.TemporaryDirectory() as tmp, virtual_pepper() as (url, _):
        server = LiveServer(Path(tmp) / "data", example=True, workers=1, viser_port=free_port()).start()
        api = httpx.Client(base_url=server.url, timeout=600)
        robot = connect_robot(url)
        motion, hand = robot.service("ALMotion"), robot.service("VirtualPepperHand")
        try:
            train_served_models(server.url)
            connects, cold = [], []
            for _ in range(CONNECTS):
                api.get("/api/link")  # the Robot page opens: a link process starts, waiting for an address
                time.sleep(3.0)  # the user types the address
                started = time.perf_counter()
                api.post("/api/link", json={"url": url}).raise_for_status()
                connects.append(time.perf_counter() - started)
                api.delete("/api/link").raise_for_status()
                started = time.perf_counter()  # straight away: the link process is started by the connect
                api.post("/api/link", json={"url": url}).raise_for_status()
                cold.append(time.perf_counter() - started)
                api.delete("/api/link").raise_for_status()
            rows.append(("connect from the Robot page (POST /api/link until it answers)", percentiles(connects)))
            rows.append(("connect straight after a disconnect (its link process still starting)", percentiles(cold)))

            api.post("/api/link", json={"url": url}).raise_for_status()
            view = server.app.state.view
            lags = []
            for k in range(TWIN_MOVES):
                yaw = 0.3 if k % 2 else -0.3
                hand.turnHead(0.2, yaw)
                moved = time.perf_counter()
                until(lambda yaw=yaw: abs(view.posture["HeadYaw"] - yaw) < 1e-4)
                lags.append(time.perf_counter() - moved)
                time.sleep(0.013)  # moves fall anywhere in the link's 40 ms period
            rows.append(("twin lag (robot joint → the 3D view's Pepper)", percentiles(lags)))
            states = api.get("/api/link").json()["states"]
            time.sleep(2.0)
            rate = (api.get("/api/link").json()["states"] - states) / 2.0
            rows.append(("twin updates", f"{rate:.1f} per second"))

            shown, lost = [], 0
            for _ in range(RECORDINGS):
                api.post("/api/link/compliance", json={"arm": "left", "compliant": True}).raise_for_status()
                api.post("/api/link/recording", json={"arm": "left"}).raise_for_status()
                hand.guide("left", 20)
                started = time.perf_counter()
                recorded = api.post("/api/link/recording/stop").json()
                until(lambda r=recorded: api.get(f"/api/demos/{r['demo_id']}").status_code == 200)
                shown.append(time.perf_counter() - started)
                demo = api.get(f"/api/demos/{recorded['demo_id']}").json()
                lost += recorded["samples"] - demo["sample_count"]
                api.post("/api/link/compliance", json={"arm": "left", "compliant": False}).raise_for_status()
            rows.append(("demo in the Demos list after Stop", percentiles(shown)))
            rows.append(("samples lost", f"{lost} of {RECORDINGS} demos' samples"))

            stops = []
            hand.placeCube(20)
            hand.turnHead(0.137, 0.397)
            for _ in range(STOPS):
                motion.angleInterpolationWithSpeed(arm_joint_names("left"), rest_posture("left").tolist(), 1.0)
                plan = api.post("/api/link/predict").json()
                api.post("/api/link/run", json={"plan_id": plan["id"], "confirm": True}).raise_for_status()
                time.sleep(0.3)
                started = time.perf_counter()
                api.post("/api/link/stop").raise_for_status()
                until(lambda: not motion.getTaskList())
                stops.append(time.perf_counter() - started)
                until(lambda: api.get("/api/link").json()["last_run"])
            rows.append(("STOP tap → the robot's motion killed", percentiles(stops)))
        finally:
            api.delete("/api/link")
            robot.close()
            server.stop()
    return rows


EXECUTION_SEEDS = (101, 202)  # robots the tests never use (they use 7)
EXECUTION_RUNS = 10


def _run_once(api: httpx.Client, hand, motion, placement: int, rng: np.random.Generator) -> tuple[float, dict]:
    """One run on the left arm from rest at ``placement``: the truth's hand-to-mark (mm) once the
    arm settled, and the plan (with the correction it carried)."""
    from server.robot import workbench as wb
    from server.robot.camera import CameraModel
    from server.sim.demonstrator import sample_head_angles

    motion.angleInterpolationWithSpeed(arm_joint_names("left"), rest_posture("left").tolist(), 1.0)
    hand.placeCube(placement)
    hand.turnHead(*sample_head_angles(rng, wb.PLACEMENTS[placement], CameraModel()))
    plan = api.post("/api/link/predict").json()
    before = (api.get("/api/link").json()["last_run"] or {}).get("run", {}).get("id")
    api.post("/api/link/run", json={"plan_id": plan["id"], "confirm": True}).raise_for_status()
    until(lambda: ((api.get("/api/link").json()["last_run"] or {}).get("run") or {}).get("id") not in (None, before))
    return float(hand.graspErrorMm("left")), plan


def execution_learning() -> list[tuple[str, str]]:
    """Per execution-error seed: 10 runs of the left arm, each at a grid placement not run before,
    through the public API (predict and run on the Robot page's link); the truth's hand-to-mark
    after each, as the feed-forward correction learns from the runs before it."""
    from server.robot import workbench as wb

    rows = []
    placements = wb.side_placements("left")[:EXECUTION_RUNS]
    for seed in EXECUTION_SEEDS:
        with tempfile.TemporaryDirectory() as tmp, virtual_pepper("--execution-errors", str(seed)) as (url, _):
            server = LiveServer(Path(tmp) / "data", example=True, workers=1, view=False).start()
            api = httpx.Client(base_url=server.url, timeout=600)
            robot = connect_robot(url)
            motion, hand = robot.service("ALMotion"), robot.service("VirtualPepperHand")
            try:
                train_served_models(server.url)
                api.post("/api/link", json={"url": url}).raise_for_status()
                rng = np.random.default_rng(seed)
                errors, corrections = [], []
                for placement in placements:
                    error, plan = _run_once(api, hand, motion, placement, rng)
                    errors.append(error)
                    corrections.append(plan["execution_correction"])
                curve = " → ".join(f"{e:.2f}" for e in errors)
                rows.append((f"robot {seed}: truth hand-to-mark per run (mm)", curve))
                last = corrections[-1]
                shoulder = f"{last['correction_mrad'][0]:+.1f} ± {last['std_mrad'][0]:.1f}"
                rows.append(
                    (
                        f"robot {seed}: first run, median of runs 8–10",
                        f"{errors[0]:.2f} mm, {np.median(errors[-3:]):.2f} mm (the 10th run's ShoulderPitch "
                        f"correction {shoulder} mrad from {last['runs']} runs)",
                    )
                )
            finally:
                api.delete("/api/link")
                api.close()
                robot.close()
                server.stop()
    return rows


def port_scan() -> list[tuple[str, str]]:
    """POST /api/link from outside, to what a scanner would probe: a closed port, a silent
    listener, one that answers garbage, a private address the list does not have, a public one,
    a numeric disguise of loopback. The server's default allow-list and deadline; every answer's
    time, whether any two bodies differ, and how many failed connects a client gets before it
    is made to wait."""
    rows = []
    with tempfile.TemporaryDirectory() as tmp, listener(None) as silent, listener(b"\x00garbage\xff" * 64) as garbage:
        # The default list, but with the two listeners' ports allowed: they stand for what could
        # answer on a robot's port.
        closed = free_port()
        addresses = ["127.0.0.1:9559,9503", f"127.0.0.1:{silent},{garbage},{closed}", "10.0.0.0/8"]
        server = LiveServer(Path(tmp) / "data", workers=0, view=False, robot_addresses=addresses).start()
        api = httpx.Client(base_url=server.url, timeout=600)
        cases = {
            "closed port": f"tcp://127.0.0.1:{closed}",
            "silent listener": f"tcp://127.0.0.1:{silent}",
            "garbage listener": f"tcp://127.0.0.1:{garbage}",
            "private host not on the list": "tcp://192.168.77.1:9559",
            "public host": "tcp://8.8.8.8:9559",
            "loopback as 0x7f000001": "tcp://0x7f000001:9559",
        }
        try:
            times: dict[str, float] = {}
            bodies = set()
            for case, url in cases.items():
                started = time.perf_counter()
                response = api.post("/api/link", json={"url": url})
                times[case] = time.perf_counter() - started
                bodies.add((response.status_code, response.text))
            answered = len(cases)
            while (response := api.post("/api/link", json={"url": cases["closed port"]})).status_code == 424:
                answered += 1
        finally:
            server.stop()
    for case, taken in times.items():
        rows.append((f"answer for a {case}", f"{taken:.3f} s"))
    spread = max(times.values()) - min(times.values())
    rows.append(("spread of the answers' times", f"{spread:.3f} s (max − min)"))
    rows.append(("distinct answers (status and body)", str(len(bodies))))
    wait = response.headers.get("retry-after")
    rows.append(
        ("failed connects before the client waits", f"{answered} (then {response.status_code}, Retry-After {wait} s)")
    )
    return rows
