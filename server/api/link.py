"""The robot link: connect this server to a Pepper, follow it, record, capture targets, and try a
model on it. One robot per server, operated by whoever connected it: what the link records,
captures and runs is kept as theirs (it stores it with a token of theirs, revoked when it
disconnects); anyone signed in may stop a motion."""

from __future__ import annotations

import base64
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, Depends, Request
from pydantic import BaseModel, ConfigDict, Field, SecretStr
from sqlalchemy import select

from server.api.deps import (
    ERRORS,
    AdminDep,
    ErrorPublic,
    SessionDep,
    SessionRoute,
    SettingsDep,
    TeacherDep,
    ViewerDep,
)
from server.api.schemas import Body, ObservationPublic, PredictResponse, Tag, Task
from server.domain.accounts import link_credential, revoke_secret
from server.domain.demos import delete_demos
from server.domain.errors import Conflict, Invalid
from server.domain.predict import stale_plan
from server.domain.targets import hand_point, mark_on_bench
from server.robot.kinematics import ARMS
from server.robot.naoqi import RobotLogin
from server.robot.vision import decode_image, detect_mark
from server.view.shown import Shown, Track
from storage.models import Target

if TYPE_CHECKING:  # the link and the view run in the primary alone; an API process forwards to it
    from server.robot_link import RobotLink
    from server.view.view import TeachView

router = APIRouter(
    prefix="/api/link",
    tags=["robot link"],
    responses={
        **ERRORS,
        424: {"model": ErrorPublic, "description": "The robot is unreachable, failed or did not answer in time"},
    },
    route_class=SessionRoute,
)

Arm = Literal["left", "right"]


async def get_link(request: Request) -> RobotLink:
    return request.app.state.link


LinkDep = Annotated["RobotLink", Depends(get_link)]


class ConnectRequest(Body):
    model_config = ConfigDict(extra="forbid")
    url: str = Field(
        "tcp://127.0.0.1:9559",
        pattern=r"^tcps?://([A-Za-z0-9.\-]+|\[[0-9A-Fa-f:]+\]):[0-9]{1,5}$",
        max_length=200,
        description="NAOqi 2.5's endpoint, tcp://HOST:9559, or NAOqi 2.9's, tcps://HOST:9503",
        examples=["tcp://pepper.local:9559", "tcps://192.168.1.10:9503"],
    )
    user: str | None = Field(None, min_length=1, max_length=100, description="NAOqi 2.9's login user")
    password: SecretStr | None = Field(None, max_length=200, description="NAOqi 2.9's password; never kept")
    insecure: bool = Field(False, description="accept a certificate nobody vouches for (2.9's self-signed one)")

    def login(self) -> RobotLogin | None:
        if self.user is None:
            return None
        return RobotLogin(self.user, self.password.get_secret_value() if self.password else "")


class TeachingRequest(Body):
    model_config = ConfigDict(extra="forbid")
    arm: Arm = "left"
    task: Task = "grasp-cube"
    tags: list[Tag] = Field(default_factory=list, max_length=100)


class ComplianceRequest(Body):
    model_config = ConfigDict(extra="forbid")
    arm: Arm
    compliant: bool


class RecordRequest(Body):
    model_config = ConfigDict(extra="forbid")
    arm: Arm
    correcting: int | None = Field(
        None,
        strict=True,
        gt=0,
        lt=2**63,
        description="a robot run this demo corrects by hand (its arm; tagged correction)",
    )
    practice: bool = Field(False, description="rehearse: the arm is sampled as it is guided, and nothing is stored")


class CaptureRequest(Body):
    model_config = ConfigDict(extra="forbid")
    arm: Arm
    allow_duplicate: bool = False


class RunRequest(Body):
    model_config = ConfigDict(extra="forbid")
    plan_id: int = Field(ge=1)
    confirm: Literal[True] = Field(description="the user confirmed the motion on the robot")


class TeachingPublic(BaseModel):
    arm: Arm
    task: str
    tags: list[str]


class RecordingSummary(BaseModel):
    """A recording on the robot, running or ended: its samples, gaps, length and achieved rate,
    the demo it became, and why it ended early or lost samples, if it did."""

    recording_id: int | None = None
    arm: Arm | None = None
    samples: int = 0
    gaps: int = 0
    seconds: float = 0.0
    achieved_hz: float = 0.0
    demo_id: int | None = None
    interrupted: str | None = None
    truncated: str | None = None
    error: str | None = Field(None, description="why a recording cut short could not be finished")
    practice: bool = Field(False, description="a rehearsal: nothing was sent or stored")


class LinkDeath(BaseModel):
    """How the last link process died, and what was done about it (``RobotLink._after_death``)."""

    why: str
    at: float  # s since the epoch
    compliant: list[str]  # the arms it left compliant
    recording: RecordingSummary | None  # what it was recording
    demo: str | None = None  # what became of that recording
    safety: str | None = None  # what the teacher must do, or what was done for the arms


