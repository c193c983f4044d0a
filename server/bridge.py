"""The NAOqi bridge: records kinesthetic demos and target records on a Pepper (real or virtual)
and streams them into a teachbench server; replays generated trajectories after the safety filter.

Recording samples the arm at 50 Hz on a fixed clock. Samples go out in numbered chunks; a chunk
the server does not take (unreachable, restarting) waits in a bounded on-disk buffer and is resent
with back-off, so nothing is lost and nothing is recorded twice (the server ignores a resent
sequence number). Each sample carries the time it was taken: the server puts samples that came
unevenly (a busy link gives 41–44 Hz) on the 50 Hz clock over their real duration, and tags a
demo with missed ticks ``gaps``, saying how many and the rate they came at.
"""

from __future__ import annotations

import json
import math
import re
import socket
import ssl
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import httpx
import numpy as np
import qi

from server.learning.safety import check_trajectory
from server.robot.kinematics import Arm, arm_joint_names
from server.robot.naoqi import ROBOT_PASSWORD_ENV, RobotLogin, parse_endpoint
from server.robot.vision import encode_png

RATE_HZ = 50.0
# A sample up to this many periods late is jitter (taken late, schedule kept); later than that,
# the ticks in between are missing: a gap. Virtual machines stall threads for tens of ms.
GAP_PERIODS = 2.0
CHUNK_SAMPLES = 25  # half a second per request
MAX_BUFFERED_CHUNKS = 20_000  # about 2.8 hours of recording at 50 Hz
# The server will never take such a chunk (its recording is gone, discarded or finished, or the
# chunk passes the length limit): resending it cannot help, and would hold back every later one.
REFUSED_FOR_GOOD = frozenset({404, 409, 413, 422})
CAMERA_ARGS = (1, 1, 11, 5)  # bottom camera, kQVGA, kRGBColorSpace, 5 fps
HEAD_KEYS = {j: f"Device/SubDeviceList/{j}/Position/Sensor/Value" for j in ("HeadPitch", "HeadYaw")}
CHAIN = {"left": "LArm", "right": "RArm"}
TOUCH_EVENTS = {"left": "HandLeftBackTouched", "right": "HandRightBackTouched"}  # 1.0 on touch
BODY_TYPE_KEY = "RobotConfig/Body/Type"
PEPPER_BODY = "juliette"  # what NAOqi calls Pepper's body
COMPLIANT_BELOW = 0.05  # a read-back stiffness under this is an arm a hand can guide
TEMPERATURE_KEY = "Device/SubDeviceList/{}/Temperature/Sensor/Value"  # °C
# NAOqi's own protection cuts a motor's stiffness as it nears 70-75 °C; a run that starts hotter
# than this may lose the arm halfway, so the bridge refuses it.
MAX_RUN_TEMPERATURE_C = 60.0
MAX_RUN_EVENTS = 200  # a trial keeps the first ones: a motion clipped at every tick says it early
RUN_EVENTS = (  # what NAOqi raises while a motion runs that a trial must keep
    "ALMotion/Safety/ChainVelocityClipped",  # a chain asked to go faster than allowed was slowed
    "ALMotion/MoveFailed",  # a motion refused or stopped (collision protection, fall manager)
)


class Clock(Protocol):
    """What the sampler's schedule runs on: the monotonic clock, or a test's stepped one."""

    def now(self) -> float: ...

    def sleep(self, seconds: float) -> None: ...


class MonotonicClock:
    def now(self) -> float:
        return time.monotonic()

    def sleep(self, seconds: float) -> None:
        time.sleep(seconds)


class BridgeError(RuntimeError):
    """A refusal or failure the operator should read; ``status``: the server's HTTP status, if it
    answered, with its ``detail`` and ``code`` (what kind of refusal)."""

    def __init__(self, message: str, status: int | None = None, detail: str | None = None, code: str | None = None):
        super().__init__(message)
        self.status = status
        self.detail = detail or message
        self.code = code


