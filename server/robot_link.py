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
import json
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

import httpx
import numpy as np

from server.bridge import Bridge, BridgeError, ChunkOutbox, RecordingStats, ServerApi, connect_robot
from server.config import DEFAULT_ROBOT_ADDRESSES
from server.core.errors import Conflict, Forbidden, Invalid, Refused, RobotFailed, Throttled
from server.core.files import atomic_write
from server.core.roles import Principal, Role
from server.core.throttle import Backoff
from server.link_protocol import (
    ERRORS,
    AddView,
    Call,
    CaptureTarget,
    Close,
    Command,
    Connect,
    Connected,
    Failed,
    Lost,
    Predict,
    Ran,
    Recorded,
    Refusal,
    RefusalKind,
    Reply,
    Run,
    SetCompliance,
    SetTeaching,
    Sight,
    StartRecording,
    State,
    StopMotion,
    StopRecording,
    refusal_of_server_status,
)
from server.robot.addresses import AllowedAddresses, parse_allowed, resolve_allowed
from server.robot.kinematics import ARMS, Arm
from server.robot.naoqi import RobotLogin, parse_endpoint

STATE_HZ = 25.0  # the twin's update rate
ALLOWED_FILE = "robot-addresses.json"  # the admin's allow-list, in the data folder: it wins over the setting
CONDITION_S = 1.0  # stiffness, battery, awake: these change slowly and cost four calls
CONNECT_S = 10.0  # a robot that has not answered by then is unreachable (Settings.robot_connect_s)
CALL_S = 60.0  # the longest command: finishing a recording waits for its last chunks
# Closing finishes a cut-short recording and reports a stopped trial (a flush, then the server's
# answers, which the bridge waits up to 300 s for): the link process is not ended while it may
# still be storing them.
CLOSE_S = 330.0
# A connect the request must change (the login, the certificate, the address's protocol): the
# request's fault (invalid); every other failure to connect is the robot's (robot_failed).
REQUEST_FAULTS = {"robot_login_refused", "robot_login_needed", "robot_certificate_unchecked", "not_a_naoqi_endpoint"}
UNREACHED = "robot_unreachable"
KIND_OF_ERROR: dict[type[Exception], RefusalKind] = {error: kind for kind, error in ERRORS.items()}


def refusal_of(error: Exception) -> Refusal:
    """What the link answers for an error raised while answering a command."""
    if isinstance(error, BridgeError):  # the server's own API refused, or the bridge did
        return refusal_of_server_status(error.detail, error.status, error.code)
    if isinstance(error, Refused):
        return Refusal(str(error), KIND_OF_ERROR[type(error)], error.code)
    return Refusal(f"the robot: {error}", "robot_failed")  # libqi: the robot refused the call or is gone


# --- the link process ---------------------------------------------------------------------------


def serve_link(conn: Connection, server_url: str, outbox: str) -> None:
    """The link process's body: wait for the robot's address, connect, say what was reached (or
    why not), then serve commands."""
    try:
        asked: Connect = conn.recv()
    except (EOFError, OSError):  # a standby the server no longer needs
        return
    send_lock = threading.Lock()

    def send(message: Any) -> None:
        with send_lock:
            conn.send(message)

    try:
        robot = connect_robot(asked.url, attempts=2, first_wait_s=0.2, login=asked.login, insecure=asked.insecure)
        bridge = Bridge(robot, server_url, asked.token, Path(outbox))
    except BridgeError as error:
        kind: RefusalKind = "invalid" if error.code in REQUEST_FAULTS else "robot_failed"
        send(Failed(Refusal(str(error), kind, error.code)))
        return
    try:
        facts = bridge.facts()
        facts.check_pepper()
        names = [str(n) for n in bridge.motion.getBodyNames("Body")]
        condition = bridge.condition()
    except BridgeError as error:
        send(Failed(Refusal(str(error), "invalid", error.code)))
        bridge.close()
        return
    except RuntimeError as error:  # a NAOqi without the services teachbench needs
        send(Failed(Refusal(f"{asked.url} answered, but not as a Pepper's NAOqi does: {error}", "invalid")))
        bridge.close()
        return
    send(Connected(asdict(facts), condition, names))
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
        "practice": stats.practice,
    }


