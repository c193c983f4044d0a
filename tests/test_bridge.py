"""Bridge ↔ virtual Pepper over real libqi on loopback, ↔ a live teachbench server."""

import threading
import time

import numpy as np
import pytest

from server.bridge import CHUNK_SAMPLES, GAP_PERIODS, RATE_HZ, Bridge, BridgeError, ChunkOutbox, connect_robot
from server.robot import workbench as wb
from server.robot.camera import CameraModel, project
from server.robot.kinematics import arm_joint_names, arm_limits, rest_posture
from tests.live import LiveServer
from tests.waits import HANG_S, http, until

# Starts robots, servers or workers as processes of their own: make test-fast leaves it out.
pytestmark = pytest.mark.live

CHAIN_NAMES = {arm: arm_joint_names(arm) for arm in ("left", "right")}


@pytest.fixture
def rig(robot_url, tmp_path):
    """A fresh server and bridge per test; the arm and head start from rest each time."""
    server = LiveServer(tmp_path / "data", workers=0, view=False).start()
    bridge = Bridge(connect_robot(robot_url), server.url, None, tmp_path / "outbox")
    hand_session = connect_robot(robot_url)
    hand = hand_session.service("VirtualPepperHand")
    for arm in ("left", "right"):
        bridge.set_compliant(arm, False)
        bridge.motion.angleInterpolationWithSpeed(CHAIN_NAMES[arm], rest_posture(arm).tolist(), 1.0)  # blocks
    hand.turnHead(0.2, 0.0)
    yield bridge, hand, server
    hand_session.close()
    bridge.close()
    server.stop()


def test_a_guided_demo_is_stored_as_sampled_with_every_tick_accounted_for(rig):
    bridge, hand, server = rig
    bridge.set_compliant("left", True)
    stats = bridge.start_recording("left")
    hand.guide("left", 20)
    stats = bridge.stop_recording()
    demo = http.get(f"{server.url}/api/demos/{stats.demo_id}").json()
    assert demo["source"] == "robot" and demo["rate_hz"] == 50
    assert_real_duration(demo, stats)
    # Whatever this machine's scheduler did: every 20 ms tick of the span is a sample or a counted
    # gap, the last sample at most GAP_PERIODS late (how late a sample may be and still be jitter).
    lag = (stats.last_sample - stats.started) * RATE_HZ - (stats.samples - 1 + stats.gaps)
    assert -0.01 <= lag <= GAP_PERIODS + 0.01
    assert np.ptp(np.array(demo["samples"])[:, 0]) > 0.3  # the hand really moved the arm


def test_a_practice_recording_is_sampled_and_stored_nowhere(rig):
    """Practice (issue: a lab of people): the arm is sampled as it is guided, and the server is
    never told: no recording, no demo."""
    bridge, hand, server = rig
    bridge.set_compliant("left", True)
    bridge.start_recording("left", practice=True)
    hand.guide("left", 20)
    stats = bridge.stop_recording()
    assert stats.practice and stats.samples > 1 and stats.demo_id is None
    assert http.get(f"{server.url}/api/recordings").json() == []
    assert http.get(f"{server.url}/api/demos").json()["count"] == 0
    assert bridge.outbox.pending() == 0


def test_target_capture_detects_the_rendered_cube(rig):
    bridge, hand, server = rig
    hand.placeCube(20)
    hand.turnHead(0.137, 0.397)
    with pytest.raises(BridgeError, match="mm from the mark the camera sees") as away:
        bridge.capture_target("left")  # the arm at rest: its hand is nowhere near the mark
    assert away.value.status == 422
    bridge.set_compliant("left", True)
    hand.guide("left", 20)  # the teacher puts the hand on the cube
    bridge.set_compliant("left", False)
    captured = bridge.capture_target("left")
    observation = captured["observation"]
    (uv,), _ = project(CameraModel(), np.array([wb.mark_centre(wb.PLACEMENTS[20])]), 0.137, 0.397)
    assert observation["detected"] and abs(observation["cx"] - uv[0]) < 0.01 and abs(observation["cy"] - uv[1]) < 0.01
    target = http.get(f"{server.url}/api/targets/{captured['target']}").json()
    np.testing.assert_allclose(target["joints"], bridge.arm_angles("left"), atol=1e-5)
    with pytest.raises(BridgeError, match="already grasps here") as refused:
        bridge.capture_target("left")  # the arm where it was: the same grasp again asks first
    assert refused.value.status == 409 and refused.value.code == "duplicate_target"
    hand.turnHead(0.4, -1.5)  # looking away: no mark, so no target is left behind
    with pytest.raises(BridgeError, match="does not see the mark"):
        bridge.capture_target("left", allow_duplicate=True)
    assert http.get(f"{server.url}/api/targets").json()["count"] == 1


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
    demo = http.get(f"{server.url}/api/demos/{stats.demo_id}").json()
    # Every sample taken reached the demo, once (restarting the server in this process can delay a
    # sampling tick; that is counted as a gap, and is not what this test is about).
    assert demo["timing"]["arrived"] == stats.samples and stats.samples + stats.gaps > 100
    assert bridge.outbox.pending() == 0


