"""Templates: chosen demos of one arm, trimmed, resampled and averaged (optionally DTW-aligned)."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException

from server.api.deps import ERRORS, ReviewerDep, SessionDep, SessionRoute
from server.api.schemas import TemplateCreate, TemplatePublic
from server.domain.errors import get_or_raise
from server.learning.template import average_template
from storage.models import Demo, Template

router = APIRouter(prefix="/api/templates", tags=["templates"], responses=ERRORS, route_class=SessionRoute)


def template_public(t: Template) -> TemplatePublic:
    return TemplatePublic(
        id=t.id,
        arm=t.arm,
        method=t.method,
        steps=t.steps,
        demo_ids=t.demo_ids,
        duration_s=t.duration_s,
        samples=t.array.tolist(),
        spread=t.spread,
    )


@router.post("", response_model=TemplatePublic, status_code=201)
def create_template(body: TemplateCreate, session: SessionDep, _: ReviewerDep) -> TemplatePublic:
    demos = [get_or_raise(session, Demo, i) for i in body.demo_ids]
    arms = {d.arm for d in demos}
    if len(arms) > 1:
        raise HTTPException(422, "demo_ids: a template's demos must all be of one arm")
    built = average_template([d.used for d in demos], [d.rate_hz for d in demos], method=body.method)
    template = Template(
        arm=arms.pop(),
        method=body.method,
        steps=len(built.mean),
        demo_ids=body.demo_ids,
        spread=built.spread.tolist(),
        duration_s=built.duration_s,
    )
    template.array = built.mean
    session.add(template)
    session.commit()
    return template_public(template)


@router.get("", response_model=list[TemplatePublic])
def list_templates(session: SessionDep) -> list[TemplatePublic]:
    return [template_public(t) for t in session.query(Template).order_by(Template.id)]


@router.get("/{template_id}", response_model=TemplatePublic)
def get_template(template_id: int, session: SessionDep) -> TemplatePublic:
    return template_public(get_or_raise(session, Template, template_id))
