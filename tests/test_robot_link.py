"""The server's robot link through its public API, against the virtual Pepper over real libqi:
connect, follow, record, capture, predict and run, stop; a robot lost mid-recording, one that
refuses compliance, one that is not a Pepper."""

from __future__ import annotations

import os
import signal
import threading
import time
from multiprocessing import Pipe
from multiprocessing.connection import Connection

import pytest

from server.bridge import BridgeError, RecordingStats, connect_robot
from server.link_protocol import Call, Close, Recorded, Refusal, Reply, StartRecording, State, StopRecording
from server.robot.kinematics import arm_joint_names, rest_posture
from server.robot_link import LinkWorker
from tests.live import LiveServer, free_port, left_arm_before_the_cube, listener, train_served_models, virtual_pepper
from tests.waits import HANG_S, http, until

# Starts robots, servers or workers as processes of their own: make test-fast leaves it out.
pytestmark = pytest.mark.live


@pytest.fixture
def rig(robot_url, tmp_path):
    """A fresh server, the robot's arms stiff at rest, and the teacher's hand."""
    server = LiveServer(tmp_path / "data", workers=0, view=False).start()
    session = connect_robot(robot_url)
    motion, hand = session.service("ALMotion"), session.service("VirtualPepperHand")
    for arm, chain in (("left", "LArm"), ("right", "RArm")):
        motion.setStiffnesses(chain, 1.0)
        motion.angleInterpolationWithSpeed(arm_joint_names(arm), rest_posture(arm).tolist(), 1.0)  # blocks
    hand.turnHead(0.2, 0.0)
    yield server, hand
    http.delete(f"{server.url}/api/link")
    session.close()
    server.stop()


def test_connect_says_what_it_reached_and_follows_the_robot(rig, robot_url):
    server, hand = rig
    unreachable = http.post(f"{server.url}/api/link", json={"url": f"tcp://127.0.0.1:{free_port()}"})
    assert unreachable.status_code == 424 and "no NAOqi robot answered" in unreachable.json()["detail"]
    assert http.post(f"{server.url}/api/link", json={"url": "http://x"}).status_code == 422
    connected = http.post(f"{server.url}/api/link", json={"url": robot_url}).json()
    assert connected["connected"] and connected["facts"] == {
        "name": "virtual-pepper",
        "naoqi": "2.5.10.7",
        "body_type": "juliette",
    }
    assert connected["condition"]["stiffness"] == {"Head": 1.0, "LArm": 1.0, "RArm": 1.0}
    assert connected["condition"]["battery"] == 87 and connected["condition"]["awake"]
    again = http.post(f"{server.url}/api/link", json={"url": robot_url})
    assert again.status_code == 409 and "already connected" in again.json()["detail"]
    hand.turnHead(0.31, -0.4)
    state = until(
        lambda: (
            (s := http.get(f"{server.url}/api/link").json())["joints"].get("HeadYaw") == pytest.approx(-0.4, abs=1e-4)
            and s
        ),
        "the head turn reaches the link",
    )
    assert state["joints"]["HeadPitch"] == pytest.approx(0.31, abs=1e-4) and len(state["joints"]) == 17
    assert http.delete(f"{server.url}/api/link").json()["connected"] is False
    assert http.post(f"{server.url}/api/link/recording", json={"arm": "left"}).status_code == 409