class LinkWorker:
    """The link process's side: each command to its handler, answered on a thread of its own (a
    recording being finished must not hold a Stop up)."""

    def __init__(self, bridge: Bridge, send: Callable[[Any], None], names: list[str]) -> None:
        self.bridge = bridge
        self.send = send
        self.names = names
        self.stop_motion = threading.Event()
        self.running: dict | None = None  # the plan being played
        self.closing = threading.Event()
        self.ending = threading.Event()  # the link is ending the recording itself: not a lost robot
        self.answering: list[threading.Thread] = []
        self.lost: str | None = None
        self.handlers: dict[type[Command], Callable[[int, Any], Any]] = {
            SetCompliance: self.do_compliance,
            SetTeaching: self.do_teaching,
            StartRecording: self.do_record,
            StopRecording: self.do_stop_recording,
            CaptureTarget: self.do_capture,
            AddView: self.do_add_view,
            Sight: self.do_sight,
            Predict: self.do_predict,
            Run: self.do_run,
            StopMotion: self.do_stop,
            Close: self.do_close,
        }

    def serve(self, conn: Connection) -> None:
        threading.Thread(target=self._publish, daemon=True).start()
        self.bridge.record_on_touch(
            lambda _: None, lambda stats, arm: self.send(Recorded(recording_summary(stats, arm)))
        )
        while not self.closing.is_set():
            try:
                if not conn.poll(0.2):
                    continue
                call: Call = conn.recv()
            except (EOFError, OSError):  # the server went away: keep what was recorded
                self._shut_down("the server's link closed")
                break
            answer = threading.Thread(target=self._answer, args=(call,), daemon=True)
            answer.start()
            self.answering = [t for t in self.answering if t.is_alive()] + [answer]
        # A command still being answered (a recording being finished) ends before the process
        # does; each is bounded by its own timeouts.
        for answer in self.answering:
            answer.join()
        if self.bridge.recording:  # one a Record beside the Disconnect started as the link ended
            self._end_recording("the link closed while recording")
        self.bridge.close()

    def _answer(self, call: Call) -> None:
        try:
            result = self.handlers[type(call.command)](call.call_id, call.command)
        except (BridgeError, Refused, RuntimeError) as error:
            self.send(Reply(call.call_id, refusal=refusal_of(error)))
        else:
            if result is not NotImplemented:  # NotImplemented: the command answers by itself
                self.send(Reply(call.call_id, result))

    def _publish(self) -> None:
        period, next_condition = 1.0 / STATE_HZ, 0.0
        while not self.closing.is_set():
            began = time.monotonic()
            try:
                angles = self.bridge.motion.getAngles("Body", True)
                joints = dict(zip(self.names, map(float, angles), strict=True))
                condition = None
                if began >= next_condition:
                    condition = self.bridge.condition()
                    next_condition = began + CONDITION_S
            except RuntimeError as error:
                self._robot_lost(str(error))
                return
            stats = self.bridge.stats if self.bridge.recording else None
            recording = None if stats is None else recording_summary(stats, self.bridge.recording_arm)
            self.send(State(time.time(), joints, recording, self.running is not None, condition))
            if stats is not None and stats.interrupted and not self.ending.is_set():  # the sampler saw the robot go
                self._robot_lost(stats.interrupted)
                return
            time.sleep(max(0.0, began + period - time.monotonic()))

    def _robot_lost(self, why: str) -> None:
        self.lost = f"the robot was lost: {why}"
        self._end_recording(self.lost)
        self.send(Lost(self.lost))
        self.closing.set()

    def _shut_down(self, why: str) -> None:
        """What the link started ends with it: its motion stopped where it is, its recording
        finished into a demo that says ``why``."""
        if self.running is not None:
            with contextlib.suppress(RuntimeError):  # a robot already gone has stopped too
                self.do_stop(0, StopMotion())
        self._end_recording(why)

    def _end_recording(self, why: str) -> None:
        """A recording cut short keeps its samples: finished into a demo tagged interrupted."""
        self.ending.set()
        arm = self.bridge.recording_arm
        try:
            stats = self.bridge.stop_recording(self.bridge.tags, flush_timeout_s=30.0, interrupted=why)
            self.send(Recorded(recording_summary(stats, arm)))
        except BridgeError as error:
            if error.code != "not_recording":  # not recording, or a stop that came first has it
                self.send(Recorded({"error": f"the recording could not be finished: {error}"}))

    # --- commands: do_<name>(call_id, command) -> answer -------------------------------------------

    def do_compliance(self, call_id: int, command: SetCompliance) -> dict:
        arm = command.arm
        if not command.compliant and self.bridge.recording_arm == arm:
            raise Conflict(f"the {arm} arm is being recorded: stop the recording first")
        self.bridge.set_compliant(arm, command.compliant)
        return {"arm": arm, "compliant": self.bridge.is_compliant(arm)}

    def do_teaching(self, call_id: int, command: SetTeaching) -> dict:
        """What the next demos get, recorded from the page or by touching a hand's back."""
        self.bridge.task, self.bridge.tags = command.task, command.tags
        return {"task": command.task, "tags": command.tags}

    def do_record(self, call_id: int, command: StartRecording) -> dict:
        arm = command.arm
        if self.ending.is_set():
            raise Conflict("the link is closing: connect again to record")
        if self.running is not None:
            raise Conflict("a motion is running on the robot: stop it first")
        if not self.bridge.is_compliant(arm):
            raise Conflict(f"the {arm} arm is stiff: make it compliant first, then guide it")
        stats = self.bridge.start_recording(arm, self.bridge.task, command.correcting, command.practice)
        return recording_summary(stats, arm)

    def do_stop_recording(self, call_id: int, command: StopRecording) -> dict:
        arm = self.bridge.recording_arm
        stats = self.bridge.stop_recording(self.bridge.tags)
        return recording_summary(stats, arm)

    def do_capture(self, call_id: int, command: CaptureTarget) -> dict:
        return self.bridge.capture_target(command.arm, command.allow_duplicate)

    def do_add_view(self, call_id: int, command: AddView) -> dict:
        return self.bridge.add_view(command.target_id)

    def do_sight(self, call_id: int, command: Sight) -> dict:
        """The mouth camera's picture (PNG) with the head angles and both arms' joints it goes with."""
        from server.robot.vision import encode_png

        pitch, yaw = self.bridge.head_angles()
        arms = {arm: self.bridge.arm_angles(arm).tolist() for arm in ARMS}
        return {"png": encode_png(self.bridge.camera_image()), "head": [pitch, yaw], "arms": arms}

    def do_predict(self, call_id: int, command: Predict) -> dict:
        return self.bridge.predict()

    def do_run(self, call_id: int, command: Run) -> Any:
        """Play the plan; the answer comes once the motion has started (or was refused), and
        ``Ran`` reports the trial when it ends."""
        plan = command.plan
        if self.running is not None:
            raise Conflict("a motion is already running on the robot")
        if self.bridge.recording:
            raise Conflict("a demo is being recorded: stop it first")
        self.running = plan
        self.stop_motion.clear()
        started = threading.Event()

        def on_start() -> None:
            started.set()
            self.send(Reply(call_id, {"started": True}))

        try:
            result = self.bridge.replay(
                plan["arm"], np.array(plan["trajectory"]), plan["duration_s"], self.stop_motion, on_start
            )
            outcome = "stopped" if result["stopped"] else "completed"
            try:
                run = self.bridge.report_run(plan, outcome, result)
                self.send(Ran({"outcome": outcome, "run": run}))
            except BridgeError as error:
                self.send(Ran({"outcome": outcome, "error": f"the trial could not be stored: {error}"}))
        except (BridgeError, RuntimeError):
            if not started.is_set():
                raise  # refused before it moved: the caller hears why
            self.send(Ran({"outcome": "failed", "error": "the motion failed on the robot"}))
        finally:
            self.running = None
        return NotImplemented

    def do_stop(self, call_id: int, command: StopMotion) -> dict:
        """Stop at once: every motion on the arms and head is killed where it is."""
        self.stop_motion.set()
        self.bridge.stop_motion()
        return {"stopped": True}

    def do_close(self, call_id: int, command: Close) -> dict:
        self._shut_down("disconnected while recording")
        self.closing.set()
        return {"closed": True}