def test_a_recording_discarded_on_the_server_is_said_so_and_holds_back_no_later_recording(rig):
    bridge, hand, server = rig
    bridge.set_compliant("left", True)
    first = bridge.start_recording("left")
    until(lambda: first.samples > 2 * CHUNK_SAMPLES, "two chunks sampled")
    http.post(f"{server.url}/api/recordings/{first.recording_id}/discard").raise_for_status()  # by another client
    hand.guide("left", 20)
    with pytest.raises(BridgeError, match="could not be finished .* is discarded.*the server refused chunk") as refusal:
        bridge.stop_recording()
    assert str(bridge.outbox.refused_dir) in str(refusal.value) and bridge.outbox.pending() == 0
    kept = sorted(bridge.outbox.refused_dir.glob("*.json"))
    assert kept and all(f"{first.recording_id:08d}-" in path.name for path in kept)
    assert "is discarded" in kept[0].with_suffix(".why").read_text()

    bridge.motion.angleInterpolationWithSpeed(CHAIN_NAMES["left"], rest_posture("left").tolist(), 1.0)
    second = bridge.start_recording("left")  # the refused chunks hold nothing back
    hand.guide("left", 20)
    bridge.stop_recording()
    demo = http.get(f"{server.url}/api/demos/{second.demo_id}").json()
    assert demo["timing"]["arrived"] == second.samples and "truncated" not in demo["tags"]


def test_an_outbox_that_cannot_keep_a_chunk_ends_the_sampling_and_the_demo_says_so(rig, monkeypatch):
    bridge, hand, server = rig
    put, kept = bridge.outbox.put, []

    def disk_fills_after_two_chunks(recording_id: int, seq: int, samples: list, times: list) -> None:
        if len(kept) == 2:
            raise OSError(28, "No space left on device")
        put(recording_id, seq, samples, times)
        kept.append(seq)

    monkeypatch.setattr(bridge.outbox, "put", disk_fills_after_two_chunks)
    bridge.set_compliant("left", True)
    stats = bridge.start_recording("left")
    until(lambda: stats.truncated, "the sampling ended")
    bridge.stop_recording()
    demo = http.get(f"{server.url}/api/demos/{stats.demo_id}").json()
    assert demo["timing"]["arrived"] == stats.samples == 2 * CHUNK_SAMPLES and "truncated" in demo["tags"]
    why = f"sampling stopped after {2 * CHUNK_SAMPLES} samples: the outbox could not keep more ([Errno 28] No space"
    assert demo["notes"].startswith(why)  # then the gaps, if a busy machine missed ticks


def test_chunks_the_server_refuses_for_good_are_set_aside_and_the_ones_after_them_sent(tmp_path):
    sent, third_sent = [], threading.Event()

    def post(recording_id: int, seq: int, samples: list, times: list) -> None:
        if recording_id == 5 and seq >= 1:
            raise BridgeError("POST: 422 chunk 1: the recording would pass 90000 samples", 422, "would pass")
        if recording_id == 9 and not sent.count((9, 0)):
            sent.append((9, 0))
            raise BridgeError("POST: 503 busy", 503, "busy")  # said again, not set aside
        sent.append((recording_id, seq))
        if recording_id == 9:
            third_sent.set()

    outbox = ChunkOutbox(tmp_path / "outbox", post)
    try:
        for recording_id, seq in ((5, 0), (5, 1), (5, 2), (9, 0)):
            outbox.put(recording_id, seq, [[0.1] * 5], [0.02 * seq])
        assert third_sent.wait(HANG_S) and outbox.flush(HANG_S)
    finally:
        outbox.close()
    assert sent == [(5, 0), (9, 0), (9, 0)] and outbox.refusals == {5: "chunk 1 (would pass)"}
    aside = sorted(path.name for path in outbox.refused_dir.iterdir())
    assert aside == [f"00000005-0000000{seq}.{suffix}" for seq in (1, 2) for suffix in ("json", "why")]