def test_a_demo_recorded_in_one_tap_keeps_every_sample_and_the_session_labels(rig, robot_url):
    server, hand = rig
    http.post(f"{server.url}/api/link", json={"url": robot_url}).raise_for_status()
    teaching = {"arm": "left", "task": "grasp-cube-far", "tags": ["session-3", "ada"]}
    assert http.put(f"{server.url}/api/link/teaching", json=teaching).json() == teaching
    stiff = http.post(f"{server.url}/api/link/recording", json={"arm": "left"})
    assert stiff.status_code == 409 and "make it compliant first" in stiff.json()["detail"]
    made = http.post(f"{server.url}/api/link/compliance", json={"arm": "left", "compliant": True}).json()
    assert made == {"arm": "left", "compliant": True}
    http.post(f"{server.url}/api/link/recording", json={"arm": "left"}).raise_for_status()
    hand.guide("left", 20)
    recorded = http.post(f"{server.url}/api/link/recording/stop").json()
    demo = http.get(f"{server.url}/api/demos/{recorded['demo_id']}").json()  # there the moment stop answers
    assert demo["timing"]["arrived"] == recorded["samples"] and demo["source"] == "robot"
    assert recorded["samples"] + recorded["gaps"] > 100  # a busy machine's missed ticks are counted gaps
    assert demo["task"] == "grasp-cube-far" and {"session-3", "ada"} <= set(demo["tags"])
    assert recorded["achieved_hz"] > 0 and recorded["interrupted"] is None
    assert http.delete(f"{server.url}/api/link/last-demo").json() == {"deleted": recorded["demo_id"]}
    assert http.get(f"{server.url}/api/demos/{recorded['demo_id']}").status_code == 404
    assert http.delete(f"{server.url}/api/link/last-demo").status_code == 409  # one tap, one demo


def test_touching_a_hands_back_records_that_arm_with_the_session_labels(rig, robot_url):
    server, hand = rig
    http.post(f"{server.url}/api/link", json={"url": robot_url}).raise_for_status()
    teaching = {"arm": "left", "task": "grasp-cube", "tags": ["by-touch"]}
    http.put(f"{server.url}/api/link/teaching", json=teaching).raise_for_status()
    hand.touchHandBack("left")
    until(lambda: http.get(f"{server.url}/api/link").json()["recording"], "recording by touch")
    hand.guide("left", 20)
    hand.touchHandBack("left")
    status = until(lambda: (s := http.get(f"{server.url}/api/link").json())["last_demo"] and s, "the demo")
    demo = http.get(f"{server.url}/api/demos/{status['last_demo']['demo_id']}").json()
    last = status["last_demo"]
    assert demo["timing"]["arrived"] == last["samples"] and last["samples"] + last["gaps"] > 100
    assert set(demo["tags"]) == ({"by-touch", "gaps"} if demo["timing"]["gaps"] else {"by-touch"})
    until(lambda: not http.get(f"{server.url}/api/link").json()["compliant"]["left"], "the arm stiff again")


def test_a_target_is_captured_only_with_the_mark_seen_and_the_hand_on_it(rig, robot_url):
    server, hand = rig
    http.post(f"{server.url}/api/link", json={"url": robot_url}).raise_for_status()
    hand.placeCube(20)
    hand.turnHead(0.4, -1.5)  # looking away
    unseen = http.post(f"{server.url}/api/link/targets", json={"arm": "left"})
    assert unseen.status_code == 422 and "does not see the mark" in unseen.json()["detail"]
    hand.turnHead(0.137, 0.397)
    sight = http.get(f"{server.url}/api/link/sight").json()
    assert sight["image"].startswith("data:image/png;base64,") and sight["mark"]["found"]
    assert sight["hand_to_mark_mm"]["left"] > 30 and sight["nearest_target"] is None
    away = http.post(f"{server.url}/api/link/targets", json={"arm": "left"})  # the arm at rest
    assert away.status_code == 422 and "mm from the mark the camera sees" in away.json()["detail"]
    assert http.get(f"{server.url}/api/targets").json()["count"] == 0
    http.post(f"{server.url}/api/link/compliance", json={"arm": "left", "compliant": True}).raise_for_status()
    hand.guide("left", 20)
    http.post(f"{server.url}/api/link/compliance", json={"arm": "left", "compliant": False}).raise_for_status()
    captured = http.post(f"{server.url}/api/link/targets", json={"arm": "left"}).json()
    hand.turnHead(0.25, 0.3)  # a second view of the same mark
    view = http.post(f"{server.url}/api/link/targets/{captured['target']}/views")
    assert view.status_code == 200 and view.json()["detected"]
    target = http.get(f"{server.url}/api/targets/{captured['target']}").json()
    assert len(target["observations"]) == 2 and target["notes"] == "captured on the robot"
    duplicate = http.post(f"{server.url}/api/link/targets", json={"arm": "left"})
    assert duplicate.status_code == 409 and duplicate.json()["code"] == "duplicate_target"
    after = http.get(f"{server.url}/api/link/sight").json()
    assert after["nearest_target"]["id"] == captured["target"] and after["nearest_target"]["distance_mm"] < 5


