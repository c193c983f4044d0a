"""Demonstrations: create, import files, list/filter/sort/page, label, delete."""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, HTTPException, Query, UploadFile
from sqlalchemy import func, select

from server.api.deps import SessionDep, SettingsDep, get_or_404, read_upload, require_token
from server.api.schemas import DemoCreate, DemoDetail, DemoPublic, DemosPublic, DemoUpdate
from server.formats import FormatError, parse_demo, validate_rate, validate_samples
from storage.models import Demo

router = APIRouter(prefix="/api/demos", tags=["demos"], dependencies=[Depends(require_token)])

SORTABLE = {"id": Demo.id, "created_at": Demo.created_at, "arm": Demo.arm, "status": Demo.status, "task": Demo.task}


def demo_public(demo: Demo) -> DemoPublic:
    count = int(demo.array.shape[0])
    return DemoPublic.model_validate(
        {
            **{k: getattr(demo, k) for k in DemoPublic.model_fields if hasattr(demo, k)},
            "sample_count": count,
            "duration_s": (count - 1) / demo.rate_hz,
        }
    )


def new_demo(arm: str, rate_hz: float, samples, where: str, **fields) -> Demo:
    """A validated demo row (not yet added); FormatError names the problem."""
    rate = validate_rate(rate_hz, where)
    array = validate_samples(arm, samples, where)  # type: ignore[arg-type]
    demo = Demo(arm=arm, rate_hz=rate, **fields)
    demo.array = array
    return demo


def _unprocessable(error: FormatError) -> HTTPException:
    return HTTPException(422, str(error))


@router.post("", response_model=DemoPublic, status_code=201)
def create_demo(body: DemoCreate, session: SessionDep) -> DemoPublic:
    try:
        demo = new_demo(
            body.arm,
            body.rate_hz,
            body.samples,
            "samples",
            task=body.task,
            source=body.source,
            notes=body.notes,
            tags=body.tags,
        )
    except FormatError as error:
        raise _unprocessable(error) from None
    session.add(demo)
    session.commit()
    return demo_public(demo)


@router.post("/import", response_model=DemosPublic, status_code=201)
async def import_demos(files: list[UploadFile], session: SessionDep, settings: SettingsDep) -> DemosPublic:
    """CSV / JSON / NPZ files as written by ``teachbench example-data``; all or nothing."""
    rows = []
    for upload in files:
        name = upload.filename or "upload"
        data = await read_upload(upload, settings, name)
        try:
            parsed = parse_demo(name, data)
        except FormatError as error:
            raise _unprocessable(error) from None
        demo = Demo(
            arm=parsed.arm,
            rate_hz=parsed.rate_hz,
            task=parsed.task,
            source="upload",
            notes=parsed.notes,
            meta={"file": name, **parsed.meta},
        )
        demo.array = parsed.samples
        rows.append(demo)
    session.add_all(rows)
    session.commit()
    return DemosPublic(data=[demo_public(d) for d in rows], count=len(rows))


@router.get("", response_model=DemosPublic)
def list_demos(
    session: SessionDep,
    arm: Literal["left", "right"] | None = None,
    status: Literal["new", "accepted", "rejected"] | None = None,
    task: str | None = None,
    source: Literal["sim", "robot", "upload"] | None = None,
    tag: str | None = None,
    sort: str = Query("id", description="id, created_at, arm, status or task; prefix - for descending"),
    offset: int = Query(0, ge=0, le=10**9),
    limit: int = Query(50, ge=1, le=500),
) -> DemosPublic:
    query = select(Demo)
    for column, value in ((Demo.arm, arm), (Demo.status, status), (Demo.task, task), (Demo.source, source)):
        if value is not None:
            query = query.where(column == value)
    demos = session.scalars(query).all() if tag else None
    key = sort.removeprefix("-")
    if key not in SORTABLE:
        raise HTTPException(422, f"sort: unknown column {key!r} (use {', '.join(SORTABLE)})")
    order = SORTABLE[key].desc() if sort.startswith("-") else SORTABLE[key].asc()
    if demos is not None:  # tags are a JSON list: filter in Python, portable across databases
        ids = [d.id for d in demos if tag in d.tags]
        query = query.where(Demo.id.in_(ids))
    count = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    page = session.scalars(query.order_by(order, Demo.id).offset(offset).limit(limit)).all()
    return DemosPublic(data=[demo_public(d) for d in page], count=count)


@router.get("/{demo_id}", response_model=DemoDetail)
def get_demo(demo_id: int, session: SessionDep) -> DemoDetail:
    demo = get_or_404(session, Demo, demo_id)
    return DemoDetail(**demo_public(demo).model_dump(), samples=demo.array.tolist())


@router.patch("/{demo_id}", response_model=DemoPublic)
def update_demo(demo_id: int, body: DemoUpdate, session: SessionDep) -> DemoPublic:
    demo = get_or_404(session, Demo, demo_id)
    changes = body.model_dump(exclude_unset=True, exclude_none=True)  # null means "leave as is"
    if changes.get("arm") and changes["arm"] != demo.arm:
        try:
            validate_samples(changes["arm"], demo.array, "samples")
        except FormatError as error:
            raise HTTPException(422, f"arm: the samples do not fit the {changes['arm']} arm ({error})") from None
    duration = demo_public(demo).duration_s
    for segment in changes.get("segments") or []:
        if segment["end_s"] > duration + 1e-6:
            raise HTTPException(422, f"segments: {segment['name']!r} ends after the demo ({duration:.2f} s)")
    for key, value in changes.items():
        setattr(demo, key, value)
    session.commit()
    return demo_public(demo)


@router.delete("/{demo_id}", status_code=204)
def delete_demo(demo_id: int, session: SessionDep) -> None:
    session.delete(get_or_404(session, Demo, demo_id))
    session.commit()
