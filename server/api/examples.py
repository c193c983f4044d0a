"""The bundled example data set, read-only: what the synthetic demonstrator recorded."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request
from fastapi.responses import FileResponse
from pydantic import BaseModel

from server.example_data import BUNDLED_EXAMPLE_DIR
from server.formats import DataDir

router = APIRouter(prefix="/api/examples", tags=["examples"])


class ExampleTarget(BaseModel):
    index: int
    arm: str
    joints: list[float]
    observations: list[dict]


class ExamplesPublic(BaseModel):
    demos: dict[str, int]
    targets: list[ExampleTarget]


def _examples(request: Request) -> DataDir:
    data = request.app.state.examples
    if data is None:
        raise HTTPException(404, "the example data set is not loaded: start the server with --example")
    return data


@router.get("", response_model=ExamplesPublic)
def list_examples(request: Request) -> ExamplesPublic:
    data = _examples(request)
    demos = {arm: sum(d.arm == arm for d in data.demos) for arm in ("left", "right")}
    targets = [
        ExampleTarget(index=i, arm=t.arm, joints=t.joints.tolist(), observations=[o.__dict__ for o in t.observations])
        for i, t in enumerate(data.targets)
    ]
    return ExamplesPublic(demos=demos, targets=targets)


@router.get("/images/{name}")
def example_image(name: str, request: Request) -> FileResponse:
    _examples(request)
    path = (BUNDLED_EXAMPLE_DIR / "images" / name).resolve()
    if path.parent != (BUNDLED_EXAMPLE_DIR / "images").resolve() or not path.is_file():
        raise HTTPException(404, f"no example image {name!r}")
    return FileResponse(path, media_type="image/png")