def test_a_robot_lost_mid_recording_leaves_the_samples_taken_as_an_interrupted_demo(tmp_path):
    server = LiveServer(tmp_path / "data", workers=0, view=False, token="s3cret").start()
    auth = {"Authorization": "Bearer s3cret"}  # the link's own writes carry the server's token
    try:
        with virtual_pepper() as (url, robot):
            assert http.post(f"{server.url}/api/link", json={"url": url}).status_code == 401
            http.post(f"{server.url}/api/link", json={"url": url}, headers=auth).raise_for_status()
            compliant = {"arm": "left", "compliant": True}
            http.post(f"{server.url}/api/link/compliance", json=compliant, headers=auth).raise_for_status()
            http.post(f"{server.url}/api/link/recording", json={"arm": "left"}, headers=auth).raise_for_status()
            until(
                lambda: (http.get(f"{server.url}/api/link").json()["recording"] or {}).get("samples", 0) > 30,
                "samples",
            )
            os.kill(robot.pid, signal.SIGKILL)  # the robot's power, or its network, goes
            status = until(  # the end state: the demo kept, and the arm left limp said (the robot is gone)
                lambda: (
                    (s := http.get(f"{server.url}/api/link").json())["last_demo"]
                    and "could not be reached" in ((s["died"] or {}).get("safety") or "")
                    and s
                ),
                "the demo kept, the link ended, the limp arm said",
            )
        recorded = status["last_demo"]
        assert not status["connected"] and "the robot was lost" in status["error"]
        assert "hold it" in status["died"]["safety"]
        demo = http.get(f"{server.url}/api/demos/{recorded['demo_id']}").json()
        assert demo["timing"]["arrived"] == recorded["samples"] > 30 and "interrupted" in demo["tags"]
        assert "the robot was lost" in demo["notes"]
    finally:
        server.stop()


def test_a_robot_whose_arms_stay_stiff_is_said_so_before_recording(tmp_path):
    server = LiveServer(tmp_path / "data", workers=0, view=False).start()
    try:
        with virtual_pepper("--refuse-compliance") as (url, _):
            http.post(f"{server.url}/api/link", json={"url": url}).raise_for_status()
            refused = http.post(f"{server.url}/api/link/compliance", json={"arm": "right", "compliant": True})
            assert refused.status_code == 409 and "stays at stiffness 0.60" in refused.json()["detail"]
            assert "safety reflexes" in refused.json()["detail"]
            stiff = http.post(f"{server.url}/api/link/recording", json={"arm": "right"})
            assert stiff.status_code == 409 and http.get(f"{server.url}/api/demos").json()["count"] == 0
            until(  # stiff again, as the link's next reading of the robot's condition says
                lambda: http.get(f"{server.url}/api/link").json()["condition"]["stiffness"]["RArm"] == 1.0,
                "the refused arm reported stiff again",
            )
        with virtual_pepper("--body-type", "nao") as (url, _):
            wrong = http.post(f"{server.url}/api/link", json={"url": url})
            assert wrong.status_code == 422 and "is not a Pepper" in wrong.json()["detail"]
    finally:
        server.stop()