class LinkStatus(BaseModel):
    connected: bool
    url: str | None
    facts: dict[str, Any] | None = Field(description="what was reached: name, NAOqi version, body type")
    condition: dict[str, Any] | None = Field(description="awake, autonomous life, stiffness per chain, battery")
    joints: dict[str, float]
    state_age_s: float | None
    states: int
    recording: RecordingSummary | None
    motion: bool
    compliant: dict[str, bool]
    plan: dict[str, Any] | None = Field(description="the latest prediction, without its trajectory")
    last_demo: RecordingSummary | None
    last_run: dict[str, Any] | None = Field(description="how the last motion ended, and its stored trial")
    error: str | None
    died: LinkDeath | None = None
    teaching: TeachingPublic
    operator: str | None = Field(None, description="who connected the link: what it stores is theirs")


class ComplianceState(BaseModel):
    arm: Arm
    compliant: bool


class DemoDeleted(BaseModel):
    deleted: int


class MarkSeen(BaseModel):
    found: bool
    reason: str
    cx: float | None
    cy: float | None


class NearestTarget(BaseModel):
    id: int
    arm: Arm
    distance_mm: float


class SightPublic(BaseModel):
    image: str = Field(description="the mouth camera's picture as a PNG data URL")
    head: dict[str, float]
    mark: MarkSeen
    mark_point: list[float] | None = Field(description="where the mark is on the cube-top plane, torso frame (m)")
    hand_to_mark_mm: dict[str, float] | None
    nearest_target: NearestTarget | None


class TargetCaptured(BaseModel):
    target: int = Field(description="the new target's id")
    observation: ObservationPublic


class RobotPlan(PredictResponse):
    """A prediction from what the robot sees now, kept until it is run or replaced."""

    id: int = Field(description="the plan's number, which ``POST /api/link/run`` names")


class RunStarted(BaseModel):
    started: bool


class MotionStopped(BaseModel):
    stopped: bool


@router.get("", response_model=LinkStatus)
def link_status(link: LinkDep) -> dict:
    """Connected or not, what was reached, its condition and joints, the recording, the motion."""
    return link.status()


@router.post("", response_model=LinkStatus)
def connect(
    body: ConnectRequest, link: LinkDep, request: Request, session: SessionDep, settings: SettingsDep, who: TeacherDep
) -> dict:
    """Connect to the robot at ``url``, as the requester (its operator): 424 not reached (one
    answer for an address the server's TEACHBENCH_ROBOT_ADDRESSES does not allow, a closed port,
    a silent or a foreign listener), 422 not a Pepper or a login refused, 409 already connected,
    429 too many failed connects."""
    credential = link_credential(session, who, settings.token)
    client = request.client.host if request.client else "unknown"
    try:
        return link.connect(body.url, who, credential, body.login(), body.insecure, client)
    except BaseException:
        if credential != settings.token:
            revoke_secret(session, credential)
        raise


@router.delete("", response_model=LinkStatus)
def disconnect(link: LinkDep, session: SessionDep, settings: SettingsDep, who: TeacherDep) -> dict:
    """Disconnect (its operator, or an admin); a recording in progress keeps its samples as a
    demo tagged interrupted. The link's token is revoked."""
    link.check_operator(who, admin_too=True)
    credential = link.credential
    status = link.disconnect()
    if credential != settings.token:
        revoke_secret(session, credential)
    return status


@router.put("/teaching", response_model=TeachingPublic)
def set_teaching(body: TeachingRequest, link: LinkDep, who: TeacherDep) -> dict:
    """The arm, task and tags that the next demos of this teaching session get."""
    link.check_operator(who)
    return link.set_teaching(body.arm, body.task, body.tags)


@router.post("/compliance", response_model=ComplianceState)
def set_compliance(body: ComplianceRequest, link: LinkDep, who: TeacherDep) -> dict:
    """Make an arm compliant (a hand guides it) or stiff; 409 when the robot keeps it stiff."""
    link.check_operator(who)
    return link.set_compliance(body.arm, body.compliant)


@router.post("/recording", response_model=RecordingSummary)
def start_recording(body: RecordRequest, link: LinkDep, who: TeacherDep) -> dict:
    """Start recording the (compliant) arm at 50 Hz; ``correcting`` a run: the teacher moves the
    hand from where that run left it onto the mark, and the demo is kept as its correction."""
    link.check_operator(who)
    if body.practice and body.correcting is not None:
        raise Invalid("practice: a correction is kept with its run; rehearse without correcting")
    return link.start_recording(body.arm, body.correcting, body.practice)


@router.post("/recording/stop", response_model=RecordingSummary)
def stop_recording(link: LinkDep, who: TeacherDep) -> dict:
    """Stop and store the demo (with the session's task and tags): its id, samples, rate and gaps."""
    link.check_operator(who)
    return link.stop_recording()


@router.delete("/last-demo", response_model=DemoDeleted)
def discard_last_demo(link: LinkDep, session: SessionDep, who: TeacherDep) -> dict:
    """Delete the demo recorded last on the robot (its operator's undo)."""
    link.check_operator(who)
    demo_id = link.forget_last_demo()
    delete_demos(session, [demo_id])
    return {"deleted": demo_id}


