"""Demonstrations: create, import files, list/filter/sort/page, label, propose segments, delete."""

from __future__ import annotations

from collections.abc import Mapping
from functools import cache
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Header, Query, Response, UploadFile
from fastapi.concurrency import run_in_threadpool
from sqlalchemy import Row, bindparam, func, select
from sqlalchemy.orm import Session

from server.api.deps import (
    ERRORS,
    AdminDep,
    ReviewerDep,
    SessionDep,
    SessionRoute,
    SettingsDep,
    TeacherDep,
    json_response,
    read_upload,
)
from server.api.schemas import (
    DemoCreate,
    DemoDetail,
    DemoPublic,
    DemosBulkDelete,
    DemosBulkResult,
    DemosBulkUpdate,
    DemosDeleted,
    DemoSource,
    DemosPublic,
    DemoUpdate,
    LabelChangePublic,
    LabelChangesPublic,
    SegmentProposalsPublic,
    SegmentProposalsRequest,
    SuspicionsPublic,
)
from server.domain import segments
from server.domain.demos import (
    bulk_update,
    delete_demos,
    downsampled,
    edit_labels,
    filter_values,
    import_demo_files,
    label_etag,
    motion_samples,
    narrowed,
    read_demo_row,
    read_demo_samples,
    score_suspicions,
    timed_demo,
)
from server.domain.errors import get_or_raise
from storage.db import read_rows, writer_turn
from storage.models import Demo, LabelChange

router = APIRouter(prefix="/api/demos", tags=["demos"], responses=ERRORS, route_class=SessionRoute)

SORTABLE = {
    "id": Demo.id,
    "created_at": Demo.created_at,
    "arm": Demo.arm,
    "status": Demo.status,
    "task": Demo.task,
    "suspicion": Demo.suspicion,
}
# The columns above, ascending or (prefix -) descending.
SORT_PATTERN = f"^-?({'|'.join(SORTABLE)})$"
# A demo as the API gives it: its columns as read, rendered by json_response without validating
# them again.
PUBLIC_FIELDS = tuple(DemoPublic.model_fields)


def public_demo(demo: Mapping[Any, Any]) -> dict:
    """A demo's fields as the API gives them, of its columns ``demo``."""
    return {name: demo[name] for name in PUBLIC_FIELDS}


@router.post("", response_model=DemoPublic, status_code=201)
def create_demo(body: DemoCreate, session: SessionDep, who: TeacherDep) -> Demo:
    demo = timed_demo(
        body.arm,
        body.rate_hz,
        body.samples,
        body.times,  # type: ignore[arg-type]
        "samples",
        task=body.task,
        source=body.source,
        notes=body.notes,
        tags=body.tags,
        created_by=who.name,
    )
    session.add(demo)
    session.commit()
    return demo


@router.post("/bulk", response_model=DemosBulkResult)
def bulk_update_demos(body: DemosBulkUpdate, session: SessionDep, who: TeacherDep) -> DemosBulkResult:
    """Status and tags for many demos at once (tags added and removed, never replaced); all or
    nothing. A teacher tags only the demos they recorded; a status takes a reviewer."""
    updated = bulk_update(session, body.ids, body.status, body.add_tags, body.remove_tags, who)
    return DemosBulkResult(updated=updated)


@router.post("/bulk-delete", response_model=DemosDeleted)
def bulk_delete_demos(body: DemosBulkDelete, session: SessionDep, _: AdminDep) -> DemosDeleted:
    """Delete many demos in one request: all of them, or (an unknown id: 404) none."""
    return DemosDeleted(deleted=delete_demos(session, body.ids))


@router.post("/suspicions", response_model=SuspicionsPublic)
def score_demo_suspicions(session: SessionDep, _: ReviewerDep) -> SuspicionsPublic:
    """Score every non-rejected demo against its arm's others (path by DTW to its grasp's other
    demos, duration, peak speed, start posture); list with ``sort=-suspicion`` to review the odd
    ones first."""
    return SuspicionsPublic(**score_suspicions(session))


@router.post("/segment-proposals", response_model=SegmentProposalsPublic)
def propose_segments(body: SegmentProposalsRequest, session: SessionDep, _: ReviewerDep) -> SegmentProposalsPublic:
    """Train the segmenter (an SVM over sliding windows, Lin et al.) on every demo with labelled
    segments and store its proposals on the others (or on ``demo_ids``) for the user to accept,
    edit or reject; also says how well it does on the labelled demos, each left out in turn."""
    return SegmentProposalsPublic(**segments.propose(session, body.demo_ids))


@router.post("/import", response_model=DemosPublic, status_code=201)
def import_demos(
    files: list[UploadFile],
    session: SessionDep,
    settings: SettingsDep,
    who: TeacherDep,
    allow_duplicates: bool = False,
) -> DemosPublic:
    """CSV / JSON / NPZ files as written by ``teachbench example-data``; all or nothing. A file whose
    motion is already stored (same arm, rate and samples) is refused with 409 naming the demo,
    unless ``allow_duplicates``."""
    names = [upload.filename or "upload" for upload in files]
    uploads = [(name, read_upload(upload, settings, name)) for name, upload in zip(names, files, strict=True)]
    rows = import_demo_files(session, uploads, who.name, allow_duplicates)
    return DemosPublic(data=[DemoPublic.model_validate(d) for d in rows], count=len(rows))