# --- the server side --------------------------------------------------------------------------


def start_link_process(server_url: str, outbox: Path) -> tuple[subprocess.Popen, Connection]:
    """``python -m server.robot_link`` on one end of a socket pair, waiting for an address: a
    process of its own that imports only what the bridge needs (a multiprocessing child would
    import the server's main module again), and ends when the server's end closes, whether the
    server stops or is killed. Its credentials come with the address it is sent, over the socket."""
    ours, theirs = socket.socketpair()
    command = [sys.executable, "-m", "server.robot_link", str(theirs.fileno()), server_url, str(outbox)]
    process = subprocess.Popen(command, pass_fds=[theirs.fileno()])
    theirs.close()
    return process, Connection(ours.detach())


def _resolved_within(host: str, port: int, allowed: AllowedAddresses, deadline: float):
    """``resolve_allowed``, given up at ``deadline`` (a name server that does not answer)."""
    found: list = []

    def look_up() -> None:
        try:
            found.append(resolve_allowed(host, port, allowed))
        except Exception:  # whatever a resolver raises is one more way of not reaching a robot
            found.append(None)

    lookup = threading.Thread(target=look_up, daemon=True)
    lookup.start()
    lookup.join(max(0.0, deadline - time.monotonic()))
    return found[0] if found else None


