"""Drive the 3D view from the web UI: show a demo, template, dataset rows, prediction or model."""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Request
from pydantic import BaseModel, Field

from server.api.deps import ERRORS, ArtifactsDep, ErrorPublic, SessionDep, SessionRoute, TeacherDep, ViewerDep
from server.api.guard import PRINCIPAL
from server.api.schemas import Body, JointValues, PredictRequest
from server.core.records import validate_joint_array
from server.domain.errors import Unauthenticated
from server.domain.predict import predict
from server.robot import workbench as wb
from server.view.shown import RECORD_RATE_HZ, Shown, Track, api_owner
from storage.models import Demo

if TYPE_CHECKING:  # the view runs in the primary alone; an API process forwards its routes there
    from server.view.view import TeachView


router = APIRouter(
    prefix="/api/view",
    tags=["view"],
    responses={**ERRORS, 503: {"model": ErrorPublic, "description": "No 3D view"}},
    route_class=SessionRoute,
)


class ShowRequest(Body):
    what: Literal["demo", "template", "dataset", "prediction", "model"]
    id: int | None = None
    rows: list[int] = Field(default_factory=lambda: [0])  # dataset rows to overlay
    count: int = Field(20, ge=1, le=100)  # perturbed starts for a model's test case
    prediction: PredictRequest | None = None


class ShownTrack(BaseModel):
    arm: Literal["left", "right"]
    label: str
    samples: int


class ShownPublic(BaseModel):
    """What the view now replays."""

    title: str
    rate_hz: float
    tracks: list[ShownTrack]


class RegionsPublic(BaseModel):
    """The serving hand selector's regions on the bench, and the training points shown on it."""

    model_id: int
    visible_points: int = Field(description="training sightings whose mark the bench shows")
    left: int
    right: int


class MessagePublic(BaseModel):
    message: str


class CubePlaced(BaseModel):
    x: float
    y: float


def _view(request: Request) -> TeachView:
    view = request.app.state.view
    if view is None:
        raise HTTPException(503, "the 3D view is not running (TEACHBENCH_VIEW=false)")
    return view


class ViewTicket(BaseModel):
    ticket: str  # for the view's websocket URL: ?websocket=ws://host:port/?ticket=…
    expires_s: float


@router.get("/ticket", response_model=ViewTicket)
def ticket(request: Request) -> ViewTicket:
    """A ticket naming the requester (signed by the view, valid a minute) that opens the 3D view
    as them: its teaching controls then follow their role."""
    principal = request.scope.get("state", {}).get(PRINCIPAL)
    if principal is None:
        raise Unauthenticated("sign in first")
    from server.view.access import TICKET_S  # viser: in the primary alone

    return ViewTicket(ticket=_view(request).access.issue_ticket(principal), expires_s=TICKET_S)


@router.post("/show", response_model=ShownPublic)
def show(body: ShowRequest, request: Request, session: SessionDep, artifacts: ArtifactsDep, _: ViewerDep) -> dict:
    from server.view import actions  # the view (viser, pybullet): in the primary alone

    view = _view(request)
    if body.what != "prediction" and body.id is None:
        raise HTTPException(422, f"id: showing a {body.what} needs its id")
    if body.what == "demo":
        shown = actions.demo_shown(session, body.id)  # type: ignore[arg-type]
    elif body.what == "template":
        shown = actions.template_shown(session, body.id)  # type: ignore[arg-type]
    elif body.what == "dataset":
        shown = actions.dataset_shown(session, artifacts, body.id, body.rows)  # type: ignore[arg-type]
    elif body.what == "model":
        shown = actions.model_shown(session, artifacts, body.id, body.count, np.random.default_rng(0))  # type: ignore[arg-type]
    else:
        if body.prediction is None:
            raise HTTPException(422, "prediction: give the observation and both arms' joints")
        asked = body.prediction
        observation = asked.model_dump(include={"cx", "cy", "head_pitch", "head_yaw"})
        result = predict(session, artifacts, observation, {"left": asked.left_joints, "right": asked.right_joints})
        rate = (len(result.trajectory) - 1) / result.duration_s
        shown = Shown(f"prediction ({result.arm} arm)", rate, [Track(result.arm, result.trajectory, "prediction")])
    return view.show(shown)


@router.post("/regions", response_model=RegionsPublic)
def regions(request: Request, session: SessionDep, artifacts: ArtifactsDep, _: ViewerDep) -> dict:
    from server.view import actions  # the view (viser, pybullet): in the primary alone

    return actions.show_regions(_view(request), session, artifacts)


class BenchMapRequest(Body):
    arm: Literal["left", "right"]


@router.post("/bench-map", response_model=MessagePublic)
def bench_map(
    body: BenchMapRequest, request: Request, session: SessionDep, artifacts: ArtifactsDep, _: ViewerDep
) -> dict:
    """The bench map of the generator predict serves for the arm on the 3D bench, with its "teach here next" flags."""
    from server.view import actions  # the view (viser, pybullet): in the primary alone

    return {"message": actions.show_bench_map(_view(request), session, artifacts, body.arm)}


HALF_CUBE = wb.CUBE_SIZE / 2