class _Authenticator:
    """What libqi asks for the login: the capabilities ``auth_user``, ``auth_token``."""

    def __init__(self, login: RobotLogin) -> None:
        self.login = login
        self.refusal: str | None = None

    def initialAuthData(self) -> dict[str, str]:  # noqa: N802 (libqi's name)
        return {"user": self.login.user, "token": self.login.password}

    def _processAuth(self, data: dict) -> dict:  # noqa: N802 (libqi's name)
        self.refusal = str(data.get("__qi_auth_err_reason", "")) or None  # a server that answers with a reason
        return {}


class _AuthenticatorFactory:
    def __init__(self, login: RobotLogin) -> None:
        self.authenticator = _Authenticator(login)

    def newAuthenticator(self) -> _Authenticator:  # noqa: N802 (libqi's name)
        return self.authenticator


def robot_endpoint(url: str) -> tuple[bool, str, int]:
    """(secure, host, port) of a NAOqi endpoint; BridgeError for what is not one."""
    try:
        return parse_endpoint(url)
    except ValueError as error:
        raise BridgeError(str(error), code="not_a_naoqi_endpoint") from None


def check_certificate(url: str, host: str, port: int, insecure: bool) -> None:
    """A TLS handshake with the robot before libqi's, which accepts any certificate: BridgeError
    when this machine cannot check the robot's (unless ``insecure``); OSError when unreachable."""
    context = ssl.create_default_context()
    if insecure:
        context.check_hostname, context.verify_mode = False, ssl.CERT_NONE
    with socket.create_connection((host, port), timeout=5.0) as raw:
        try:
            with context.wrap_socket(raw, server_hostname=host):
                pass
        except ssl.SSLCertVerificationError as error:
            raise BridgeError(
                f"the robot at {url} presents a certificate this machine cannot check ({error.verify_message}). "
                "NAOqi 2.9 robots ship a self-signed one: pass --insecure to accept it, on a network you trust",
                code="robot_certificate_unchecked",
            ) from None
        except (ssl.SSLError, TimeoutError) as error:
            raise BridgeError(f"{url} does not speak TLS as NAOqi 2.9 does ({error}): is it tcp://…:9559?") from None


def connect_robot(
    url: str,
    attempts: int = 10,
    first_wait_s: float = 0.5,
    login: RobotLogin | None = None,
    insecure: bool = False,
) -> qi.Session:
    """A libqi session to the robot, retried with exponential back-off while it is unreachable.

    ``tcps://`` (NAOqi 2.9) needs ``login``; the certificate is checked first (``insecure`` accepts
    one nobody vouches for). A refused login or an unchecked certificate fails at once, with a
    message that says which."""
    secure, host, port = robot_endpoint(url)
    factory = None
    if secure:
        if login is None:
            raise BridgeError(
                f"{url} is a NAOqi 2.9 endpoint: it needs a login (--user, and the password in "
                f"{ROBOT_PASSWORD_ENV} or at the prompt)",
                code="robot_login_needed",
            )
        factory = _AuthenticatorFactory(login)
    wait = first_wait_s
    for attempt in range(attempts):
        session = qi.Session()
        try:
            if secure:
                check_certificate(url, host, port, insecure)  # its BridgeError is final: no retry
        except OSError as error:
            unreachable: Exception = error
        else:
            if factory is not None:
                session.setClientAuthenticatorFactory(factory)
            try:
                session.connect(url)
                return session
            except RuntimeError as error:
                if factory is not None:
                    # The robot answered TLS a moment ago, then closed the session at its login.
                    reason = factory.authenticator.refusal or "a wrong user or password"
                    user = factory.authenticator.login.user
                    message = f"the robot at {url} refused the login of user {user!r}: {reason}"
                    raise BridgeError(message, code="robot_login_refused") from None
                unreachable = error
        if attempt == attempts - 1:
            raise BridgeError(f"cannot reach the robot at {url}: {unreachable}") from None
        time.sleep(wait)
        wait = min(wait * 2, 10.0)
    raise AssertionError("unreachable")


