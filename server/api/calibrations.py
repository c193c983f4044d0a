"""Calibrations: how this robot differs from its URDF, fitted from the taught targets by a
``calibrate`` job. Versioned by id; training plans with the newest unless told to use the URDF."""

from __future__ import annotations

from fastapi import APIRouter, Query
from sqlalchemy import func, select

from server.api.deps import ERRORS, SessionDep, SessionRoute
from server.api.schemas import CalibrationPublic, CalibrationsPublic
from server.domain.errors import get_or_raise
from storage.models import Calibration

router = APIRouter(prefix="/api/calibrations", tags=["calibrations"], responses=ERRORS, route_class=SessionRoute)


def _newest_id(session: SessionDep) -> int | None:
    return session.scalar(select(func.max(Calibration.id)))


def calibration_public(row: Calibration, newest: int | None) -> CalibrationPublic:
    return CalibrationPublic(
        id=row.id,
        created_at=row.created_at,
        created_by=row.created_by,
        job_id=row.job_id,
        target_ids=row.target_ids,
        deviations=row.deviations,
        summary=row.summary,
        in_use=row.id == newest,
    )


@router.get("", response_model=CalibrationsPublic)
def list_calibrations(
    session: SessionDep,
    limit: int = Query(20, ge=1, le=500),
    offset: int = Query(0, ge=0, lt=2**63),
) -> CalibrationsPublic:
    """Newest first."""
    rows = session.scalars(select(Calibration).order_by(Calibration.id.desc()).offset(offset).limit(limit))
    newest = _newest_id(session)
    count = session.scalar(select(func.count(Calibration.id))) or 0
    return CalibrationsPublic(data=[calibration_public(r, newest) for r in rows], count=count)


@router.get("/{calibration_id}", response_model=CalibrationPublic)
def get_calibration(calibration_id: int, session: SessionDep) -> CalibrationPublic:
    return calibration_public(get_or_raise(session, Calibration, calibration_id), _newest_id(session))