def test_a_plan_runs_on_the_robot_only_when_confirmed_and_stop_ends_it_where_it_is(robot_url, tmp_path):
    server = LiveServer(tmp_path / "data", workers=1, view=False, example=True).start()
    session = connect_robot(robot_url)
    motion, hand = session.service("ALMotion"), session.service("VirtualPepperHand")
    try:
        train_served_models(server.url)
        left_arm_before_the_cube(motion, hand)
        http.post(f"{server.url}/api/link", json={"url": robot_url}).raise_for_status()
        plan = http.post(f"{server.url}/api/link/predict").json()
        assert plan["arm"] == "left" and plan["safety"]["accepted"] and len(plan["trajectory"]) == 25
        before = motion.getAngles("LArm", True)
        unconfirmed = http.post(f"{server.url}/api/link/run", json={"plan_id": plan["id"]})
        assert unconfirmed.status_code == 422 and motion.getAngles("LArm", True) == before
        stale = http.post(f"{server.url}/api/link/run", json={"plan_id": plan["id"] + 1, "confirm": True})
        assert stale.status_code == 409 and "predict again" in stale.json()["detail"]
        hand.holdArm("left", True)  # the motion cannot end before the stop, however slow this machine is
        assert http.post(f"{server.url}/api/link/run", json={"plan_id": plan["id"], "confirm": True}).json() == {
            "started": True
        }
        until(lambda: http.get(f"{server.url}/api/link").json()["motion"], "the motion shows")
        assert http.post(f"{server.url}/api/link/stop").json() == {"stopped": True}
        stopped = until(lambda: http.get(f"{server.url}/api/link").json()["last_run"], "the stopped trial")
        assert stopped["outcome"] == "stopped" and motion.getTaskList() == []
        hand.holdArm("left", False)
        again = http.post(f"{server.url}/api/link/run", json={"plan_id": plan["id"], "confirm": True})
        assert again.status_code == 409  # a plan runs once: the arm is elsewhere now
        motion.angleInterpolationWithSpeed(arm_joint_names("left"), rest_posture("left").tolist(), 1.0)
        plan = http.post(f"{server.url}/api/link/predict").json()
        http.post(f"{server.url}/api/link/run", json={"plan_id": plan["id"], "confirm": True}).raise_for_status()
        completed = until(lambda: http.get(f"{server.url}/api/link").json()["last_run"], "the completed trial")
        assert completed["outcome"] == "completed"
        runs = http.get(f"{server.url}/api/robot-runs", params={"generator_id": plan["generator_id"]}).json()
        assert [r["outcome"] for r in runs["data"]] == ["stopped", "completed"]
        assert runs["data"][1]["error_mm"] is not None and runs["data"][1]["robot"] == "virtual-pepper (NAOqi 2.5.10.7)"

        motion.angleInterpolationWithSpeed(arm_joint_names("left"), rest_posture("left").tolist(), 1.0)
        plan = http.post(f"{server.url}/api/link/predict").json()
        hand.holdArm("left", True)
        http.post(f"{server.url}/api/link/run", json={"plan_id": plan["id"], "confirm": True}).raise_for_status()
        assert http.delete(f"{server.url}/api/link").json()["connected"] is False  # mid-motion
        assert motion.getTaskList() == []  # the link's motion did not outlive it ...
        runs = http.get(f"{server.url}/api/robot-runs", params={"generator_id": plan["generator_id"]}).json()
        assert [r["outcome"] for r in runs["data"]] == ["stopped", "completed", "stopped"]  # ... and is kept
        hand.holdArm("left", False)
    finally:
        http.delete(f"{server.url}/api/link")
        session.close()
        server.stop()


