"""Demos out as files of the field's formats: one zip per request."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from server.api.deps import ERRORS, ArtifactsDep, SessionDep, SessionRoute, ViewerDep
from server.api.schemas import ExportCreate
from server.domain.demos import export_demos
from server.domain.snapshots import export_snapshot
from server.exchange.files import EXPORT_FORMATS

MEDIA_TYPES = {"zip": "application/zip", "hdf5": "application/x-hdf5", "mcap": "application/octet-stream"}

router = APIRouter(prefix="/api/exports", tags=["exports"], responses=ERRORS, route_class=SessionRoute)


@router.post("", response_class=Response, responses={200: {"content": {t: {} for t in MEDIA_TYPES.values()}}})
def create_export(body: ExportCreate, session: SessionDep, artifacts: ArtifactsDep, _: ViewerDep) -> Response:
    """The chosen demos (``ids``, or every demo matching ``arm``/``status``/``task``/``source``/``tag``) as one file: a
    zipped LeRobot v3.0 dataset (one arm, one rate; our labels in ``meta/teachbench.json``), a
    robomimic HDF5 file (one arm), an MCAP log (``/joint_states``, the targets and camera sightings),
    or a zip of one teachbench CSV/JSON/NPZ file per demo. Trimmed demos go out as their span.
    With ``snapshot``: that snapshot's demos (of ``arm``, with ``status``) as they were then."""
    if body.snapshot is not None:
        data = export_snapshot(session, body.format, body.snapshot, artifacts, body.arm, body.status)
    else:
        filters = body.model_dump(exclude={"format", "ids", "snapshot"})
        data = export_demos(session, body.format, body.ids, artifacts, **filters)
    suffix = EXPORT_FORMATS[body.format].suffix
    name = f"teachbench-{body.format}.{suffix}"
    return Response(
        data, media_type=MEDIA_TYPES[suffix], headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )
