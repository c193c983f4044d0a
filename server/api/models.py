"""Trained models: list, detail (metrics, report), accept/reject, bench map, teach here next,
download, report files, delete; and predict."""

from __future__ import annotations

import json
from typing import Annotated, Any, Literal

from fastapi import APIRouter, HTTPException, Query
from fastapi.responses import FileResponse, Response
from pydantic import BaseModel
from sqlalchemy import func, select

from server.api.deps import (
    ERRORS,
    READS_ONLY,
    AdminDep,
    ArtifactsDep,
    ReviewerDep,
    SessionDep,
    SessionRoute,
    ViewerDep,
    json_response,
)
from server.api.schemas import (
    BenchMapPublic,
    ModelPublic,
    ModelsPublic,
    ModelUpdate,
    PredictRequest,
    PredictResponse,
    SuggestionsPublic,
)
from server.domain import comparisons, coverage, decisions, snapshots
from server.domain import predict as prediction
from server.domain.errors import get_or_raise
from storage.models import Model

router = APIRouter(prefix="/api/models", tags=["models"], responses=ERRORS, route_class=SessionRoute)
predict_router = APIRouter(prefix="/api/predict", tags=["predict"], responses=ERRORS, route_class=SessionRoute)


@router.get("", response_model=ModelsPublic)
def list_models(session: SessionDep, kind: str | None = None, arm: str | None = None) -> ModelsPublic:
    query = select(Model)
    if kind:
        query = query.where(Model.kind == kind)
    if arm:
        query = query.where(Model.arm == arm)
    count = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(Model.id.desc())).all()
    serving = decisions.serving_ids(session)
    return ModelsPublic(data=[public(m, serving) for m in rows], count=count)


def public(model: Model, serving: set[int]) -> ModelPublic:
    return ModelPublic.model_validate(model).model_copy(update={"serving": model.id in serving})


@router.patch("/{model_id}", response_model=ModelPublic)
def update_model(model_id: int, body: ModelUpdate, session: SessionDep, who: ReviewerDep) -> ModelPublic:
    """Accept a model (predict and the 3D view's closed loop then use it for its arm) or reject it
    with a note; ``decision: null`` withdraws the verdict."""
    model = decisions.decide(session, model_id, body.decision, body.decision_note, who.name)
    return public(model, decisions.serving_ids(session))


Count = Annotated[int, Query(ge=1, le=20, description="how many placements to suggest")]


@router.get("/teach-next", response_model=SuggestionsPublic)
def teach_next_for_arm(
    session: SessionDep, artifacts: ArtifactsDep, arm: Literal["left", "right"], count: Count = 1
) -> SuggestionsPublic:
    """Where to put the cube for the next taught grasp: where the generator predict serves for the
    arm (accepted, else newest) is worst on its bench map, spread apart."""
    model, suggestions = coverage.suggest_for_arm(session, artifacts, arm, count)
    return SuggestionsPublic(model_id=model.id, arm=arm, count=len(suggestions["data"]), **suggestions)


class ModelData(BaseModel):
    """What a model learned from (its snapshot) and what changed since, in a sentence and exactly."""

    model_id: int
    snapshot_id: int | None
    arms: dict[str, dict[str, int]]  # per arm: demos, used, rejected, corrections, targets
    changed_since: int | None  # demos added, removed or changed since (None: not known)
    diff: dict[str, Any] | None
    data_sha256: str | None  # what it learned from, fingerprinted: equal for two models exactly when their data is
    sentence: str


@router.get("/{model_id}/data", response_model=ModelData)
def model_data(model_id: int, session: SessionDep) -> dict:
    """ "trained on 92 of 96 demos of the left arm (4 rejected) · snapshot 14 · 3 demos changed
    since", with the diff from the snapshot to the data now."""
    return snapshots.model_data(session, model_id)


@router.get("/compare")
def compare(
    session: SessionDep,
    artifacts: ArtifactsDep,
    ids: Annotated[list[int], Query(min_length=2, max_length=20, description="the generators, all of one arm")],
) -> dict:
    """Generators of one arm side by side with intervals (bootstrap medians, Wilson rates), the
    pairwise tests (Holm-adjusted) and significance groups: models sharing a letter are not
    separated by the data."""
    return comparisons.compare_models(session, artifacts, ids)