@router.get("/sight", response_model=SightPublic)
def sight(link: LinkDep, session: SessionDep) -> dict:
    """The mouth camera now (a PNG data URL), the mark it sees, where that puts the mark on the
    bench, how far each hand is from it and the nearest taught target's grasp point."""
    seen = link.sight()
    found = detect_mark(decode_image(seen["png"]))
    pitch, yaw = seen["head"]
    answer: dict[str, Any] = {
        "image": "data:image/png;base64," + base64.b64encode(seen["png"]).decode(),
        "head": {"pitch": pitch, "yaw": yaw},
        "mark": {"found": found.found, "reason": found.reason, "cx": found.cx, "cy": found.cy},
        "mark_point": None,
        "hand_to_mark_mm": None,
        "nearest_target": None,
    }
    if not found.found:
        return answer
    mark = mark_on_bench(*found.centre(), pitch, yaw, session)
    if mark is None:
        return answer
    answer["mark_point"] = mark.round(4).tolist()
    answer["hand_to_mark_mm"] = {
        arm: round(float(np.linalg.norm(hand_point(session, arm, np.array(seen["arms"][arm])) - mark)) * 1000, 1)
        for arm in ARMS
    }
    nearest = min(
        (
            (float(np.linalg.norm(hand_point(session, t.arm, t.array) - mark)) * 1000, t.id, t.arm)  # type: ignore[arg-type]
            for t in session.scalars(select(Target))
        ),
        default=None,
    )
    if nearest is not None:
        answer["nearest_target"] = {"id": nearest[1], "arm": nearest[2], "distance_mm": round(nearest[0], 1)}
    return answer


@router.post("/targets", response_model=TargetCaptured)
def capture_target(body: CaptureRequest, link: LinkDep, who: TeacherDep) -> dict:
    """A target from the robot's posture and what its camera sees: 422 when no mark is seen or
    the hand is not on it, 409 where the arm already has a target there (``allow_duplicate``)."""
    link.check_operator(who)
    return link.capture_target(body.arm, body.allow_duplicate)


@router.post("/targets/{target_id}/views", response_model=ObservationPublic)
def add_view(target_id: int, link: LinkDep, who: TeacherDep) -> dict:
    """One more sighting of the target's mark from where the head looks now (turn it, tap)."""
    link.check_operator(who)
    return link.add_view(target_id)


@router.post("/predict", response_model=RobotPlan)
def predict_on_robot(request: Request, link: LinkDep, who: TeacherDep) -> dict:
    """A trajectory from what the robot sees and its posture now, with the safety filter's
    verdict; the 3D view's twin plays it first. Nothing moves until it is run."""
    link.check_operator(who)
    plan = link.predict()
    view: TeachView | None = request.app.state.view
    if view is not None:
        trajectory = np.array(plan["trajectory"])
        rate = (len(trajectory) - 1) / plan["duration_s"]
        title = f"plan {plan['id']} on the robot ({plan['arm']} arm)"
        view.show(Shown(title, rate, [Track(plan["arm"], trajectory, "plan")]))
        view.set_playing(True)
    return plan


@router.post("/run", response_model=RunStarted)
def run_on_robot(body: RunRequest, request: Request, link: LinkDep, session: SessionDep, who: TeacherDep) -> dict:
    """Play the latest plan on the robot: only with ``confirm``, only what the safety filter
    accepted and only while the models that made it serve (409 ``stale_plan`` naming them);
    answers once the motion has started. ``POST /api/link/stop`` ends it."""
    link.check_operator(who)
    stale = stale_plan(session, link.plan_to_run(body.plan_id))
    if stale is not None:
        raise Conflict(stale, code="stale_plan")
    started = link.run(body.plan_id)
    view: TeachView | None = request.app.state.view
    if view is not None:
        view.set_playing(False)  # the preview ends: the twin follows the real motion
    return started


class AllowedAddresses(Body):
    """Hosts, addresses or networks, each with its ports after a colon (NAOqi's 9559 and 9503 when
    none; ``*`` any): ``192.168.1.0/24``, ``pepper.local:9559``, ``10.0.0.7:*``."""

    entries: list[Annotated[str, Field(min_length=1, max_length=255)]] = Field(max_length=256)


@router.get("/addresses", response_model=AllowedAddresses)
def allowed_addresses(link: LinkDep) -> dict:
    """The addresses the robot link may reach."""
    return {"entries": link.allowed_entries}


@router.put("/addresses", response_model=AllowedAddresses)
def set_allowed_addresses(body: AllowedAddresses, link: LinkDep, _: AdminDep) -> dict:
    """Replace the addresses the robot link may reach (an admin's; kept over restarts, over
    TEACHBENCH_ROBOT_ADDRESSES). 422 naming an entry that is no network, address or known host."""
    try:
        link.set_allowed(body.entries)
    except ValueError as error:
        raise Invalid(f"entries: {error}") from None
    return {"entries": link.allowed_entries}


@router.post("/stop", response_model=MotionStopped)
def stop_motion(link: LinkDep, _: ViewerDep) -> dict:
    """Kill every motion of the arms and head where they are (killTasksUsingResources): anyone
    signed in may, as anyone in the room may press the robot's own button."""
    return link.stop_motion()
