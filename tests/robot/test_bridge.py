"""Bridge ↔ virtual Pepper over real libqi on loopback, ↔ a live teachbench server."""

import subprocess
import sys
import threading
import time

import httpx
import numpy as np
import pytest

from server.live import LiveServer, free_port
from server.robot import workbench as wb
from server.robot.bridge import Bridge, BridgeError, connect_robot
from server.robot.camera import CameraModel, project
from server.robot.kinematics import arm_joint_names, arm_limits, rest_posture

CHAIN_NAMES = {arm: arm_joint_names(arm) for arm in ("left", "right")}


@pytest.fixture(scope="module")
def robot_url():
    """The virtual Pepper in its own process (as a robot is), shared by this module's tests."""
    url = f"tcp://127.0.0.1:{free_port()}"
    robot = subprocess.Popen([sys.executable, "-m", "server.cli", "virtual-pepper", "--listen", url, "--no-teacher"])
    yield url
    robot.terminate()
    robot.wait(timeout=10)


@pytest.fixture
def rig(robot_url, tmp_path):
    """A fresh server and bridge per test; the arm and head start from rest each time."""
    server = LiveServer(tmp_path / "data", workers=0, view=False).start()
    bridge = Bridge(connect_robot(robot_url), server.url, None, tmp_path / "outbox")
    hand_session = connect_robot(robot_url)
    hand = hand_session.service("VirtualPepperHand")
    for arm in ("left", "right"):
        bridge.set_compliant(arm, False)
        bridge.motion.setAngles(CHAIN_NAMES[arm], rest_posture(arm).tolist(), 1.0)
    hand.turnHead(0.2, 0.0)
    yield bridge, hand, server
    hand_session.close()
    bridge.close()
    server.stop()


def test_a_guided_demo_lands_at_50_hz_without_gaps(rig):
    bridge, hand, server = rig
    bridge.set_compliant("left", True)
    # This VM stalls threads for up to ~130 ms now and then; the bridge rightly counts the ticks a
    # stall costs as gaps. So: up to three takes, as a teacher would redo a spoiled demo; at least
    # one must be clean, and every take must be stored as sampled and marked if it had gaps.
    takes = []
    for _ in range(3):
        stats = bridge.start_recording("left")
        seconds = hand.guide("left", 20)
        stats = bridge.stop_recording()
        demo = httpx.get(f"{server.url}/api/demos/{stats.demo_id}").json()
        takes.append((stats, demo))
        assert demo["source"] == "robot" and demo["rate_hz"] == 50 and demo["sample_count"] == stats.samples
        assert demo["tags"] == (["gaps"] if stats.gaps else [])
        if stats.gaps == 0:
            break
    clean = [(s, d) for s, d in takes if s.gaps == 0]
    assert clean, [s.gaps for s, _ in takes]
    stats, demo = clean[0]
    assert abs(stats.achieved_hz - 50.0) / 50.0 < 0.02
    assert demo["duration_s"] >= seconds * 0.95
    samples = np.array(demo["samples"])
    assert np.ptp(samples[:, 0]) > 0.3  # the hand really moved the arm


def test_target_capture_detects_the_rendered_cube(rig):
    bridge, hand, server = rig
    hand.placeCube(20)
    hand.turnHead(0.137, 0.397)
    captured = bridge.capture_target("left")
    observation = captured["observation"]
    (uv,), _ = project(CameraModel(), np.array([wb.mark_centre(wb.PLACEMENTS[20])]), 0.137, 0.397)
    assert observation["detected"] and abs(observation["cx"] - uv[0]) < 0.01 and abs(observation["cy"] - uv[1]) < 0.01
    target = httpx.get(f"{server.url}/api/targets/{captured['target']}").json()
    np.testing.assert_allclose(target["joints"], bridge.arm_angles("left"), atol=1e-5)
    hand.turnHead(0.4, -1.5)  # looking away: no mark, so no target is left behind
    with pytest.raises(BridgeError, match="no mark"):
        bridge.capture_target("left")
    assert httpx.get(f"{server.url}/api/targets").json()["count"] == 1


def test_the_server_going_away_mid_recording_loses_no_samples(rig):
    bridge, hand, server = rig
    bridge.set_compliant("right", True)
    stats = bridge.start_recording("right")
    guiding = threading.Thread(target=hand.guide, args=("right", 3))
    guiding.start()
    time.sleep(0.6)
    server.stop()  # the server dies for a few seconds while the arm is being guided
    time.sleep(2.5)
    server.start()
    guiding.join()
    stats = bridge.stop_recording()
    demo = httpx.get(f"{server.url}/api/demos/{stats.demo_id}").json()
    # Every sample taken reached the demo, once (restarting the server in this process can delay a
    # sampling tick; that is counted as a gap, and is not what this test is about).
    assert demo["sample_count"] == stats.samples > 100
    assert bridge.outbox.pending() == 0


def test_a_replay_that_violates_limits_is_refused_before_anything_moves(rig):
    bridge, _, _ = rig
    before = bridge.arm_angles("left")
    lower, _ = arm_limits("left")
    waypoints = np.linspace(before, before, 25)
    waypoints[12, 1] = lower[1] - 0.5
    with pytest.raises(BridgeError, match="LShoulderRoll"):
        bridge.replay("left", waypoints, 3.0)
    np.testing.assert_array_equal(bridge.arm_angles("left"), before)
    assert bridge.motion.getStiffnesses("LArm") == [1.0] * 5


def test_a_safe_replay_moves_the_arm(rig):
    bridge, _, _ = rig
    start = bridge.arm_angles("left")
    end = start + np.array([-0.3, 0.2, 0.1, -0.1, 0.2])
    report = bridge.replay("left", np.linspace(start, end, 25), 1.0)
    assert report["accepted"]
    np.testing.assert_allclose(bridge.arm_angles("left"), end, atol=1e-4)


class StallingMotion:
    """ALMotion whose 30th getAngles answers 150 ms late, as a robot under load might."""

    def __init__(self, motion) -> None:
        self.motion, self.calls = motion, 0

    def getAngles(self, names, use_sensors):  # noqa: N802
        self.calls += 1
        if self.calls == 30:
            time.sleep(0.15)
        return self.motion.getAngles(names, use_sensors)

    def __getattr__(self, name):
        return getattr(self.motion, name)


def test_a_stall_is_reported_as_gaps_and_marked_never_resampled(rig):
    bridge, _, server = rig
    bridge.motion = StallingMotion(bridge.motion)
    stats = bridge.start_recording("left")
    time.sleep(1.5)
    stats = bridge.stop_recording()
    assert stats.gaps >= 5
    demo = httpx.get(f"{server.url}/api/demos/{stats.demo_id}").json()
    assert "gaps" in demo["tags"] and f"{stats.gaps} samples missed" in demo["notes"]
    assert demo["sample_count"] == stats.samples  # what was sampled, as sampled
