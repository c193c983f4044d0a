"""Drive the 3D view from the web UI: show a demo, template, dataset rows, prediction or model."""

from __future__ import annotations

from typing import Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Request
from pydantic import BaseModel, Field

from server.api.deps import ERRORS, ArtifactsDep, ErrorPublic, SessionDep, SessionRoute
from server.api.schemas import PredictRequest
from server.domain.predict import predict
from server.robot import workbench as wb
from server.view import actions
from server.view.view import Shown, TeachView, Track

router = APIRouter(
    prefix="/api/view",
    tags=["view"],
    responses={**ERRORS, 503: {"model": ErrorPublic, "description": "No 3D view"}},
    route_class=SessionRoute,
)


class ShowRequest(BaseModel):
    what: Literal["demo", "template", "dataset", "prediction", "model"]
    id: int | None = None
    rows: list[int] = Field(default_factory=lambda: [0])  # dataset rows to overlay
    count: int = Field(20, ge=1, le=100)  # perturbed starts for a model's test case
    prediction: PredictRequest | None = None


def _view(request: Request) -> TeachView:
    view = request.app.state.view
    if view is None:
        raise HTTPException(503, "the 3D view is not running (TEACHBENCH_VIEW=false)")
    return view


@router.post("/show")
def show(body: ShowRequest, request: Request, session: SessionDep, artifacts: ArtifactsDep) -> dict:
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


@router.post("/regions")
def regions(request: Request, session: SessionDep, artifacts: ArtifactsDep) -> dict:
    return actions.show_regions(_view(request), session, artifacts)


class BenchMapRequest(BaseModel):
    arm: Literal["left", "right"]


@router.post("/bench-map")
def bench_map(body: BenchMapRequest, request: Request, session: SessionDep, artifacts: ArtifactsDep) -> dict:
    """The bench map of the generator predict serves for the arm on the 3D bench, with its "teach here next" flags."""
    return {"message": actions.show_bench_map(_view(request), session, artifacts, body.arm)}


HALF_CUBE = wb.CUBE_SIZE / 2


class CubeRequest(BaseModel):
    """The cube's centre on the bench (torso frame, m): the whole cube on the bench top."""

    x: float = Field(ge=wb.BENCH_X_RANGE[0] + HALF_CUBE, le=wb.BENCH_X_RANGE[1] - HALF_CUBE, allow_inf_nan=False)
    y: float = Field(ge=wb.BENCH_Y_RANGE[0] + HALF_CUBE, le=wb.BENCH_Y_RANGE[1] - HALF_CUBE, allow_inf_nan=False)


@router.post("/cube")
def cube(body: CubeRequest, request: Request) -> dict:
    """Put the simulated cube somewhere on the bench, e.g. at a "teach here next" placement."""
    return actions.move_cube(_view(request), body.x, body.y)
