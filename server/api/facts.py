"""What the server knows that a client would otherwise copy: the robot's arms and joints, the
label and job statuses, the export formats and the report's figures. The web UI reads these once
and builds its tables, plots, filters and menus from them."""

from __future__ import annotations

from fastapi import APIRouter

from server.api.deps import SessionRoute
from server.api.schemas import ExportFormatPublic, FactsPublic, FigurePublic
from server.core.records import SOURCES, STATUSES
from server.evaluation.report import FIGURES
from server.exchange.files import EXPORT_FORMATS, IMPORT_SUFFIXES
from server.jobs.runner import ACTIVE, JOB_STATUSES
from server.robot.kinematics import ARM_JOINTS, ARMS, arm_joint_names

router = APIRouter(prefix="/api/facts", tags=["facts"], route_class=SessionRoute)


@router.get("", response_model=FactsPublic)
def facts() -> FactsPublic:
    return FactsPublic(
        arms=list(ARMS),
        arm_joints=list(ARM_JOINTS),
        joint_names={arm: arm_joint_names(arm) for arm in ARMS},
        demo_statuses=list(STATUSES),
        demo_sources=list(SOURCES),
        job_statuses=list(JOB_STATUSES),
        active_job_statuses=list(ACTIVE),
        export_formats=[ExportFormatPublic(name=k, label=f.label, suffix=f.suffix) for k, f in EXPORT_FORMATS.items()],
        import_suffixes=list(IMPORT_SUFFIXES),
        figures=[FigurePublic(name=name, title=title) for name, (title, _) in FIGURES.items()],
    )