def test_a_disconnect_mid_recording_keeps_the_demo_labelled_why_and_no_robot_is_said_lost(rig, robot_url):
    server, hand = rig
    http.post(f"{server.url}/api/link", json={"url": robot_url}).raise_for_status()
    http.post(f"{server.url}/api/link/compliance", json={"arm": "left", "compliant": True}).raise_for_status()
    http.post(f"{server.url}/api/link/recording", json={"arm": "left"}).raise_for_status()
    hand.guide("left", 20)
    status = http.delete(f"{server.url}/api/link").json()  # before Stop
    kept = status["last_demo"]
    assert not status["connected"] and status["error"] is None
    assert kept["interrupted"] == "disconnected while recording"
    demo = http.get(f"{server.url}/api/demos/{kept['demo_id']}").json()
    assert demo["timing"]["arrived"] == kept["samples"] and kept["samples"] + kept["gaps"] > 100
    assert "interrupted" in demo["tags"] and demo["notes"].endswith("disconnected while recording")
    assert http.get(f"{server.url}/api/demos").json()["count"] == 1


class StopHeldBridge:
    """Just enough of a Bridge for a LinkWorker: a recording whose stop, like the real one,
    takes a lock (one stop finishes the demo, another is refused ``not_recording``) and here
    waits until the test lets it go."""

    def __init__(self) -> None:
        self.recording, self.recording_arm, self.task, self.tags = True, "left", "grasp-cube", []
        self.stats = RecordingStats(7, samples=40)
        self.motion = self
        self.lock, self.stopping, self.let_go = threading.Lock(), threading.Event(), threading.Event()
        self.events: list = []

    def getAngles(self, names: str, sensors: bool) -> list[float]:  # noqa: N802 (NAOqi's name)
        return [0.0]

    def condition(self) -> dict:
        return {"stiffness": {"Head": 1.0, "LArm": 0.0, "RArm": 1.0}}

    def record_on_touch(self, notify, recorded) -> None:
        pass

    def stop_recording(self, tags, flush_timeout_s: float = 120.0, interrupted: str | None = None) -> RecordingStats:
        with self.lock:
            if not self.recording:
                raise BridgeError("not recording", code="not_recording")
            self.stopping.set()
            assert self.let_go.wait(HANG_S)
            self.recording, self.recording_arm = False, None
            self.stats.interrupted, self.stats.demo_id = interrupted, 11
            return self.stats

    def is_compliant(self, arm: str) -> bool:
        return True

    def start_recording(self, arm: str, task: str) -> RecordingStats:
        with self.lock:
            self.recording, self.recording_arm, self.stats = True, arm, RecordingStats(8)
            return self.stats

    def close(self) -> None:
        self.events.append("bridge closed")


def serve_link_on(bridge: StopHeldBridge) -> tuple[Connection, threading.Thread]:
    """A LinkWorker serving ``bridge`` on a thread: the server's end of its pipe, and the thread."""
    worker = LinkWorker(bridge, bridge.events.append, ["HeadYaw"])  # type: ignore[arg-type]
    server_end, link_end = Pipe()
    serving = threading.Thread(target=worker.serve, args=(link_end,))
    serving.start()
    return server_end, serving


def test_the_link_process_ends_only_after_the_stop_it_was_answering_has_stored_the_demo():
    bridge = StopHeldBridge()
    server_end, serving = serve_link_on(bridge)
    server_end.send(Call(1, StopRecording()))  # the page's Stop ...
    assert bridge.stopping.wait(HANG_S)
    server_end.close()  # ... and the server goes away while the demo is being finished
    bridge.let_go.set()
    serving.join()
    told = [e for e in bridge.events if not isinstance(e, State)]
    assert [type(e).__name__ for e in told] == ["Reply", "str"] and told[1] == "bridge closed"  # no Lost, no Recorded
    (reply,) = told[:1]
    assert (reply.call_id, reply.refusal) == (1, None)
    assert reply.result["demo_id"] == 11 and reply.result["interrupted"] is None


def test_a_record_asked_while_the_link_closes_is_refused_and_no_recording_outlives_the_link():
    bridge = StopHeldBridge()
    server_end, serving = serve_link_on(bridge)
    server_end.send(Call(1, Close()))  # Disconnect, finishing the recording ...
    assert bridge.stopping.wait(HANG_S)
    server_end.send(Call(2, StartRecording("left")))  # ... and Record, clicked beside it
    until(lambda: any(isinstance(e, Reply) and e.call_id == 2 for e in bridge.events), "the record answered")
    bridge.let_go.set()
    serving.join()
    replies = {e.call_id: e for e in bridge.events if isinstance(e, Reply)}
    assert replies[2].refusal == Refusal("the link is closing: connect again to record", "conflict", "conflict")
    assert replies[1].refusal is None and not bridge.recording
    recorded = [e.summary["interrupted"] for e in bridge.events if isinstance(e, Recorded)]
    assert recorded == ["disconnected while recording"]


def test_every_failure_to_reach_a_naoqi_robot_is_the_same_answer_after_the_same_wait(tmp_path):
    """No port-state oracle: a closed port, a silent listener, one speaking something else and an
    address the allow-list does not have are answered alike (the timing's spread is measured by
    bench/robot_link.py's port_scan; here, only that none is answered before the wait)."""
    server = LiveServer(
        tmp_path / "data", workers=0, view=False, robot_connect_s=3.0, robot_addresses=["127.0.0.1:*"]
    ).start()
    try:
        with listener(None) as silent, listener(b"HTTP/1.1 400 Bad Request\r\n\r\n\x00\xff" * 50) as garbage:
            urls = [
                f"tcp://127.0.0.1:{free_port()}",
                f"tcp://127.0.0.1:{silent}",
                f"tcp://127.0.0.1:{garbage}",
                "tcp://192.168.77.1:9559",  # private, but not on this server's list
                "tcp://0x7f000001:9559",
            ]
            answers = []
            for url in urls:
                started = time.monotonic()
                response = http.post(f"{server.url}/api/link", json={"url": url})
                answers.append((response.status_code, response.text, time.monotonic() - started))
        assert {(status, body) for status, body, _ in answers} == {(424, answers[0][1])}, answers
        assert "no NAOqi robot answered within 3 s" in answers[0][1]
        assert all(waited >= 3.0 for *_, waited in answers)
    finally:
        server.stop()


def test_a_link_killed_mid_recording_leaves_a_labelled_demo_a_true_state_and_the_arm_stiffened(rig, robot_url):
    server, hand = rig
    http.post(f"{server.url}/api/link", json={"url": robot_url}).raise_for_status()
    teaching = {"arm": "left", "task": "grasp-cube", "tags": ["lab-day"]}
    http.put(f"{server.url}/api/link/teaching", json=teaching).raise_for_status()
    http.post(f"{server.url}/api/link/compliance", json={"arm": "left", "compliant": True}).raise_for_status()
    http.post(f"{server.url}/api/link/recording", json={"arm": "left"}).raise_for_status()
    hand.guide("left", 20)
    until(lambda: (http.get(f"{server.url}/api/link").json()["recording"] or {}).get("samples", 0) > 10, "samples")
    os.kill(server.app.state.link.process.pid, signal.SIGKILL)
    status = until(
        lambda: (
            (s := http.get(f"{server.url}/api/link").json())["died"]
            and "stiffened" in (s["died"]["safety"] or "")
            and s
        ),
        "the recording kept and the arm stiffened over a new link",
    )
    died = status["died"]
    assert "the link process died (exit code -9)" in died["why"] and died["compliant"] == ["left"]
    assert "tagged interrupted" in died["demo"] and status["recording"] is None and status["connected"]
    demo = http.get(f"{server.url}/api/demos/{status['last_demo']['demo_id']}").json()
    assert {"interrupted", "lab-day"} <= set(demo["tags"]) and "the link process died" in demo["notes"]
    assert demo["sample_count"] > 10
    robot = connect_robot(robot_url)
    try:
        assert robot.service("ALMotion").getStiffnesses("LArm")[0] == pytest.approx(1.0)
    finally:
        robot.close()