def test_a_replay_that_violates_limits_is_refused_before_anything_moves(rig):
    bridge, _, _ = rig
    before = bridge.arm_angles("left")
    lower, _ = arm_limits("left")
    waypoints = np.linspace(before, before, 25)
    waypoints[12, 1] = lower[1] - 0.5
    with pytest.raises(BridgeError, match="LShoulderRoll"):
        bridge.replay("left", waypoints, 3.0)
    np.testing.assert_array_equal(bridge.arm_angles("left"), before)
    assert bridge.motion.getStiffnesses("LArm") == [1.0] * 6  # the chain includes the hand


def test_a_safe_replay_moves_the_arm(rig):
    bridge, _, _ = rig
    start = bridge.arm_angles("left")
    end = start + np.array([-0.3, 0.2, 0.1, -0.1, 0.2])
    report = bridge.replay("left", np.linspace(start, end, 25), 1.0)
    assert report["accepted"]
    np.testing.assert_allclose(bridge.arm_angles("left"), end, atol=1e-4)


class SteppedClock:
    """A clock that moves only when slept on or stalled: the sampler's schedule becomes exact."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += seconds


class StallingMotion:
    """ALMotion whose 30th getAngles answers 150 ms late, as a robot under load might."""

    def __init__(self, motion, clock: SteppedClock) -> None:
        self.motion, self.clock, self.calls = motion, clock, 0

    def getAngles(self, names, use_sensors):  # noqa: N802
        self.calls += 1
        if self.calls == 30:
            self.clock.t += 0.15
        return self.motion.getAngles(names, use_sensors)

    def __getattr__(self, name):
        return getattr(self.motion, name)


def assert_real_duration(demo: dict, stats) -> None:
    """The demo lasts what its samples' span lasted on the sampler's clock, to a sample, whether
    they came evenly or were put on the 50 Hz clock; a demo with missed ticks is tagged gaps."""
    timing = demo["timing"]
    assert timing["arrived"] == stats.samples and timing["clock"] in ("even", "resampled")
    assert abs(timing["duration_s"] - (stats.last_sample - stats.started)) < 1e-3
    assert timing["duration_s"] - 1 / RATE_HZ < demo["duration_s"] <= timing["duration_s"] + 1e-9
    assert ("gaps" in demo["tags"]) == (timing["gaps"] > 0)


def test_a_stall_is_reported_as_gaps_and_resampled_over_its_real_duration(rig):
    bridge, _, server = rig
    bridge.clock = SteppedClock()
    bridge.motion = StallingMotion(bridge.motion, bridge.clock)
    stats = bridge.start_recording("left")
    while bridge.motion.calls < 100:
        time.sleep(0.05)
    stats = bridge.stop_recording()
    # 150 ms late, less the 20 ms period the sample was due in: 6 ticks (130 ms) went unsampled.
    assert stats.gaps == 6
    demo = http.get(f"{server.url}/api/demos/{stats.demo_id}").json()
    # The server sees the samples' times: two of them 150 ms apart, 7.5 periods: 6 or 7 samples
    # missing between them, as the sums of the sampler's float clock round; the stored demo lasts
    # the real span either way (below).
    assert "gaps" in demo["tags"] and demo["timing"]["gaps"] == 1 and demo["timing"]["missing"] in (6, 7)
    assert f"{demo['timing']['missing']} samples missed in 1 gaps" in demo["notes"]
    assert demo["timing"]["clock"] == "resampled"
    assert_real_duration(demo, stats)
    assert demo["sample_count"] == stats.samples + 6  # the stalled 130 ms as motion, not as nothing


def test_touching_a_hand_s_back_starts_and_stops_a_recording(rig):
    bridge, hand, server = rig
    heard, recorded = [], []
    bridge.record_on_touch(heard.append, lambda stats, arm: recorded.append((stats, arm)))
    hand.touchHandBack("right")
    until(lambda: bridge.recording_arm == "right", "the touch starting the right arm's recording")
    assert bridge.recording_arm == "right" and bridge.motion.getStiffnesses("RArm") == [0.0] * 6
    guided = hand.guide("right", 3)
    hand.touchHandBack("right")
    until(lambda: any("demo" in line for line in heard), "the second touch storing the demo")
    assert bridge.recording_arm is None and bridge.motion.getStiffnesses("RArm") == [1.0] * 6
    ((stats, arm),) = recorded
    (demo,) = http.get(f"{server.url}/api/demos").json()["data"]
    assert arm == demo["arm"] == "right" and demo["source"] == "robot"
    # However busy this machine was, every tick of the span is a sample or a counted gap, and the
    # span holds the whole guided motion.
    lag = (stats.last_sample - stats.started) * RATE_HZ - (stats.samples - 1 + stats.gaps)
    assert -0.01 <= lag <= GAP_PERIODS + 0.01 and stats.last_sample - stats.started > guided - 2 / RATE_HZ
    assert_real_duration(http.get(f"{server.url}/api/demos/{demo['id']}").json(), stats)
    assert heard[0] == "touch: recording the right arm" and heard[1].startswith(f"touch: demo {demo['id']}")


def test_the_robot_s_condition_names_its_reflexes_motor_temperatures_and_battery(rig):
    bridge, hand, server = rig
    condition = bridge.condition()
    assert condition["reflexes"] == {
        "collision_protection_left_arm": True,
        "collision_protection_right_arm": True,
        "smart_stiffness": True,
        "fall_manager": True,
    }
    assert set(condition["temperatures"]) == {*CHAIN_NAMES["left"], *CHAIN_NAMES["right"]}
    assert 0 <= condition["battery"] <= 100 and condition["stiffness"]["LArm"] == 1.0
    bridge.set_compliant("left", True)
    stats = bridge.start_recording("left")
    hand.guide("left", 20)
    stats = bridge.stop_recording()
    kept = http.get(f"{server.url}/api/demos/{stats.demo_id}").json()["robot_condition"]
    assert kept["reflexes"] == condition["reflexes"] and kept["stiffness"]["LArm"] == 0.0  # as it began


def test_a_hot_arm_is_not_run_and_a_run_keeps_the_condition_and_the_events_nao_raised(rig):
    bridge, hand, _ = rig
    start = bridge.arm_angles("left")
    waypoints = np.linspace(start, start + np.array([-0.3, 0.2, 0.1, -0.1, 0.2]), 25)
    hand.setTemperature("LElbowRoll", 71.0)
    try:
        with pytest.raises(BridgeError, match="LElbowRoll is at 71 °C: runs stop above 60 °C"):
            bridge.replay("left", waypoints, 1.0)
        np.testing.assert_array_equal(bridge.arm_angles("left"), start)
    finally:
        hand.setTemperature("LElbowRoll", 34.0)
    clipped = ["LArm", "LElbowRoll", 3.2, 2.0]
    report = bridge.replay(
        "left",
        waypoints,
        1.0,
        on_start=lambda: bridge.memory.raiseEvent("ALMotion/Safety/ChainVelocityClipped", clipped),
    )
    assert report["condition"]["temperatures"]["LElbowRoll"] == 34.0
    (event,) = report["events"]
    assert event["event"] == "ALMotion/Safety/ChainVelocityClipped" and event["value"] == clipped


def test_the_virtual_pepper_clips_a_motion_faster_than_its_joints_and_says_so(rig):
    bridge, _, _ = rig
    heard = threading.Event()
    values = []
    subscriber = bridge.memory.subscriber("ALMotion/Safety/ChainVelocityClipped")
    link = subscriber.signal.connect(lambda value: (values.append(value), heard.set()))
    try:
        start = bridge.arm_angles("left")
        target = (start + np.array([0.0, 0.0, 0.0, 0.0, 1.0])).tolist()
        bridge.motion.angleInterpolation(CHAIN_NAMES["left"], [[a] for a in target], [[0.05]] * 5, True)
        assert heard.wait(HANG_S)
    finally:
        subscriber.signal.disconnect(link)
    assert values[0][:2] == ["LArm", "LWristYaw"] and values[0][2] > values[0][3]
