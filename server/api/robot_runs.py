"""Real-robot trials: generated trajectories played on a robot, with where the hand ended."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Form, Query, UploadFile
from fastapi.exceptions import RequestValidationError
from pydantic import ValidationError

from server.api.deps import ERRORS, ArtifactsDep, SessionDep, SessionRoute, SettingsDep, TeacherDep, read_upload
from server.api.schemas import RobotRunCreate, RobotRunPublic, RobotRunsPublic
from server.core.values import ValueRefused, load_json
from server.domain.robot_runs import RanPlan, record_run, runs_of
from storage.models import MAX_ID

router = APIRouter(prefix="/api/robot-runs", tags=["robot-runs"], responses=ERRORS, route_class=SessionRoute)


@router.post("", response_model=RobotRunPublic, status_code=201)
def create_run(
    session: SessionDep,
    settings: SettingsDep,
    artifacts: ArtifactsDep,
    who: TeacherDep,
    run: Annotated[str, Form(description="the replay as JSON (RobotRunCreate)", max_length=2_000_000)],
    image: UploadFile | None = None,
) -> RobotRunPublic:
    """A replay on the robot with the mouth camera's picture after it (the bridge sends both)."""
    try:
        body = RobotRunCreate.model_validate(load_json(run, ("body", "run")))
    except ValueRefused as refused:
        raise RequestValidationError([{"loc": refused.loc, "msg": refused.problem, "type": "value_refused"}]) from None
    except ValidationError as error:
        errors = error.errors(include_url=False, include_context=False)
        raise RequestValidationError([{**e, "loc": ("body", "run", *e["loc"])} for e in errors]) from None
    data = None if image is None else read_upload(image, settings, "image")
    return RobotRunPublic.model_validate(record_run(session, artifacts, RanPlan(**body.model_dump()), data, who.name))


@router.get("", response_model=RobotRunsPublic)
def list_runs(
    session: SessionDep, generator_id: Annotated[int | None, Query(ge=1, le=MAX_ID)] = None
) -> RobotRunsPublic:
    rows = runs_of(session, generator_id)
    return RobotRunsPublic(data=[RobotRunPublic.model_validate(r) for r in rows], count=len(rows))