class CubeRequest(Body):
    """The cube's centre on the bench (torso frame, m): the whole cube on the bench top."""

    x: float = Field(ge=wb.BENCH_X_RANGE[0] + HALF_CUBE, le=wb.BENCH_X_RANGE[1] - HALF_CUBE, allow_inf_nan=False)
    y: float = Field(ge=wb.BENCH_Y_RANGE[0] + HALF_CUBE, le=wb.BENCH_Y_RANGE[1] - HALF_CUBE, allow_inf_nan=False)


@router.post("/cube", response_model=CubePlaced)
def cube(body: CubeRequest, request: Request, _: TeacherDep) -> dict:
    """Put the simulated cube somewhere on the bench, e.g. at a "teach here next" placement."""
    from server.view import actions  # the view (viser, pybullet): in the primary alone

    return actions.move_cube(_view(request), body.x, body.y)


# --- teaching in the view, as its panel does it -------------------------------------------------


class ViewRecordingPublic(BaseModel):
    arm: str
    owner: str  # "tab N" or "the API": the one that may stop it
    samples: int
    seconds: float


class ViewStatePublic(BaseModel):
    posture: dict[str, float]  # every joint the view shows, rad
    moving: dict[str, bool]  # per arm: on its way to a goal
    moved_by: str  # who last moved the shared robot
    recording: ViewRecordingPublic | None
    locked: str | None  # why the view may not be taught now (it follows a connected robot)


def _state(view: TeachView) -> ViewStatePublic:
    with view.lock:
        recording = view.recording
        return ViewStatePublic(
            posture=dict(view.posture),
            moving={arm: follower.moving for arm, follower in view.followers.items()},
            moved_by=view.moved_by,
            recording=None
            if recording is None
            else ViewRecordingPublic(
                arm=recording.arm,
                owner=recording.owner,
                samples=len(recording.samples),
                seconds=len(recording.samples) / RECORD_RATE_HZ,
            ),
            locked=view.locked_by_twin(),
        )


@router.get("/state", response_model=ViewStatePublic)
def state(request: Request) -> ViewStatePublic:
    """The simulated robot's posture, whether each arm is moving, and the recording, if one runs."""
    return _state(_view(request))


class ArmGoalRequest(Body):
    arm: Literal["left", "right"]
    joints: JointValues  # the goal, rad (clipped to the arm's limits)


@router.post("/arm", response_model=ViewStatePublic)
def move_arm(body: ArmGoalRequest, request: Request, _: TeacherDep) -> ViewStatePublic:
    """Send the simulated arm towards ``joints``, as a drag of the hand or a slider does: it moves
    there at NAOqi's joint speeds, with bounded acceleration and jerk. 409 ``twin_following``
    while the view follows a connected robot."""
    view = _view(request)
    goal = validate_joint_array(body.arm, [body.joints], "joints")[0]  # a goal past the arm's limits is refused
    view.check_teachable()
    view.move_arm_towards(body.arm, goal)
    return _state(view)


class ViewRecordRequest(Body):
    arm: Literal["left", "right"]


@router.post("/recording", response_model=ViewStatePublic)
def start_recording(body: ViewRecordRequest, request: Request, who: TeacherDep) -> ViewStatePublic:
    """Record the simulated arm at 50 Hz for the requester. 409 ``recording_in_progress`` while a
    tab or the API records, ``twin_following`` while the view follows a connected robot."""
    view = _view(request)
    view.start_recording(body.arm, api_owner(who.name), who)
    return _state(view)


class ViewRecordingSaved(BaseModel):
    demo_id: int
    samples: int  # as stored: the holds before and after the motion trimmed


@router.post("/recording/stop", response_model=ViewRecordingSaved)
def stop_recording(request: Request, session: SessionDep, who: TeacherDep) -> ViewRecordingSaved:
    """End the requester's recording into a demo (source ``sim``). 409 ``not_recording``, or
    ``recording_not_yours`` when a tab's or another user's recording runs; 422 when the arm did
    not move."""
    from server.view import actions  # the view (viser, pybullet): in the primary alone

    recording = _view(request).stop_recording(api_owner(who.name))
    samples = np.array(recording.samples).reshape(-1, 5)
    demo_id = actions.save_recording(session, recording.arm, samples, RECORD_RATE_HZ, recording.by)
    demo = session.get(Demo, demo_id)
    return ViewRecordingSaved(demo_id=demo_id, samples=demo.sample_count if demo is not None else 0)


class ViewCaptureRequest(Body):
    arm: Literal["left", "right"]
    allow_duplicate: bool = Field(False, strict=True)


class ViewCaptured(BaseModel):
    target_id: int


@router.post("/capture", response_model=ViewCaptured)
def capture(
    body: ViewCaptureRequest, request: Request, session: SessionDep, artifacts: ArtifactsDep, who: TeacherDep
) -> ViewCaptured:
    """The arm's posture as a target, with what the mouth camera sees of the mark, as the panel's
    Capture does. 422 unless the hand is on the mark; 409 ``duplicate_target`` or ``twin_following``."""
    from server.view import actions  # the view (viser, pybullet): in the primary alone

    target_id = actions.capture_target(
        _view(request), session, artifacts, request.app.state.scene, body.arm, who, body.allow_duplicate
    )
    return ViewCaptured(target_id=target_id)
