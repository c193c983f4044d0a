"""Augmented data sets made by ``augment`` jobs: list, detail, download."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import FileResponse

from server.api.deps import ERRORS, ArtifactsDep, SessionDep, SessionRoute
from server.api.schemas import DatasetPublic
from server.domain.errors import get_or_raise
from storage.models import Dataset

router = APIRouter(prefix="/api/datasets", tags=["datasets"], responses=ERRORS, route_class=SessionRoute)


@router.get("", response_model=list[DatasetPublic])
def list_datasets(session: SessionDep) -> list[Dataset]:
    return list(session.query(Dataset).order_by(Dataset.id.desc()))


@router.get("/{dataset_id}", response_model=DatasetPublic)
def get_dataset(dataset_id: int, session: SessionDep) -> Dataset:
    return get_or_raise(session, Dataset, dataset_id)


@router.get("/{dataset_id}/download")
def download_dataset(dataset_id: int, session: SessionDep, artifacts: ArtifactsDep) -> FileResponse:
    dataset = get_or_raise(session, Dataset, dataset_id)
    return FileResponse(artifacts.path(dataset.artifact), filename=f"dataset{dataset.id}-{dataset.arm}.npz")
