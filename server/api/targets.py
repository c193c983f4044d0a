"""Target records: the taught grasp posture J_T and its observations of the mark."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Form, HTTPException, Query, UploadFile
from fastapi.responses import FileResponse
from sqlalchemy import func, select

from server.api.deps import (
    ERRORS,
    AdminDep,
    ArtifactsDep,
    SessionDep,
    SessionRoute,
    SettingsDep,
    TeacherDep,
    read_upload,
)
from server.api.robot import mark_in_image
from server.api.schemas import (
    DemoPublic,
    DemosPublic,
    ObservationPublic,
    TargetCreate,
    TargetPublic,
    TargetsPublic,
    TargetUpdate,
)
from server.core.roles import check_owner
from server.domain import targets
from server.domain.demos import demos_of_target
from server.domain.errors import Conflict, get_or_raise
from server.domain.targets import Sighting, sighting_offsets_mm, sighting_warning
from server.robot.kinematics import arm_fk, arm_joint_names
from storage.models import Observation, Target

router = APIRouter(prefix="/api/targets", tags=["targets"], responses=ERRORS, route_class=SessionRoute)


def target_public(target: Target) -> TargetPublic:
    joints = target.array
    return TargetPublic(
        id=target.id,
        arm=target.arm,
        joints=joints.tolist(),
        joint_names=arm_joint_names(target.arm),  # type: ignore[arg-type]
        grasp_point=arm_fk(target.arm, joints[None])[0][0].round(4).tolist(),  # type: ignore[arg-type]
        cube_xy=target.meta.get("cube_xy"),
        notes=target.notes,
        created_by=target.created_by,
        observations=observations_public(target.observations),
    )


def observations_public(observations: list[Observation]) -> list[ObservationPublic]:
    offsets = sighting_offsets_mm(observations)
    return [
        ObservationPublic.model_validate(o).model_copy(update={"offset_mm": off, "warning": sighting_warning(off)})
        for o, off in zip(observations, offsets, strict=True)
    ]


@router.post("", response_model=TargetPublic, status_code=201)
def create_target(
    body: TargetCreate,
    session: SessionDep,
    artifacts: ArtifactsDep,
    who: TeacherDep,
    allow_duplicate: bool = Query(
        False, description="store it even where the arm already has a target, or when it takes another's demos"
    ),
) -> TargetPublic:
    """A grasp posture J_T with sightings; 409 (nothing stored) when a target of the arm already
    grasps within 20 mm, or when demos counted as another target's would count as this one's."""
    sightings = [Sighting(**o.model_dump()) for o in body.observations]
    try:
        target = targets.create_target(
            session,
            artifacts,
            body.arm,
            body.joints,
            sightings,
            body.notes,
            allow_duplicate=allow_duplicate,
            by=who.name,
        )
    except Conflict as error:
        raise Conflict(f"{error} (?allow_duplicate=true)", code=error.code) from None
    return target_public(target)


@router.post("/capture", response_model=TargetPublic, status_code=201)
def capture_target(
    session: SessionDep,
    settings: SettingsDep,
    artifacts: ArtifactsDep,
    who: TeacherDep,
    arm: Annotated[Literal["left", "right"], Form()],
    joints: Annotated[list[float], Form(min_length=5, max_length=5)],
    head_pitch: Annotated[float, Form()],
    head_yaw: Annotated[float, Form()],
    image: UploadFile,
    allow_duplicate: bool = Query(False, description="store it even where the arm already has a target"),
) -> TargetPublic:
    """A target captured on a robot (the bridge, the Robot page): the arm's posture, the head
    angles and the mouth camera's picture; 422 (nothing stored) when the picture shows no mark or
    the hand is not on it, 409 as for any new target."""
    data = read_upload(image, settings, "image")
    try:
        target = targets.capture_target(
            session, artifacts, arm, joints, head_pitch, head_yaw, data, allow_duplicate=allow_duplicate, by=who.name
        )
    except Conflict as error:
        raise Conflict(f"{error} (?allow_duplicate=true)", code=error.code) from None
    return target_public(target)


@router.get("", response_model=TargetsPublic)
def list_targets(
    session: SessionDep,
    arm: str | None = None,
    offset: int = Query(0, ge=0, le=10**9),
    limit: int = Query(100, ge=1, le=1000),
) -> TargetsPublic:
    query = select(Target) if arm is None else select(Target).where(Target.arm == arm)
    count = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(Target.id).offset(offset).limit(limit)).all()
    return TargetsPublic(data=[target_public(t) for t in rows], count=count)


@router.get("/{target_id}", response_model=TargetPublic)
def get_target(target_id: int, session: SessionDep) -> TargetPublic:
    return target_public(get_or_raise(session, Target, target_id))


@router.get("/{target_id}/demos", response_model=DemosPublic)
def target_demos(target_id: int, session: SessionDep) -> DemosPublic:
    """Every (non-rejected) demo that grasps this target: its final posture is nearest this J_T."""
    rows = demos_of_target(session, get_or_raise(session, Target, target_id))
    return DemosPublic(data=[DemoPublic.model_validate(d) for d in rows], count=len(rows))


@router.patch("/{target_id}", response_model=TargetPublic)
def update_target(target_id: int, body: TargetUpdate, session: SessionDep, who: TeacherDep) -> TargetPublic:
    target = get_or_raise(session, Target, target_id)
    check_owner(who, target.created_by, f"target {target_id}")
    if body.notes is not None:
        target.notes = body.notes
    session.commit()
    return target_public(target)


@router.delete("/{target_id}", status_code=204)
def delete_target(target_id: int, session: SessionDep, artifacts: ArtifactsDep, _: AdminDep) -> None:
    targets.delete_target(session, artifacts, target_id)


@router.post("/{target_id}/observations", response_model=ObservationPublic, status_code=201)
def add_observation(
    target_id: int,
    session: SessionDep,
    settings: SettingsDep,
    artifacts: ArtifactsDep,
    who: TeacherDep,
    head_pitch: float = Form(),
    head_yaw: float = Form(),
    cx: float | None = Form(None),
    cy: float | None = Form(None),
    image: UploadFile | None = None,
) -> ObservationPublic:
    """Numbers (cx, cy, head angles), or an image from which the mark is detected (422 if none)."""
    get_or_raise(session, Target, target_id)
    if image is None:
        if cx is None or cy is None:
            raise HTTPException(422, "give cx and cy, or an image to detect the mark in")
        sighting = Sighting(cx, cy, head_pitch, head_yaw)
    else:
        data = read_upload(image, settings, "image")
        found = mark_in_image(data)
        sighting = Sighting(*found.centre(), head_pitch, head_yaw, image=data, detected=True)
    observation = targets.add_sighting(session, artifacts, target_id, sighting, who)
    return observations_public(observation.target.observations)[-1]  # with how it agrees with the others


@router.delete("/{target_id}/observations/{observation_id}", status_code=204)
def delete_observation(
    target_id: int, observation_id: int, session: SessionDep, artifacts: ArtifactsDep, _: AdminDep
) -> None:
    targets.delete_sighting(session, artifacts, target_id, observation_id)


@router.get(
    "/{target_id}/observations/{observation_id}/image",
    response_class=FileResponse,
    responses={200: {"content": {"image/png": {}, "image/jpeg": {}}, "description": "the picture as taken"}},
)
def observation_image(target_id: int, observation_id: int, session: SessionDep, artifacts: ArtifactsDep):
    observation = targets.observation_of(session, target_id, observation_id)
    if not observation.image:
        raise HTTPException(404, f"observation {observation_id} of target {target_id} has no image")
    return FileResponse(artifacts.path(observation.image))