def allowed_entries(data_dir: Path, configured: list[str]) -> list[str]:
    """The addresses the link may reach: the admin's list if one was set (``RobotLink.set_allowed``),
    else ``configured`` (TEACHBENCH_ROBOT_ADDRESSES)."""
    written = data_dir / ALLOWED_FILE
    return json.loads(written.read_text()) if written.is_file() else list(configured)


def ended(process: subprocess.Popen, wait_s: float) -> None:
    """Give the process ``wait_s`` to end on its own, then end it."""
    try:
        process.wait(wait_s)
    except subprocess.TimeoutExpired:
        process.terminate()
        process.wait(5)


class RobotLink:
    """One robot per server: its link process, the latest state and the teaching session."""

    def __init__(
        self,
        server_url: str,
        outbox: Path,
        allowed: list[str] | None = None,
        connect_s: float = CONNECT_S,
    ) -> None:
        self.server_url = server_url
        self.outbox = outbox
        self.allowed_entries = list(DEFAULT_ROBOT_ADDRESSES) if allowed is None else list(allowed)
        self.allowed = parse_allowed(self.allowed_entries)
        self.connect_s = connect_s
        self.connects = Backoff("robot connects")
        self.lock = threading.RLock()
        self.listeners: list[Callable[[dict[str, float]], None]] = []  # each state's joints
        self.process: subprocess.Popen | None = None
        self.conn: Connection | None = None
        self.pending: dict[int, tuple[threading.Event, list[Reply]]] = {}
        self.ids = itertools.count(1)
        self.plans = itertools.count(1)
        self.teaching: dict[str, Any] = {"arm": "left", "task": "grasp-cube", "tags": []}
        self.spare: tuple[subprocess.Popen, Connection] | None = None
        self.ending_process: subprocess.Popen | None = None  # the link process a disconnect is ending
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
        self.died: dict[str, Any] | None = None  # how the last link process died, what was done about it
        self.login: RobotLogin | None = None  # in memory only while connected: a dead link's safety reconnect needs it
        self.insecure = False
        # Who connected: the link's recordings, targets and runs are theirs, stored with ``credential``.
        self.operator: Principal | None = None
        self.credential: str | None = None

    @property
    def connected(self) -> bool:
        return self.facts is not None and self.process is not None and self.process.poll() is None

    def standby(self) -> tuple[subprocess.Popen, Connection]:
        """A link process started ahead, waiting for an address: starting one takes seconds of
        imports, which the Robot page's first look at the state (this) starts, so that Connect
        only has to reach the robot."""
        with self.lock:
            if self.spare is None or self.spare[0].poll() is not None:
                self.spare = start_link_process(self.server_url, self.outbox)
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
                "died": self.died,
                "teaching": self.teaching,
                "operator": None if self.operator is None else self.operator.name,
            }

    def connect(
        self,
        url: str,
        operator: Principal,
        credential: str | None,
        login: RobotLogin | None = None,
        insecure: bool = False,
        client: str = "unknown",
    ) -> dict:
        """Start the link process and wait until it says what it reached; refused (nothing kept)
        when the robot is unreachable (RobotFailed), not a Pepper, refuses the login or has a
        certificate nobody vouches for without ``insecure`` (Invalid). The password is not kept.
        The link acts for ``operator``: what it stores is theirs, sent with ``credential`` (their
        bearer token for the API; None where the API needs none).

        The server's network is not the client's to map: only an address the allow-list has is
        reached (``server.robot.addresses``), and every failure to reach a NAOqi robot, whether
        the address is not allowed, unknown, closed, silent or speaks something else, is the same
        answer after the same ``connect_s``. Each client's failed connects back off as wrong
        tokens do."""
        wait = self.connects.wait_s(client)
        if wait > 0:
            raise Throttled(f"too many robot connects from {client}: try again in {wait:.0f} s", wait)
        started = time.monotonic()
        with self.lock:
            if self.connected:
                raise Conflict(f"already connected to {self.url}: disconnect first")
            self._reset(error=None)
            reached = self._reach(url, login, insecure, credential, started + self.connect_s)
            if reached is None:
                self.connects.failed(client)
                time.sleep(max(0.0, started + self.connect_s - time.monotonic()))
                raise RobotFailed(
                    # Not even the address: the answer for every address it could be is this one.
                    f"no NAOqi robot answered within {self.connect_s:g} s: check the address, that the robot is "
                    "on, and that the server's TEACHBENCH_ROBOT_ADDRESSES allows it",
                    UNREACHED,
                )
            process, parent, message = reached
            self.connects.succeeded(client)
            self.process, self.conn, self.url, self.login, self.insecure = process, parent, url, login, insecure
            self.operator, self.credential = operator, credential
            self.facts, self.condition, self.joint_names = message.facts, message.condition, message.joint_names
            threading.Thread(target=self._read, args=(parent, process), daemon=True).start()
        self.call(SetTeaching(self.teaching["task"], self.teaching["tags"]))
        return self.status()

    def _reach(
        self, url: str, login: RobotLogin | None, insecure: bool, credential: str | None, deadline: float
    ) -> tuple[subprocess.Popen, Connection, Connected] | None:
        """The link process connected to the robot at ``url``'s allowed address, or None for every
        way of not reaching a NAOqi robot; a NAOqi that refuses (the login, the certificate) or is
        no Pepper raises its refusal."""
        try:
            secure, host, port = parse_endpoint(url)
        except ValueError as error:  # the request's shape: said at once, no address was tried
            raise Invalid(str(error), "not_a_naoqi_endpoint") from None
        address = _resolved_within(host, port, self.allowed, deadline)
        if address is None:
            return None
        written = f"[{address}]" if address.version == 6 else str(address)
        target = f"{'tcps' if secure else 'tcp'}://{written}:{port}"
        process, parent = self.standby()
        self.spare = None
        message: Connected | Failed | None = None
        try:
            parent.send(Connect(target, login, insecure, credential))
            answered = parent.poll(max(0.0, deadline - time.monotonic()))
        except OSError:  # the standby ended before it was asked (its pipe is closed)
            answered = False
        if answered:
            with contextlib.suppress(EOFError, OSError):
                message = parent.recv()
        if isinstance(message, Connected):
            return process, parent, message
        # Ended off the request's time: how long a process takes to end must not tell anything.
        threading.Thread(target=ended, args=(process, 0 if message is None else 5), daemon=True).start()
        if isinstance(message, Failed) and message.refusal.kind != "robot_failed":
            raise message.refusal.error()
        return None

    def set_allowed(self, entries: list[str]) -> None:
        """Replace the addresses the link may reach (ValueError naming an entry that is none);
        written beside the data, so a restart keeps the admin's list over the setting's."""
        allowed = parse_allowed(entries)
        written = self.outbox.parent / ALLOWED_FILE
        atomic_write(written, json.dumps(entries, indent=1).encode())
        with self.lock:
            self.allowed, self.allowed_entries = allowed, list(entries)

    def check_operator(self, by: Principal, admin_too: bool = False) -> None:
        """Forbidden unless ``by`` connected the link (or, ``admin_too``, is an admin): what the
        link records, captures and runs is kept as its operator's."""
        with self.lock:
            operator = self.operator
        if operator is None or operator.name == by.name or (admin_too and by.may(Role.admin)):
            return
        raise Forbidden(
            f"the robot link is {operator.name}'s: what it records is kept as theirs; "
            "they disconnect, then you connect as yourself"
        )

    def disconnect(self) -> dict:
        """Stop the link; a recording in progress is finished into a demo tagged interrupted."""
        with self.lock:
            process = self.process
            if process is None or not self.connected:
                raise Conflict("not connected to a robot")
            self.ending_process = process  # its end, when it comes, was asked for: not a death to put right
        with contextlib.suppress(Refused):  # gone already: what it had sent is kept
            self.call(Close(), timeout_s=CLOSE_S)
        ended(process, CLOSE_S)  # it ends once what it was answering is stored (a stopped trial)
        with self.lock:
            last_demo = self.last_demo
            self._forget_process()
            self._reset(error=None)
            self.last_demo = last_demo
        return self.status()

    def _forget_process(self) -> None:
        self.process, self.conn = None, None
        for call_id, (done, slot) in self.pending.items():
            slot.append(Reply(call_id, refusal=Refusal("the link to the robot closed", "robot_failed")))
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

    def call(self, command: Command, timeout_s: float = CALL_S) -> Any:
        """Send a command to the link process and wait for its answer; the refusal's domain error
        when it refuses."""
        with self.lock:
            if not self.connected or self.conn is None:
                raise Conflict("not connected to a robot: connect first")
            call_id = next(self.ids)
            done, slot = threading.Event(), list[Reply]()
            self.pending[call_id] = (done, slot)
            self.conn.send(Call(call_id, command))
        if not done.wait(timeout_s):
            with self.lock:
                self.pending.pop(call_id, None)
            raise RobotFailed(f"the robot did not answer {type(command).__name__} within {timeout_s:.0f} s")
        reply = slot[0]
        if reply.refusal is not None:
            raise reply.refusal.error()
        return reply.result

    def _read(self, conn: Connection, process: subprocess.Popen) -> None:
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                with self.lock:
                    if self.process is not process:
                        return
                    if self.ending_process is process:  # a disconnect asked for: its Close hears the end
                        self._forget_process()
                        return
                    recording = self.recording
                    again = (self.url, self.operator, self.credential, self.login, self.insecure)
                    limp = [arm for arm, compliant in self.compliant.items() if compliant]
                    self._forget_process()
                    self.facts, self.recording, self.motion = None, None, False
                    why = f"the link process died (exit code {process.wait()})"
                    self.error = self.error or why
                    self.died = {"why": why, "at": time.time(), "compliant": limp, "recording": recording}
                    self.died["safety"] = (
                        f"hold the {' and '.join(limp)} arm: teachbench is reconnecting to stiffen it where it is"
                        if limp
                        else None
                    )
                threading.Thread(target=self._after_death, args=again, daemon=True).start()
                return
            self._take(message)

    def _after_death(
        self,
        url: str | None,
        operator: Principal | None,
        credential: str | None,
        login: RobotLogin | None,
        insecure: bool,
    ) -> None:
        """What a link that died leaves is put right, by the documented rule (README, "Security").

        1. The recording it was taking ends as a demo tagged ``interrupted``, with the teaching
           session's tags and why: the chunks it had written to the outbox are sent first, then the
           recording is finished with its labels in one commit. No samples: it is discarded.
        2. An arm it left compliant is stiffened where it is, over a new link, if the robot can be
           reached; if it cannot, the state says so, and to hold the arm."""
        died = self.died
        if died is None:
            return
        server = ServerApi(self.server_url, credential)
        try:
            outbox = ChunkOutbox(self.outbox, server.post_chunk)
            flushed = outbox.flush(30.0)
            outbox.close()
            if died["recording"] is not None and not died["recording"].get("practice"):  # a rehearsal left nothing
                recording = server.request("GET", f"/api/recordings/{died['recording']['recording_id']}")
                if recording["status"] == "open":
                    died["demo"] = self._finish_interrupted(server, recording, died["why"], flushed)
        except (BridgeError, httpx.HTTPError) as error:
            died["demo"] = f"the open recording could not be finished ({error}): finish or discard it on the Robot page"
        finally:
            server.close()
        if died["compliant"] and url is not None and operator is not None:
            arms = " and ".join(died["compliant"])
            last_demo, ended_why = self.last_demo, self.error
            try:
                self.connect(
                    url, operator, credential, login, insecure, client="teachbench (a dead link's safety reconnect)"
                )
                for arm in died["compliant"]:
                    self.call(SetCompliance(arm, False))
                died["safety"] = f"the {arms} arm was stiffened where it was, over a new link"
            except Refused as error:
                died["safety"] = (
                    f"the robot could not be reached to stiffen the {arms} arm ({error}): "
                    "hold it, and stiffen it on the robot (or connect again)"
                )
            with self.lock:  # a connect starts a fresh state; what the last link's death left stays said
                self.died, self.last_demo = died, last_demo
                if not self.connected:  # and, with no new link, why the last one ended
                    self.error = ended_why

    def _finish_interrupted(self, server: ServerApi, recording: dict, why: str, flushed: bool) -> str:
        path = f"/api/recordings/{recording['id']}"
        if not recording["samples"]:
            server.request("POST", f"{path}/discard")
            return f"recording {recording['id']} had no samples: discarded"
        unsent = "" if flushed else "; chunks still in the outbox were not sent"
        labels = {
            "tags": list(dict.fromkeys([*self.teaching["tags"], "interrupted"])),
            "notes": f"{why} while recording{unsent}",
        }
        demo = server.request("POST", f"{path}/finish", json=labels)
        with self.lock:
            self.last_demo = {**(self.died or {}).get("recording", {}), "demo_id": demo["id"], "interrupted": why}
        return f"kept as demo {demo['id']}, tagged interrupted"

    def _take(self, message: Reply | State | Recorded | Ran | Lost) -> None:
        if isinstance(message, Reply):
            with self.lock:
                waiting = self.pending.pop(message.call_id, None)
            if waiting is not None:
                waiting[1].append(message)
                waiting[0].set()
            return
        with self.lock:
            if isinstance(message, State):
                self.joints, self.state_at, self.states = message.joints, message.t, self.states + 1
                self.recording, self.motion = message.recording, message.motion
                if message.condition is not None:
                    self.condition = message.condition
                    stiffness = message.condition["stiffness"]
                    self.compliant = {arm: stiffness[c] < 0.05 for arm, c in (("left", "LArm"), ("right", "RArm"))}
                listeners, joints = list(self.listeners), self.joints
            elif isinstance(message, Recorded):
                self.last_demo, self.recording = message.summary, None
                return
            elif isinstance(message, Ran):
                self.last_run, self.motion = message.result, False
                return
            else:
                self.error = message.why
                return
        for listener in listeners:
            listener(joints)

    # --- what the Robot page does -----------------------------------------------------------------

    def set_teaching(self, arm: Arm, task: str, tags: list[str]) -> dict:
        if self.connected:
            self.call(SetTeaching(task, tags))
        with self.lock:
            self.teaching = {"arm": arm, "task": task, "tags": tags}
            return self.teaching

    def set_compliance(self, arm: Arm, compliant: bool) -> dict:
        answer = self.call(SetCompliance(arm, compliant))
        with self.lock:
            self.compliant[arm] = answer["compliant"]
        return answer

    def start_recording(self, arm: Arm, correcting: int | None = None, practice: bool = False) -> dict:
        answer = self.call(StartRecording(arm, correcting, practice))
        with self.lock:
            self.recording = answer
        return answer

    def stop_recording(self) -> dict:
        with self.lock:
            if self.recording is None:
                raise Conflict("not recording", code="not_recording")
        answer = self.call(StopRecording())
        with self.lock:
            self.last_demo, self.recording = answer, None
        return answer

    def forget_last_demo(self) -> int:
        with self.lock:
            if self.last_demo is None or self.last_demo.get("demo_id") is None:
                raise Conflict("no demo recorded on the robot since connecting")
            demo_id = self.last_demo["demo_id"]
            self.last_demo = None
            return demo_id

    def predict(self) -> dict:
        """A plan from what the robot sees now, kept until it is run or replaced."""
        plan = self.call(Predict())
        with self.lock:
            self.plan = {**plan, "id": next(self.plans)}
            return self.plan

    def plan_to_run(self, plan_id: int) -> dict:
        """The kept plan ``plan_id`` if it may run; Conflict when it is not the latest or the
        safety filter refused it."""
        with self.lock:
            plan = self.plan
            if plan is None or plan["id"] != plan_id:
                raise Conflict(f"plan {plan_id} is not the latest prediction: predict again")
            if not plan["safety"].get("accepted", False):
                raise Conflict("the safety filter refused this plan: " + "; ".join(plan["safety"].get("reasons", [])))
            return plan

    def run(self, plan_id: int) -> dict:
        """Play the kept plan on the robot (the caller has had the user confirm it)."""
        answer = self.call(Run(self.plan_to_run(plan_id)))
        with self.lock:
            self.motion, self.plan, self.last_run = True, None, None
        return answer

    def stop_motion(self) -> dict:
        return self.call(StopMotion(), timeout_s=5.0)

    def sight(self) -> dict:
        """The mouth camera's picture now (PNG bytes), the head angles and both arms' joints."""
        return self.call(Sight(), timeout_s=10.0)

    def capture_target(self, arm: Arm, allow_duplicate: bool) -> dict:
        return self.call(CaptureTarget(arm, allow_duplicate))

    def add_view(self, target_id: int) -> dict:
        return self.call(AddView(target_id))


if __name__ == "__main__":  # the link process: FD SERVER_URL OUTBOX (start_link_process)
    serve_link(Connection(int(sys.argv[1])), sys.argv[2], sys.argv[3])