# On the event loop, not in the thread pool: a page is at most 500 rows of small columns (no
# samples), read in well under a millisecond, while a hop to a worker thread and back costs more.
@router.get("", response_model=DemosPublic)
async def list_demos(
    session: SessionDep,
    arm: Literal["left", "right"] | None = None,
    status: Literal["new", "accepted", "rejected"] | None = None,
    task: str | None = Query(None, max_length=64, description="the demos whose task contains this text, any case"),
    source: DemoSource | None = None,
    tag: str | None = None,
    recorded_by: str | None = Query(None, max_length=64, description="the demos this user recorded or imported"),
    sort: Annotated[str, Query(pattern=SORT_PATTERN, description="a column; prefix - for descending")] = "id",
    offset: int = Query(0, ge=0, le=10**9),
    limit: int = Query(50, ge=1, le=500),
) -> Response:
    values = filter_values(session, arm=arm, status=status, task=task, source=source, tag=tag, recorded_by=recorded_by)
    page = read_rows(session, page_query(tuple(values), sort), values | {"offset": offset, "limit": limit})
    rows = page.mappings().all()  # a mapping's keys read six times faster than a Row's attributes
    if rows:
        count = rows[0]["total"]
    else:  # past the end, or nothing matches: no row carries the total
        everything = narrowed(select(func.count()).select_from(Demo), values)
        count = read_rows(session, everything, values).scalar() if offset else 0
    return json_response({"data": [public_demo(row) for row in rows], "count": count or 0})


@cache
def page_query(filters: tuple[str, ...], sort: str):
    """The statement of a page of the list: the demos the ``filters`` given let through (their
    values bound), in ``sort`` order, from ``offset``, at most ``limit``. Built once for each
    set of filters and order: building it took a fifth of the list's time."""
    column = SORTABLE[sort.removeprefix("-")]
    order = (column.desc() if sort.startswith("-") else column.asc(), Demo.id)
    # The total comes with the page (a window count, taken before the limit): one query, not two.
    # The count and the sort go over the matching demos' ids alone, and only the page's rows are
    # read whole: sorting every match's listed columns took SQLite half as long again.
    page = narrowed(select(Demo.id, func.count().over().label("total")), filters).order_by(*order)
    page = page.offset(bindparam("offset")).limit(bindparam("limit")).subquery("page")
    # Only the listed columns are read: the sample blobs stay in the database.
    columns = [getattr(Demo, name) for name in PUBLIC_FIELDS]
    return select(*columns, page.c.total).join(page, Demo.id == page.c.id).order_by(*order)


RENDER_IN_THREAD_SAMPLES = 20_000  # a demo longer than this is read and encoded in a worker thread


@router.get("/{demo_id}", response_model=DemoDetail)
async def get_demo(
    demo_id: int,
    session: SessionDep,
    max_points: int | None = Query(None, ge=2, le=100_000, description="downsample evenly for plotting"),
    span: Literal["all", "motion"] = Query(
        "all", description="all samples, or the motion a template averages (inside the trim, holds left out)"
    ),
) -> Response:
    """The demo with its samples; its ``ETag`` header names the labels' version, for ``If-Match``.
    A demo of a few minutes is read and rendered on the event loop (less than the hop to a worker
    thread costs); a longer one in a worker thread, since a demo of 900,000 samples would hold the
    loop for seconds."""
    demo = read_demo_row(session, demo_id)  # its columns: the samples are read when rendered
    if demo.sample_count > RENDER_IN_THREAD_SAMPLES:
        return await run_in_threadpool(render_demo, session, demo, max_points, span)
    return render_demo(session, demo, max_points, span)


def render_demo(session: Session, demo: Row, max_points: int | None, span: str) -> Response:
    detail = public_demo(demo._mapping)
    detail["timing"] = (demo.meta or {}).get("timing")
    detail["robot_condition"] = (demo.meta or {}).get("robot_condition")
    samples = read_demo_samples(session, demo.id)
    detail["samples"] = downsampled(samples if span == "all" else motion_samples(demo, samples), max_points)
    return json_response(detail, headers={"ETag": label_etag(demo._mapping)})


@router.get("/{demo_id}/history", response_model=LabelChangesPublic)
def demo_history(
    demo_id: int,
    session: SessionDep,
    offset: int = Query(0, ge=0, le=10**9),
    limit: int = Query(100, ge=1, le=1000),
) -> LabelChangesPublic:
    """Every change of the demo's labels, newest first: who, when, each field before and after."""
    get_or_raise(session, Demo, demo_id)
    query = select(LabelChange).where(LabelChange.demo_id == demo_id)
    count = session.scalar(select(func.count()).select_from(query.subquery())) or 0
    rows = session.scalars(query.order_by(LabelChange.id.desc()).offset(offset).limit(limit)).all()
    return LabelChangesPublic(data=[LabelChangePublic.model_validate(r) for r in rows], count=count)


# On the event loop like the reads: a label edit is a millisecond's work, which in a worker thread
# would wait for the GIL at each SQLite call while the loop serves others.
@router.patch("/{demo_id}", response_model=DemoPublic, responses={412: {"description": "changed since If-Match"}})
async def update_demo(
    demo_id: int,
    body: DemoUpdate,
    session: SessionDep,
    who: TeacherDep,
    if_match: Annotated[str | None, Header(description="the ETag the edit was made on: 412 if it changed")] = None,
) -> Response:
    """Change labels; with ``If-Match``, only if nobody changed them since (412 otherwise). A
    teacher changes the labels (not the status) of the demos they recorded; a reviewer any."""
    changes = body.model_dump(exclude_unset=True, exclude_none=True)  # null means "leave as is"
    await writer_turn(session)
    demo = edit_labels(session, demo_id, changes, if_match, who)
    return json_response(public_demo(demo), headers={"ETag": label_etag(demo)})


@router.delete("/{demo_id}", status_code=204)
def delete_demo(demo_id: int, session: SessionDep, _: AdminDep) -> None:
    delete_demos(session, [demo_id])
