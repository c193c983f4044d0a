"""The server's own link to one robot: the bridge (``server.bridge``) in a process of its own,
driven from the Robot page through the API.

The link process holds the libqi session. It publishes the robot's joints STATE_HZ times a second
(and its condition: awake, autonomous life, stiffness, battery, every CONDITION_S), answers
commands (compliance, record, capture, camera, predict, run, stop), and reports what ends on its
own: a recording the robot's loss cut short, a motion that finished. It stores everything through
the server's HTTP API, as the command-line bridge does, so both share every rule of what is kept.

The server side (``RobotLink``) keeps the latest state, hands each one to its listeners (the 3D
view's twin), and turns a command into a call that waits for the link's answer.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from server.bridge import Bridge, BridgeError, RecordingStats, connect_robot
from server.robot.kinematics import ARMS, Arm
from server.robot.naoqi import RobotLogin

STATE_HZ = 25.0  # the twin's update rate
CONDITION_S = 1.0  # stiffness, battery, awake: these change slowly and cost four calls
LINK_TOKEN_ENV = "TEACHBENCH_LINK_TOKEN"
CONNECT_S = 20.0  # a robot that has not answered by then is unreachable
CALL_S = 60.0  # the longest command: finishing a recording waits for its last chunks
# Closing finishes a cut-short recording and reports a stopped trial (a flush, then the server's
# answers, which the bridge waits up to 300 s for): the link process is not ended while it may
# still be storing them.
CLOSE_S = 330.0
# The robot is unreachable, failed or did not answer: the request depended on it (424), not a
# failure of this server (a 5xx).
ROBOT_FAILED = 424
REQUEST_FAULTS = {"robot_login_refused", "robot_login_needed", "robot_certificate_unchecked", "not_a_naoqi_endpoint"}


class LinkError(RuntimeError):
    """A refusal or failure to show the user; ``status``: the HTTP status that says which, and
    ``code`` what kind of refusal it is (the server's, where the server refused)."""

    def __init__(self, message: str, status: int = 409, code: str | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.code = code


# --- the link process ---------------------------------------------------------------------------


def serve_link(conn: Connection, server_url: str, token: str | None, outbox: str) -> None:
    """The link process's body: wait for the robot's address, connect, say what was reached (or
    why not), then serve commands."""
    try:
        _, robot_url, login, insecure = conn.recv()
    except (EOFError, OSError):  # a standby the server no longer needs
        return
    send_lock = threading.Lock()

    def send(*message: Any) -> None:
        with send_lock:
            conn.send(message)

    try:
        robot = connect_robot(robot_url, attempts=2, first_wait_s=0.2, login=login, insecure=insecure)
        bridge = Bridge(robot, server_url, token, Path(outbox))
    except BridgeError as error:
        # A login or certificate the request must change is its own fault (422); the rest, the robot's.
        send("failed", str(error), 422 if error.code in REQUEST_FAULTS else ROBOT_FAILED)
        return
    try:
        facts = bridge.facts()
        facts.check_pepper()
        names = [str(n) for n in bridge.motion.getBodyNames("Body")]
        condition = bridge.condition()
    except BridgeError as error:
        send("failed", str(error), 422)
        bridge.close()
        return
    except RuntimeError as error:  # a NAOqi without the services teachbench needs
        send("failed", f"{robot_url} answered, but not as a Pepper's NAOqi does: {error}", 422)
        bridge.close()
        return
    send("connected", {"facts": asdict(facts), "condition": condition, "joint_names": names})
    LinkWorker(bridge, send, names).serve(conn)


def recording_summary(stats: RecordingStats, arm: Arm | None) -> dict:
    return {
        "recording_id": stats.recording_id,
        "arm": arm,
        "samples": stats.samples,
        "gaps": stats.gaps,
        "seconds": round(stats.last_sample - stats.started, 3) if stats.samples else 0.0,
        "achieved_hz": round(stats.achieved_hz, 2),
        "demo_id": stats.demo_id,
        "interrupted": stats.interrupted,
        "truncated": stats.truncated,
    }


class LinkWorker:
    def __init__(self, bridge: Bridge, send: Callable[..., None], names: list[str]) -> None:
        self.bridge = bridge
        self.send = send
        self.names = names
        self.stop_motion = threading.Event()
        self.running: dict | None = None  # the plan being played
        self.closing = threading.Event()
        self.ending = threading.Event()  # the link is ending the recording itself: not a lost robot
        self.answering: list[threading.Thread] = []
        self.lost: str | None = None

    def serve(self, conn: Connection) -> None:
        threading.Thread(target=self._publish, daemon=True).start()
        self.bridge.record_on_touch(
            lambda _: None, lambda stats, arm: self.send("recorded", recording_summary(stats, arm))
        )
        while not self.closing.is_set():
            try:
                if not conn.poll(0.2):
                    continue
                _, call_id, command, kwargs = conn.recv()
            except (EOFError, OSError):  # the server went away: keep what was recorded
                self._shut_down("the server's link closed")
                break
            answer = threading.Thread(target=self._answer, args=(call_id, command, kwargs), daemon=True)
            answer.start()
            self.answering = [t for t in self.answering if t.is_alive()] + [answer]
        # A command still being answered (a recording being finished) ends before the process
        # does; each is bounded by its own timeouts.
        for answer in self.answering:
            answer.join()
        if self.bridge.recording:  # one a Record beside the Disconnect started as the link ended
            self._end_recording("the link closed while recording")
        self.bridge.close()

    def _answer(self, call_id: int, command: str, kwargs: dict) -> None:
        try:
            result = getattr(self, f"do_{command}")(call_id=call_id, **kwargs)
        except BridgeError as error:
            refusal = {"detail": error.detail, "code": error.code}
            self.send("reply", call_id, False, refusal, error.status if error.status in range(400, 500) else 409)
        except LinkError as error:
            self.send("reply", call_id, False, {"detail": str(error), "code": error.code}, error.status)
        except RuntimeError as error:  # libqi: the robot refused the call or is gone
            self.send("reply", call_id, False, {"detail": f"the robot: {error}", "code": None}, ROBOT_FAILED)
        else:
            if result is not NotImplemented:  # NotImplemented: the command answers by itself
                self.send("reply", call_id, True, result, 200)

    def _publish(self) -> None:
        period, next_condition = 1.0 / STATE_HZ, 0.0
        while not self.closing.is_set():
            began = time.monotonic()
            try:
                angles = self.bridge.motion.getAngles("Body", True)
                joints = dict(zip(self.names, map(float, angles), strict=True))
                state: dict[str, Any] = {"t": time.time(), "joints": joints}
                if began >= next_condition:
                    state["condition"] = self.bridge.condition()
                    next_condition = began + CONDITION_S
            except RuntimeError as error:
                self._robot_lost(str(error))
                return
            stats = self.bridge.stats if self.bridge.recording else None
            state["recording"] = None if stats is None else recording_summary(stats, self.bridge.recording_arm)
            state["motion"] = self.running is not None
            self.send("state", state)
            if stats is not None and stats.interrupted and not self.ending.is_set():  # the sampler saw the robot go
                self._robot_lost(stats.interrupted)
                return
            time.sleep(max(0.0, began + period - time.monotonic()))

    def _robot_lost(self, why: str) -> None:
        self.lost = f"the robot was lost: {why}"
        self._end_recording(self.lost)
        self.send("lost", self.lost)
        self.closing.set()

    def _shut_down(self, why: str) -> None:
        """What the link started ends with it: its motion stopped where it is, its recording
        finished into a demo that says ``why``."""
        if self.running is not None:
            with contextlib.suppress(RuntimeError):  # a robot already gone has stopped too
                self.do_stop(call_id=0)
        self._end_recording(why)

    def _end_recording(self, why: str) -> None:
        """A recording cut short keeps its samples: finished into a demo tagged interrupted."""
        self.ending.set()
        arm = self.bridge.recording_arm
        try:
            stats = self.bridge.stop_recording(self.bridge.tags, flush_timeout_s=30.0, interrupted=why)
            self.send("recorded", recording_summary(stats, arm))
        except BridgeError as error:
            if error.code != "not_recording":  # not recording, or a stop that came first has it
                self.send("recorded", {"error": f"the recording could not be finished: {error}"})

    # --- commands: do_<name>(call_id, **kwargs) -> answer ----------------------------------------

    def do_compliance(self, call_id: int, arm: Arm, compliant: bool) -> dict:
        if not compliant and self.bridge.recording_arm == arm:
            raise LinkError(f"the {arm} arm is being recorded: stop the recording first")
        self.bridge.set_compliant(arm, compliant)
        return {"arm": arm, "compliant": self.bridge.is_compliant(arm)}

    def do_teaching(self, call_id: int, task: str, tags: list[str]) -> dict:
        """What the next demos get, recorded from the page or by touching a hand's back."""
        self.bridge.task, self.bridge.tags = task, tags
        return {"task": task, "tags": tags}

    def do_record(self, call_id: int, arm: Arm) -> dict:
        if self.ending.is_set():
            raise LinkError("the link is closing: connect again to record")
        if self.running is not None:
            raise LinkError("a motion is running on the robot: stop it first")
        if not self.bridge.is_compliant(arm):
            raise LinkError(f"the {arm} arm is stiff: make it compliant first, then guide it")
        stats = self.bridge.start_recording(arm, self.bridge.task)
        return recording_summary(stats, arm)

    def do_stop_recording(self, call_id: int) -> dict:
        arm = self.bridge.recording_arm
        stats = self.bridge.stop_recording(self.bridge.tags)
        return recording_summary(stats, arm)

    def do_capture(self, call_id: int, arm: Arm, allow_duplicate: bool) -> dict:
        return self.bridge.capture_target(arm, allow_duplicate)

    def do_add_view(self, call_id: int, target_id: int) -> dict:
        return self.bridge.add_view(target_id)

    def do_sight(self, call_id: int) -> dict:
        """The mouth camera's picture (PNG) with the head angles and both arms' joints it goes with."""
        from server.robot.vision import encode_png

        pitch, yaw = self.bridge.head_angles()
        arms = {arm: self.bridge.arm_angles(arm).tolist() for arm in ARMS}
        return {"png": encode_png(self.bridge.camera_image()), "head": [pitch, yaw], "arms": arms}

    def do_predict(self, call_id: int) -> dict:
        return self.bridge.predict()

    def do_run(self, call_id: int, plan: dict) -> Any:
        """Play the plan; the answer comes once the motion has started (or was refused), and
        ``ran`` reports the trial when it ends."""
        if self.running is not None:
            raise LinkError("a motion is already running on the robot")
        if self.bridge.recording:
            raise LinkError("a demo is being recorded: stop it first")
        self.running = plan
        self.stop_motion.clear()
        started = threading.Event()

        def on_start() -> None:
            started.set()
            self.send("reply", call_id, True, {"started": True}, 200)

        try:
            result = self.bridge.replay(
                plan["arm"], np.array(plan["trajectory"]), plan["duration_s"], self.stop_motion, on_start
            )
            outcome = "stopped" if result["stopped"] else "completed"
            try:
                run = self.bridge.report_run(plan, outcome)
                self.send("ran", {"outcome": outcome, "run": run})
            except BridgeError as error:
                self.send("ran", {"outcome": outcome, "error": f"the trial could not be stored: {error}"})
        except (BridgeError, RuntimeError):
            if not started.is_set():
                raise  # refused before it moved: the caller hears why
            self.send("ran", {"outcome": "failed", "error": "the motion failed on the robot"})
        finally:
            self.running = None
        return NotImplemented

    def do_stop(self, call_id: int) -> dict:
        """Stop at once: every motion on the arms and head is killed where it is."""
        self.stop_motion.set()
        self.bridge.stop_motion()
        return {"stopped": True}

    def do_close(self, call_id: int) -> dict:
        self._shut_down("disconnected while recording")
        self.closing.set()
        return {"closed": True}


# --- the server side --------------------------------------------------------------------------


def start_link_process(server_url: str, token: str | None, outbox: Path) -> tuple[subprocess.Popen, Connection]:
    """``python -m server.robot_link`` on one end of a socket pair, waiting for an address: a
    process of its own that imports only what the bridge needs (a multiprocessing child would
    import the server's main module again), and ends when the server's end closes, whether the
    server stops or is killed. The token goes in its environment, never in the process list."""
    ours, theirs = socket.socketpair()
    env = {**os.environ, LINK_TOKEN_ENV: token or ""}
    command = [sys.executable, "-m", "server.robot_link", str(theirs.fileno()), server_url, str(outbox)]
    process = subprocess.Popen(command, pass_fds=[theirs.fileno()], env=env)
    theirs.close()
    return process, Connection(ours.detach())


def ended(process: subprocess.Popen, wait_s: float) -> None:
    """Give the process ``wait_s`` to end on its own, then end it."""
    try:
        process.wait(wait_s)
    except subprocess.TimeoutExpired:
        process.terminate()
        process.wait(5)


class RobotLink:
    """One robot per server: its link process, the latest state and the teaching session."""

    def __init__(self, server_url: str, token: str | None, outbox: Path) -> None:
        self.server_url = server_url
        self.token = token
        self.outbox = outbox
        self.lock = threading.RLock()
        self.listeners: list[Callable[[dict[str, float]], None]] = []  # each state's joints
        self.process: subprocess.Popen | None = None
        self.conn: Connection | None = None
        self.pending: dict[int, tuple[threading.Event, list]] = {}
        self.ids = itertools.count(1)
        self.plans = itertools.count(1)
        self.teaching: dict[str, Any] = {"arm": "left", "task": "grasp-cube", "tags": []}
        self.spare: tuple[subprocess.Popen, Connection] | None = None
        self._reset(error=None)

    def _reset(self, error: str | None) -> None:
        self.url: str | None = None
        self.facts: dict | None = None
        self.condition: dict | None = None
        self.joint_names: list[str] = []
        self.joints: dict[str, float] = {}
        self.state_at: float | None = None  # the robot's clock (time.time) of the last state
        self.states = 0
        self.recording: dict | None = None
        self.motion = False
        self.compliant: dict[str, bool] = dict.fromkeys(ARMS, False)
        self.plan: dict | None = None
        self.last_demo: dict | None = None
        self.last_run: dict | None = None
        self.error = error

    @property
    def connected(self) -> bool:
        return self.facts is not None and self.process is not None and self.process.poll() is None

    def standby(self) -> tuple[subprocess.Popen, Connection]:
        """A link process started ahead, waiting for an address: starting one takes seconds of
        imports, which the Robot page's first look at the state (this) starts, so that Connect
        only has to reach the robot."""
        with self.lock:
            if self.spare is None or self.spare[0].poll() is not None:
                self.spare = start_link_process(self.server_url, self.token, self.outbox)
            return self.spare

    def status(self) -> dict:
        with self.lock:
            if not self.connected:
                self.standby()
            return {
                "connected": self.connected,
                "url": self.url,
                "facts": self.facts,
                "condition": self.condition,
                "joints": self.joints,
                "state_age_s": None if self.state_at is None else max(0.0, time.time() - self.state_at),
                "states": self.states,
                "recording": self.recording,
                "motion": self.motion,
                "compliant": self.compliant,
                "plan": None if self.plan is None else {k: v for k, v in self.plan.items() if k != "trajectory"},
                "last_demo": self.last_demo,
                "last_run": self.last_run,
                "error": self.error,
                "teaching": self.teaching,
            }

    def connect(self, url: str, login: RobotLogin | None = None, insecure: bool = False) -> dict:
        """Start the link process and wait until it says what it reached; LinkError (nothing
        kept) when the robot is unreachable (424), not a Pepper, refuses the login or has a
        certificate nobody vouches for without ``insecure`` (422). The password is not kept."""
        with self.lock:
            if self.connected:
                raise LinkError(f"already connected to {self.url}: disconnect first")
            self._reset(error=None)
            process, parent = self.standby()
            self.spare = None
            parent.send(("connect", url, login, insecure))
            if not parent.poll(CONNECT_S):
                process.terminate()
                raise LinkError(f"no answer from {url} within {CONNECT_S:.0f} s", ROBOT_FAILED)
            try:
                message = parent.recv()
            except EOFError:
                raise LinkError(f"the link to {url} ended before it connected", ROBOT_FAILED) from None
            if message[0] == "failed":
                ended(process, 5)
                raise LinkError(message[1], message[2])
            self.process, self.conn, self.url = process, parent, url
            self.facts, self.condition = message[1]["facts"], message[1]["condition"]
            self.joint_names = message[1]["joint_names"]
            threading.Thread(target=self._read, args=(parent, process), daemon=True).start()
        self.call("teaching", task=self.teaching["task"], tags=self.teaching["tags"])
        return self.status()

    def disconnect(self) -> dict:
        """Stop the link; a recording in progress is finished into a demo tagged interrupted."""
        with self.lock:
            process = self.process
            if process is None or not self.connected:
                raise LinkError("not connected to a robot")
        with contextlib.suppress(LinkError):  # gone already: what it had sent is kept
            self.call("close", timeout_s=CLOSE_S)
        ended(process, CLOSE_S)  # it ends once what it was answering is stored (a stopped trial)
        with self.lock:
            last_demo = self.last_demo
            self._forget_process()
            self._reset(error=None)
            self.last_demo = last_demo
        return self.status()

    def _forget_process(self) -> None:
        self.process, self.conn = None, None
        for done, slot in self.pending.values():
            slot.append((False, {"detail": "the link to the robot closed", "code": None}, ROBOT_FAILED))
            done.set()
        self.pending.clear()

    def close(self) -> None:
        if self.connected:
            self.disconnect()
        with self.lock:
            if self.spare is not None:
                self.spare[1].close()  # the standby hears EOF and ends
                ended(self.spare[0], 5)
                self.spare = None

    def call(self, command: str, timeout_s: float = CALL_S, **kwargs: Any) -> Any:
        """Send a command to the link process and wait for its answer; LinkError when it refuses."""
        with self.lock:
            if not self.connected or self.conn is None:
                raise LinkError("not connected to a robot: connect first")
            call_id = next(self.ids)
            done, slot = threading.Event(), list[tuple]()
            self.pending[call_id] = (done, slot)
            self.conn.send(("call", call_id, command, kwargs))
        if not done.wait(timeout_s):
            with self.lock:
                self.pending.pop(call_id, None)
            raise LinkError(f"the robot did not answer {command} within {timeout_s:.0f} s", ROBOT_FAILED)
        ok, payload, status = slot[0]
        if not ok:
            raise LinkError(payload["detail"], status, payload["code"])
        return payload

    def _read(self, conn: Connection, process: subprocess.Popen) -> None:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                with self.lock:
                    if self.process is process:  # not a disconnect asked for
                        self._forget_process()
                        self.facts = None
                        self.error = self.error or "the link process ended"
                return
            self._take(message)

    def _take(self, message: tuple) -> None:
        kind = message[0]
        if kind == "reply":
            _, call_id, ok, payload, status = message
            with self.lock:
                waiting = self.pending.pop(call_id, None)
            if waiting is not None:
                waiting[1].append((ok, payload, status))
                waiting[0].set()
            return
        with self.lock:
            if kind == "state":
                state = message[1]
                self.joints, self.state_at, self.states = state["joints"], state["t"], self.states + 1
                self.recording, self.motion = state["recording"], state["motion"]
                self.condition = state.get("condition", self.condition)
                if "condition" in state:
                    stiffness = state["condition"]["stiffness"]
                    self.compliant = {arm: stiffness[c] < 0.05 for arm, c in (("left", "LArm"), ("right", "RArm"))}
                listeners, joints = list(self.listeners), self.joints
            elif kind == "recorded":
                self.last_demo, self.recording = message[1], None
                return
            elif kind == "ran":
                self.last_run, self.motion = message[1], False
                return
            elif kind == "lost":
                self.error = message[1]
                return
            else:
                return
        for listener in listeners:
            listener(joints)

    # --- what the Robot page does -----------------------------------------------------------------

    def set_teaching(self, arm: Arm, task: str, tags: list[str]) -> dict:
        if self.connected:
            self.call("teaching", task=task, tags=tags)
        with self.lock:
            self.teaching = {"arm": arm, "task": task, "tags": tags}
            return self.teaching

    def set_compliance(self, arm: Arm, compliant: bool) -> dict:
        answer = self.call("compliance", arm=arm, compliant=compliant)
        with self.lock:
            self.compliant[arm] = answer["compliant"]
        return answer

    def start_recording(self, arm: Arm) -> dict:
        answer = self.call("record", arm=arm)
        with self.lock:
            self.recording = answer
        return answer

    def stop_recording(self) -> dict:
        with self.lock:
            if self.recording is None:
                raise LinkError("not recording")
        answer = self.call("stop_recording")
        with self.lock:
            self.last_demo, self.recording = answer, None
        return answer

    def forget_last_demo(self) -> int:
        with self.lock:
            if self.last_demo is None or self.last_demo.get("demo_id") is None:
                raise LinkError("no demo recorded on the robot since connecting")
            demo_id = self.last_demo["demo_id"]
            self.last_demo = None
            return demo_id

    def predict(self) -> dict:
        """A plan from what the robot sees now, kept until it is run or replaced."""
        plan = self.call("predict")
        with self.lock:
            self.plan = {**plan, "id": next(self.plans)}
            return self.plan

    def plan_to_run(self, plan_id: int) -> dict:
        """The kept plan ``plan_id`` if it may run; LinkError when it is not the latest or the
        safety filter refused it."""
        with self.lock:
            plan = self.plan
            if plan is None or plan["id"] != plan_id:
                raise LinkError(f"plan {plan_id} is not the latest prediction: predict again", 409)
            if not plan["safety"].get("accepted", False):
                raise LinkError("the safety filter refused this plan: " + "; ".join(plan["safety"].get("reasons", [])))
            return plan

    def run(self, plan_id: int) -> dict:
        """Play the kept plan on the robot (the caller has had the user confirm it)."""
        answer = self.call("run", plan=self.plan_to_run(plan_id))
        with self.lock:
            self.motion, self.plan, self.last_run = True, None, None
        return answer

    def stop_motion(self) -> dict:
        return self.call("stop", timeout_s=5.0)


if __name__ == "__main__":  # the link process: FD SERVER_URL OUTBOX (start_link_process)
    serve_link(Connection(int(sys.argv[1])), sys.argv[2], os.environ.get(LINK_TOKEN_ENV) or None, sys.argv[3])