@dataclass
class RecordingStats:
    recording_id: int
    samples: int = 0
    gaps: int = 0
    started: float = 0.0
    last_sample: float = 0.0  # the tick time of the last sample, on the sampler's clock
    demo_id: int | None = None
    interrupted: str | None = None  # why sampling ended before it was stopped (the robot was lost)
    truncated: str | None = None  # why samples taken were not kept (the outbox could not hold them)
    practice: bool = False  # a rehearsal: sampled and counted, sent nowhere, stored nowhere

    @property
    def achieved_hz(self) -> float:
        span = self.last_sample - self.started
        return (self.samples - 1) / span if self.samples > 1 and span > 0 else 0.0


class ChunkOutbox:
    """Numbered chunks on disk until the server has them; sent in order, with back-off. A chunk
    the server refuses for good is set aside in ``refused/`` with the server's reason (its
    samples are kept, and the chunks after it go on); ``refusals`` says, per recording, the
    first refusal."""

    def __init__(self, directory: Path, post) -> None:
        self.directory = directory
        self.directory.mkdir(parents=True, exist_ok=True)
        self.refused_dir = directory / "refused"
        self.refusals: dict[int, str] = {}
        self.post = post  # (recording_id, seq, samples, times) -> None, raises on failure
        self.wake = threading.Event()
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def put(self, recording_id: int, seq: int, samples: list[list[float]], times: list[float]) -> None:
        if len(list(self.directory.glob("*.json"))) >= MAX_BUFFERED_CHUNKS:
            raise BridgeError(f"the outbox holds {MAX_BUFFERED_CHUNKS} unsent chunks: is the server down?")
        path = self.directory / f"{recording_id:08d}-{seq:08d}.json"
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps({"recording_id": recording_id, "seq": seq, "samples": samples, "times": times}))
        tmp.replace(path)
        self.wake.set()

    def pending(self) -> int:
        return len(list(self.directory.glob("*.json")))

    def flush(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while self.pending() and time.monotonic() < deadline:
            self.wake.set()
            time.sleep(0.05)
        return self.pending() == 0

    def _run(self) -> None:
        wait = 0.2
        while not self.stop.is_set():
            files = sorted(self.directory.glob("*.json"))
            if not files:
                self.wake.wait(0.5)
                self.wake.clear()
                continue
            chunk = json.loads(files[0].read_text())
            try:
                self.post(chunk["recording_id"], chunk["seq"], chunk["samples"], chunk.get("times"))
                files[0].unlink()
                wait = 0.2
            except BridgeError as error:
                if error.status in REFUSED_FOR_GOOD:
                    self._set_aside(files[0], chunk, error.detail)
                    continue
                time.sleep(wait)  # an overloaded server, a token to fix: the chunk is sent again
                wait = min(wait * 2, 5.0)
            except httpx.HTTPError:
                time.sleep(wait)
                wait = min(wait * 2, 5.0)

    def _set_aside(self, path: Path, chunk: dict, why: str) -> None:
        # Said before the chunk leaves the outbox: a flush that then finds it empty knows why.
        self.refusals.setdefault(chunk["recording_id"], f"chunk {chunk['seq']} ({why})")
        self.refused_dir.mkdir(exist_ok=True)
        (self.refused_dir / f"{path.stem}.why").write_text(why)
        path.replace(self.refused_dir / path.name)

    def close(self) -> None:
        self.stop.set()
        self.wake.set()
        self.thread.join(timeout=2)


@dataclass
class RobotFacts:
    """What was reached: NAOqi's own answers."""

    name: str
    naoqi: str
    body_type: str

    def check_pepper(self) -> None:
        if not self.body_type.lower().startswith(PEPPER_BODY):
            raise BridgeError(
                f"{self.name} is not a Pepper: its body type is {self.body_type!r} (Pepper's is {PEPPER_BODY!r})"
            )


# An unreachable server is said within seconds; an answer may take minutes from a server whose
# cores are busy training (a target capture renders and detects: 10 s was not always enough).
SERVER_TIMEOUT = httpx.Timeout(10.0, read=300.0)


class ServerApi:
    """teachbench's API as the bridge (and the link, finishing what a dead bridge left) calls it:
    a refusal is a BridgeError with the status and the server's code."""

    def __init__(self, server_url: str, token: str | None) -> None:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self.http = httpx.Client(base_url=server_url, headers=headers, timeout=SERVER_TIMEOUT)

    def request(self, method: str, path: str, **kwargs) -> dict:
        response = self.http.request(method, path, **kwargs)
        if response.status_code >= 400:
            answer = response.json() if "json" in response.headers.get("content-type", "") else {}
            detail = answer.get("detail", response.text)
            if isinstance(detail, list):  # field errors
                detail = "; ".join(f"{'.'.join(map(str, d['loc']))}: {d['msg']}" for d in detail)
            message = f"{method} {path}: {response.status_code} {detail}"
            raise BridgeError(message, response.status_code, str(detail), answer.get("code"))
        return response.json() if response.content else {}

    def post_chunk(self, recording_id: int, seq: int, samples: list[list[float]], times: list[float] | None) -> None:
        body = {"seq": seq, "samples": samples, "times": times}
        self.request("POST", f"/api/recordings/{recording_id}/samples", json=body)

    def with_retry(self, method: str, path: str, attempts: int = 30, **kwargs) -> dict:
        wait = 0.2
        for attempt in range(attempts):
            try:
                return self.request(method, path, **kwargs)
            except httpx.HTTPError:
                if attempt == attempts - 1:
                    raise
                time.sleep(wait)
                wait = min(wait * 2, 5.0)
        raise AssertionError("unreachable")

    def close(self) -> None:
        self.http.close()


def _event(key: str, value: object, began: float) -> dict:
    """One event heard during a motion, as a trial keeps it: seconds into the motion, its key and
    value (``event_value``)."""
    return {"at_s": round(time.monotonic() - began, 3), "event": key, "value": event_value(value)}


def event_value(value: object) -> object:
    """An ALMemory event's value as the server takes it (``RunEvent``): finite numbers and switches
    kept, anything else as short printable ASCII text; a list flattened to its first 20 items."""

    def scalar(item: object) -> object:
        if isinstance(item, bool) or (isinstance(item, int | float) and math.isfinite(item)):
            return item
        return re.sub(r"[^\x20-\x7e]", "?", str(item))[:200]

    if isinstance(value, list | tuple):
        return [scalar(item) for item in value[:20]]
    return None if value is None else scalar(value)


def _setting(read: Callable[[], object]) -> bool | None:
    """A reflex setting as the robot reports it; None where its NAOqi has no such call."""
    try:
        return bool(read())
    except RuntimeError:
        return None


class Bridge:
    """One robot, one teachbench server."""

    def __init__(
        self, robot: qi.Session, server_url: str, token: str | None, outbox_dir: Path, clock: Clock | None = None
    ) -> None:
        self.robot = robot  # the services live only as long as their session
        self.motion = robot.service("ALMotion")
        self.memory = robot.service("ALMemory")
        self.video = robot.service("ALVideoDevice")
        self.server = ServerApi(server_url, token)
        self.outbox = ChunkOutbox(outbox_dir, self.server.post_chunk)
        self._recording: threading.Thread | None = None
        self._stop_recording = threading.Event()
        self.stats: RecordingStats | None = None
        self.recording_arm: Arm | None = None
        self.clock = clock or MonotonicClock()
        self._touch_subscribers: list = []  # libqi drops a subscription whose object is collected
        self.task, self.tags = "grasp-cube", list[str]()  # what a demo recorded by touch gets
        self._touch_lock = threading.Lock()
        self._recording_lock = threading.Lock()  # one start or stop at a time: page, touch, link

    # --- robot ---------------------------------------------------------------------------------------

    def facts(self) -> RobotFacts:
        system = self.robot.service("ALSystem")
        return RobotFacts(str(system.robotName()), str(system.systemVersion()), str(self.memory.getData(BODY_TYPE_KEY)))

    def condition(self) -> dict:
        """What a lab checks before it trusts a demo or a run: awake or resting, autonomous life,
        stiffness per chain (mean), the safety reflexes (None where this NAOqi has no such
        setting), the arms' motor temperatures (°C) and the battery (percent)."""
        motion = self.motion
        joints = [*arm_joint_names("left"), *arm_joint_names("right")]
        temperatures = self.memory.getListData([TEMPERATURE_KEY.format(j) for j in joints])
        return {
            "awake": bool(motion.robotIsWakeUp()),
            "autonomous_life": str(self.robot.service("ALAutonomousLife").getState()),
            "stiffness": {
                chain: round(float(np.mean(motion.getStiffnesses(chain))), 3) for chain in ("Head", "LArm", "RArm")
            },
            "reflexes": {
                "collision_protection_left_arm": _setting(lambda: motion.getExternalCollisionProtectionEnabled("LArm")),
                "collision_protection_right_arm": _setting(
                    lambda: motion.getExternalCollisionProtectionEnabled("RArm")
                ),
                "smart_stiffness": _setting(motion.getSmartStiffnessEnabled),
                "fall_manager": _setting(motion.getFallManagerEnabled),
            },
            "temperatures": {j: round(float(t), 1) for j, t in zip(joints, temperatures, strict=True)},
            "battery": int(self.robot.service("ALBattery").getBatteryCharge()),
        }

    def check_temperatures(self, arm: Arm, condition: dict) -> None:
        """BridgeError when a motor of ``arm`` is too hot to run (``condition`` as read just now)."""
        hot = {j: t for j, t in condition["temperatures"].items() if j in arm_joint_names(arm)}
        worst = max(hot, key=hot.__getitem__)
        if hot[worst] > MAX_RUN_TEMPERATURE_C:
            raise BridgeError(
                f"{worst} is at {hot[worst]:.0f} °C: runs stop above {MAX_RUN_TEMPERATURE_C:.0f} °C (NAOqi cuts a "
                "hot motor's stiffness); let the robot rest (stiffness off) until it cools"
            )

    def set_compliant(self, arm: Arm, compliant: bool) -> None:
        """Stiffness 0 (a hand guides the arm) or 1; asking for 0 reads it back, since a robot
        whose safety reflexes stay on (NAOqi 2.9) keeps the arm stiff: then the arm is stiffened
        again and a BridgeError says so."""
        self.motion.setStiffnesses(CHAIN[arm], 0.0 if compliant else 1.0)
        if not compliant:
            return
        held = max(float(v) for v in self.motion.getStiffnesses(CHAIN[arm]))
        if held >= COMPLIANT_BELOW:
            self.motion.setStiffnesses(CHAIN[arm], 1.0)
            raise BridgeError(
                f"the {arm} arm stays at stiffness {held:.2f} when asked for 0: the robot's safety reflexes "
                "keep it stiff (NAOqi 2.9 does not always let them be disabled), so it cannot be guided by hand"
            )

    def is_compliant(self, arm: Arm) -> bool:
        return max(float(v) for v in self.motion.getStiffnesses(CHAIN[arm])) < COMPLIANT_BELOW

    def arm_angles(self, arm: Arm) -> np.ndarray:
        return np.array(self.motion.getAngles(arm_joint_names(arm), True))

    def head_angles(self) -> tuple[float, float]:
        return float(self.memory.getData(HEAD_KEYS["HeadPitch"])), float(self.memory.getData(HEAD_KEYS["HeadYaw"]))

    def camera_image(self) -> np.ndarray:
        handle = self.video.subscribeCamera("teachbench", *CAMERA_ARGS)
        try:
            frame = self.video.getImageRemote(handle)
        finally:
            self.video.unsubscribe(handle)
        width, height, layers = frame[0], frame[1], frame[2]
        return np.frombuffer(bytes(frame[6]), np.uint8).reshape(height, width, layers)

    # --- record ----------------------------------------------------------------------------------------

    @property
    def recording(self) -> bool:
        return self._recording is not None

    def start_recording(
        self, arm: Arm, task: str = "grasp-cube", correcting: int | None = None, practice: bool = False
    ) -> RecordingStats:
        """Record ``arm``; ``correcting``: the robot run the teacher corrects by hand with it;
        ``practice``: a rehearsal, sampled as a recording is but sent to no server."""
        with self._recording_lock:  # two taps at once (page and touch) start one recording
            return self._start_recording(arm, task, correcting, practice)

    def _start_recording(self, arm: Arm, task: str, correcting: int | None, practice: bool) -> RecordingStats:
        if self._recording is not None:
            raise BridgeError("already recording")
        if practice:
            self.stats = RecordingStats(0, practice=True)
        else:
            body = {"arm": arm, "rate_hz": RATE_HZ, "source": "robot", "task": task, "condition": self.condition()}
            if correcting is not None:
                body["correcting"] = correcting
            created = self.server.with_retry("POST", "/api/recordings", json=body)
            self.stats = RecordingStats(created["id"])
        self.recording_arm = arm
        self._stop_recording.clear()
        self._recording = threading.Thread(target=self._sample, args=(arm, self.stats), daemon=True)
        self._recording.start()
        return self.stats

    def _sample(self, arm: Arm, stats: RecordingStats) -> None:
        names = arm_joint_names(arm)
        period = 1.0 / RATE_HZ
        chunk: list[list[float]] = []
        times: list[float] = []  # when each sample was taken: the server puts them on the 50 Hz clock
        seq = 0
        stats.started = next_tick = self.clock.now()
        while not self._stop_recording.is_set():
            now = self.clock.now()
            if now - next_tick > GAP_PERIODS * period:  # samples in between are missing
                missed = int((now - next_tick) / period)
                stats.gaps += missed
                next_tick += missed * period
            try:
                angles = self.motion.getAngles(names, True)
            except RuntimeError as error:  # the session is gone: keep what was taken
                stats.interrupted = f"the robot was lost while recording ({error})"
                break
            chunk.append([float(v) for v in angles])
            times.append(round(now - stats.started, 6))
            stats.samples += 1
            stats.last_sample = now
            if len(chunk) == CHUNK_SAMPLES:
                if not self._keep(stats, seq, chunk, times):
                    return
                seq, chunk, times = seq + 1, [], []
            next_tick += period
            self.clock.sleep(max(0.0, next_tick - self.clock.now()))
        if chunk:
            self._keep(stats, seq, chunk, times)

    def _keep(self, stats: RecordingStats, seq: int, chunk: list[list[float]], times: list[float]) -> bool:
        """Put a chunk in the outbox. One it cannot keep (it is full, or its disk is) ends the
        sampling, and ``stats.truncated`` says so: the demo is then what was kept, and says why.
        A rehearsal's chunks go nowhere."""
        if stats.practice:
            return True
        try:
            self.outbox.put(stats.recording_id, seq, chunk, times)
            return True
        except (BridgeError, OSError) as error:
            stats.samples -= len(chunk)
            kept = f"sampling stopped after {stats.samples} samples"
            stats.truncated = f"{kept}: the outbox could not keep more ({error})"
            return False

    def stop_recording(
        self, tags: list[str] | None = None, flush_timeout_s: float = 120.0, interrupted: str | None = None
    ) -> RecordingStats:
        """Stop sampling, send what is buffered, finish the recording into a demo with ``tags``
        (plus ``gaps`` when ticks were missed and ``interrupted`` when the robot was lost or
        ``interrupted`` says why it was cut short). Two stops at once finish one demo: the other
        is refused with code ``not_recording``."""
        with self._recording_lock:
            return self._stop_recording_now(list(tags or []), flush_timeout_s, interrupted)

    def _stop_recording_now(self, tags: list[str], flush_timeout_s: float, interrupted: str | None) -> RecordingStats:
        if self._recording is None or self.stats is None:
            raise BridgeError("not recording", code="not_recording")
        self._stop_recording.set()
        self._recording.join()
        self._recording = self.recording_arm = None
        stats = self.stats
        # Only now: while sampling, ``interrupted`` is the sampler's own word that the robot went.
        stats.interrupted = stats.interrupted or interrupted
        if stats.practice:
            return stats  # nothing was sent, nothing is stored
        if not self.outbox.flush(flush_timeout_s):
            raise BridgeError(f"{self.outbox.pending()} chunks still unsent; they stay in the outbox")
        refused = self.outbox.refusals.pop(stats.recording_id, None)
        kept = f"its samples from there on are kept in {self.outbox.refused_dir}"
        # What the demo is labelled is known before it exists, so it is stored with it, in the
        # finishing commit: a link that dies here leaves a demo with its session's tags, or none.
        notes = [why for why in (stats.truncated, refused and f"the server refused {refused}; {kept}") if why]
        if stats.truncated or refused:
            tags.append("truncated")
        if stats.interrupted:
            tags.append("interrupted")
            notes.append(stats.interrupted)
        labels = {"tags": list(dict.fromkeys(tags)), "notes": "; ".join(notes)}
        try:
            demo = self.server.with_retry("POST", f"/api/recordings/{stats.recording_id}/finish", json=labels)
        except BridgeError as error:
            if refused is None:
                raise
            raise BridgeError(
                f"recording {stats.recording_id} could not be finished ({error.detail}): the server refused {refused}; "
                + kept,
                error.status,
                code=error.code,
            ) from None
        stats.demo_id = demo["id"]
        return stats

    def record_on_touch(
        self,
        notify: Callable[[str], None] = print,
        recorded: Callable[[RecordingStats, Arm], None] | None = None,
    ) -> None:
        """Touching the back of a hand starts recording that arm, made compliant for the teacher;
        touching a hand's back again stops it and stiffens the arm (as Choregraphe's animation mode
        uses the touch sensors). The demo gets ``self.task`` and ``self.tags``. ``notify`` hears
        what happened, ``recorded`` each demo stored."""
        for arm, event in TOUCH_EVENTS.items():
            subscriber = self.memory.subscriber(event)
            subscriber.signal.connect(lambda value, arm=arm: self._touched(arm, notify, recorded) if value else None)
            self._touch_subscribers.append(subscriber)

    def _touched(self, arm: Arm, notify: Callable[[str], None], recorded) -> None:
        # libqi calls back on its own thread; stopping waits on the server, so it runs apart.
        def toggle() -> None:
            if not self._touch_lock.acquire(blocking=False):
                return  # a touch while the last one is handled is the same touch
            try:
                if self.recording_arm is None:
                    self.set_compliant(arm, True)
                    self.start_recording(arm, self.task)
                    notify(f"touch: recording the {arm} arm")
                else:
                    was = self.recording_arm
                    stats = self.stop_recording(self.tags)
                    self.set_compliant(was, False)
                    notify(f"touch: demo {stats.demo_id}, {stats.samples} samples, {stats.gaps} gaps")
                    if recorded is not None:
                        recorded(stats, was)
            except BridgeError as error:
                notify(f"touch: refused: {error}")
            finally:
                self._touch_lock.release()

        threading.Thread(target=toggle, daemon=True).start()

    # --- targets ---------------------------------------------------------------------------------------

    def capture_target(self, arm: Arm, allow_duplicate: bool = False) -> dict:
        """J_T, head angles and a mouth-camera image → a target with one detected observation,
        refused (nothing stored) where the camera sees no mark or the hand is not on it; a
        BridgeError with status 409 where the arm already has a target there (``allow_duplicate``
        makes a second one)."""
        pitch, yaw = self.head_angles()
        fields = {"arm": arm, "joints": [str(v) for v in self.arm_angles(arm)], "head_pitch": str(pitch)}
        fields["head_yaw"] = str(yaw)
        target = self.server.request(
            "POST",
            "/api/targets/capture",
            params={"allow_duplicate": allow_duplicate},
            data=fields,
            files={"image": ("mouth.png", encode_png(self.camera_image()), "image/png")},
        )
        return {"target": target["id"], "observation": target["observations"][0]}

    def add_view(self, target_id: int) -> dict:
        """One more sighting of a target's mark, from where the head looks now."""
        pitch, yaw = self.head_angles()
        return self.server.request(
            "POST",
            f"/api/targets/{target_id}/observations",
            data={"head_pitch": str(pitch), "head_yaw": str(yaw)},
            files={"image": ("mouth.png", encode_png(self.camera_image()), "image/png")},
        )

    # --- replay ----------------------------------------------------------------------------------------

    def predict(self) -> dict:
        """Ask the server for a trajectory from what the robot sees now."""
        image = encode_png(self.camera_image())
        mark = self.server.request("POST", "/api/robot/detect", files={"image": ("mouth.png", image, "image/png")})
        pitch, yaw = self.head_angles()
        body = {
            "cx": mark["cx"],
            "cy": mark["cy"],
            "head_pitch": pitch,
            "head_yaw": yaw,
            "left_joints": self.arm_angles("left").tolist(),
            "right_joints": self.arm_angles("right").tolist(),
        }
        return self.server.request("POST", "/api/predict", json=body)

    def replay(
        self,
        arm: Arm,
        waypoints: np.ndarray,
        duration_s: float,
        stop: threading.Event | None = None,
        on_start: Callable[[], None] | None = None,
    ) -> dict:
        """Play ``waypoints`` ``(S,5)`` only if the safety filter accepts them; stiffness first.
        ``on_start`` hears when the motion has begun (every check passed); setting ``stop`` kills
        it where it is. Returns the safety report with ``stopped``."""
        safe, report = check_trajectory(arm, waypoints, duration_s)
        if not report.accepted:
            raise BridgeError("replay refused by the safety filter: " + "; ".join(report.reasons))
        start_error = np.abs(self.arm_angles(arm) - safe[0]).max()
        if start_error > 0.2:
            raise BridgeError(f"the arm is {start_error:.2f} rad away from the trajectory's start; move it there first")
        condition = self.condition()
        self.check_temperatures(arm, condition)
        self.set_compliant(arm, False)
        names = arm_joint_names(arm)
        times = np.linspace(0.0, report.duration_s, len(safe))[1:]
        events: list[dict] = []
        began = time.monotonic()
        listening = self._listen(RUN_EVENTS, lambda key, value: events.append(_event(key, value, began)))
        try:
            future = self.motion.angleInterpolation(names, safe[1:].T.tolist(), [times.tolist()] * 5, True, _async=True)
            if on_start is not None:
                on_start()
            stopped = False
            while not future.isFinished():
                if stop is not None and stop.wait(0.02):
                    self.stop_motion(arm)
                    stopped = True
                    break
                if stop is None:
                    time.sleep(0.02)
        finally:
            for subscriber, link in listening:
                subscriber.signal.disconnect(link)
        return {**report.as_dict(), "stopped": stopped, "condition": condition, "events": list(events)}

    def _listen(self, keys: tuple[str, ...], heard: Callable[[str, object], None]) -> list:
        """Subscribe ``heard`` to ALMemory events ``keys``; the (subscriber, link) pairs to undo it."""
        pairs = []
        for key in keys:
            subscriber = self.memory.subscriber(key)
            pairs.append((subscriber, subscriber.signal.connect(lambda value, key=key: heard(key, value))))
        return pairs

    def stop_motion(self, arm: Arm | None = None) -> None:
        """Kill every motion on the arm (both arms and the head without one) where it is."""
        names = arm_joint_names(arm) if arm else ["LArm", "RArm", "Head"]
        self.motion.killTasksUsingResources(names)

    def report_run(self, plan: dict, outcome: str, played: dict) -> dict:
        """Store a replay on the robot as a real-robot trial: the plan, how it ended, where the hand
        is now, the camera's picture of the mark after it, the robot's condition before it and the
        events during it (``outcome``: completed|stopped; ``played``: what ``replay`` returned)."""
        arm = plan["arm"]
        pitch, yaw = self.head_angles()
        facts = self.facts()
        run = {
            "robot": f"{facts.name} (NAOqi {facts.naoqi})",
            "arm": arm,
            "trajectory": plan["trajectory"],
            "duration_s": plan["duration_s"],
            "safety": plan["safety"],
            "generator_id": plan.get("generator_id"),
            "selector_id": plan.get("selector_id"),
            "outcome": outcome,
            "final_joints": self.arm_angles(arm).tolist(),
            "head_pitch": pitch,
            "head_yaw": yaw,
            "seen_before": plan.get("observation"),
            "condition": played["condition"],
            "events": played["events"][:MAX_RUN_EVENTS],
        }
        image = encode_png(self.camera_image())  # bytes, so a retry sends them again
        return self.server.with_retry(
            "POST", "/api/robot-runs", data={"run": json.dumps(run)}, files={"image": ("after.png", image, "image/png")}
        )

    def close(self) -> None:
        self.outbox.close()
        self.server.close()
        self.robot.close()
