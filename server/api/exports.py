"""Demos out as files of the field's formats: one zip per request."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import Response

from server.api.deps import ERRORS, SessionDep
from server.api.schemas import ExportCreate
from server.domain.demos import export_demos

router = APIRouter(prefix="/api/exports", tags=["exports"], responses=ERRORS)


@router.post("", response_class=Response, responses={200: {"content": {"application/zip": {}}}})
def create_export(body: ExportCreate, session: SessionDep) -> Response:
    """The chosen demos (``ids``, or every demo matching ``arm``/``status``/``tag``) as a zip: a
    LeRobot v3.0 dataset (one arm, one rate; our labels in ``meta/teachbench.json``) or one
    teachbench CSV/JSON file per demo. Trimmed demos go out as their span."""
    data = export_demos(session, body.format, body.ids, arm=body.arm, status=body.status, tag=body.tag)
    name = f"teachbench-{body.format}.zip"
    return Response(
        data, media_type="application/zip", headers={"Content-Disposition": f'attachment; filename="{name}"'}
    )