@router.get("/{model_id}/teach-next", response_model=SuggestionsPublic)
def teach_next(model_id: int, session: SessionDep, artifacts: ArtifactsDep, count: Count = 1) -> SuggestionsPublic:
    model = get_or_raise(session, Model, model_id)
    suggestions = coverage.suggest_for_model(session, artifacts, model, count)
    return SuggestionsPublic(model_id=model.id, arm=model.arm, count=len(suggestions["data"]), **suggestions)


@router.get("/{model_id}/bench-map", response_model=BenchMapPublic)
def bench_map(model_id: int, session: SessionDep, artifacts: ArtifactsDep) -> BenchMapPublic:
    """The generator's grasp-point error over the reachable bench, measured when it was evaluated."""
    model = get_or_raise(session, Model, model_id)
    return BenchMapPublic(model_id=model.id, **coverage.bench_map_of(artifacts, model).as_dict())


@router.get("/{model_id}")
def get_model(model_id: int, session: SessionDep, artifacts: ArtifactsDep) -> dict:
    model = get_or_raise(session, Model, model_id)
    report = None
    if model.report:
        report_file = artifacts.path(model.report) / "report.json"
        report = json.loads(report_file.read_text()) if report_file.exists() else None
    figures = sorted(p.name for p in artifacts.path(model.report).glob("*.png")) if model.report else []
    summary = public(model, decisions.serving_ids(session)).model_dump(mode="json")
    evaluation = coverage.report_entry(artifacts, model)
    return {**summary, "report_data": report, "evaluation": evaluation, "figures": figures}


@router.get("/{model_id}/download")
def download_model(model_id: int, session: SessionDep, artifacts: ArtifactsDep) -> FileResponse:
    model = get_or_raise(session, Model, model_id)
    path = artifacts.path(model.artifact)
    return FileResponse(path, filename=f"model{model.id}-{path.name}")


@router.get(
    "/{model_id}/trajectories.mcap",
    response_class=Response,
    responses={200: {"content": {"application/octet-stream": {}}}},
)
def trajectories_mcap(model_id: int, session: SessionDep, artifacts: ArtifactsDep) -> Response:
    """An MCAP log (for Foxglove) of what the generator makes for each camera sighting of its arm's
    targets: ``/joint_states`` per trajectory, with the target and the sighting it was made for."""
    from server.exchange.mcap_log import write_mcap  # mcap: imported where a file is written

    model = get_or_raise(session, Model, model_id)
    data = write_mcap(prediction.generated_trajectories(session, artifacts, model))
    name = f"model{model.id}-trajectories.mcap"
    return Response(
        data, media_type="application/octet-stream", headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )


@router.get("/{model_id}/report/{name}")
def report_file(model_id: int, name: str, session: SessionDep, artifacts: ArtifactsDep) -> FileResponse:
    model = get_or_raise(session, Model, model_id)
    if not model.report or "/" in name or not (artifacts.path(model.report) / name).is_file():
        raise HTTPException(404, f"model {model_id} has no report file {name!r}")
    return FileResponse(artifacts.path(model.report) / name)


@router.delete("/{model_id}", status_code=204)
def delete_model(model_id: int, session: SessionDep, artifacts: ArtifactsDep, _: AdminDep) -> None:
    model = get_or_raise(session, Model, model_id)
    artifact = model.artifact
    session.delete(model)
    session.commit()
    artifacts.remove(artifact)


# On the event loop: one trajectory is a few milliseconds of work that holds the GIL throughout,
# so a worker thread would only add its hop.
@predict_router.post("", response_model=PredictResponse, openapi_extra=READS_ONLY)
async def predict(body: PredictRequest, session: SessionDep, artifacts: ArtifactsDep, _: ViewerDep) -> Response:
    """The serving SVM chooses the arm; that arm's serving generator makes the trajectory; the
    safety filter checks it."""
    observation = body.model_dump(include={"cx", "cy", "head_pitch", "head_yaw"})
    made = prediction.predict(session, artifacts, observation, {"left": body.left_joints, "right": body.right_joints})
    return json_response({**made.__dict__, "trajectory": made.trajectory.tolist()})
