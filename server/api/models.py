"""Trained models: list, detail (metrics, report), download, report files, delete; and predict."""

from __future__ import annotations

import json

import numpy as np
from fastapi import APIRouter, Depends, HTTPException
from fastapi.responses import FileResponse
from sqlalchemy import func, select

from server.api.deps import ArtifactsDep, SessionDep, get_or_404, require_token
from server.api.schemas import ModelPublic, ModelsPublic, PredictRequest, PredictResponse
from server.formats import FormatError, validate_joint_array, validate_observation
from server.learning.dataset import observation_features
from server.learning.safety import check_trajectory
from server.robot.camera import CameraModel
from server.robot.kinematics import ARMS
from server.trained import NoModel, latest_policy, latest_selector
from storage.models import Model

router = APIRouter(prefix="/api/models", tags=["models"], dependencies=[Depends(require_token)])
predict_router = APIRouter(prefix="/api/predict", tags=["predict"], dependencies=[Depends(require_token)])


@router.get("", response_model=ModelsPublic)
def list_models(session: SessionDep, kind: str | None = None, arm: str | None = None) -> ModelsPublic:
    query = select(Model)
    if kind:
        query = query.where(Model.kind == kind)
    if arm:
        query = query.where(Model.arm == arm)
    count = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(Model.id.desc())).all()
    return ModelsPublic(data=[ModelPublic.model_validate(m) for m in rows], count=count)


@router.get("/{model_id}")
def get_model(model_id: int, session: SessionDep, artifacts: ArtifactsDep) -> dict:
    model = get_or_404(session, Model, model_id)
    report = None
    if model.report:
        report_file = artifacts.path(model.report) / "report.json"
        report = json.loads(report_file.read_text()) if report_file.exists() else None
    figures = sorted(p.name for p in artifacts.path(model.report).glob("*.png")) if model.report else []
    return {**ModelPublic.model_validate(model).model_dump(mode="json"), "report_data": report, "figures": figures}


@router.get("/{model_id}/download")
def download_model(model_id: int, session: SessionDep, artifacts: ArtifactsDep) -> FileResponse:
    model = get_or_404(session, Model, model_id)
    path = artifacts.path(model.artifact)
    return FileResponse(path, filename=f"model{model.id}-{path.name}")


@router.get("/{model_id}/report/{name}")
def report_file(model_id: int, name: str, session: SessionDep, artifacts: ArtifactsDep) -> FileResponse:
    model = get_or_404(session, Model, model_id)
    if not model.report or "/" in name or not (artifacts.path(model.report) / name).is_file():
        raise HTTPException(404, f"model {model_id} has no report file {name!r}")
    return FileResponse(artifacts.path(model.report) / name)


@router.delete("/{model_id}", status_code=204)
def delete_model(model_id: int, session: SessionDep, artifacts: ArtifactsDep) -> None:
    model = get_or_404(session, Model, model_id)
    artifact = model.artifact
    session.delete(model)
    session.commit()
    artifacts.remove(artifact)


@predict_router.post("", response_model=PredictResponse)
def predict(body: PredictRequest, session: SessionDep, artifacts: ArtifactsDep) -> PredictResponse:
    """SVM chooses the arm; that arm's newest GRU makes the trajectory; the safety filter checks it."""
    try:
        observation = validate_observation(body.model_dump(), "observation")
        joints = {arm: validate_joint_array(arm, [getattr(body, f"{arm}_joints")], f"{arm}_joints")[0] for arm in ARMS}
    except FormatError as error:
        raise HTTPException(422, str(error)) from None
    row = np.array([[observation.cx, observation.cy, observation.head_pitch, observation.head_yaw]])
    try:
        selector, selector_row = latest_selector(session, artifacts)
        arm = ARMS[int(selector.predict(row)[0])]
        policy, generator_row = latest_policy(session, artifacts, arm)
    except NoModel as error:
        raise HTTPException(409, str(error)) from None
    features = observation_features(row, policy.mode, CameraModel())[0]
    waypoints = policy.generator.generate(np.concatenate([features, joints[arm]])[None])[0]
    waypoints[0] = joints[arm]
    safe, report = check_trajectory(arm, waypoints, policy.duration_s)
    return PredictResponse(
        arm=arm,
        trajectory=safe.tolist(),
        duration_s=report.duration_s,
        safety=report.as_dict(),
        generator_id=generator_row.id,
        selector_id=selector_row.id,
    )
