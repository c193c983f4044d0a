"""Segment proposals: the segmenter learns from the demos the user segmented and proposes the
segments of the others; a proposal stays apart from the user's segments until accepted."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.domain.demos import apply_labels
from server.domain.errors import Conflict, NotFound
from server.learning.segmentation import SegmentedDemo, fit_segmenter, held_out_scores
from storage.models import Demo, usable_demos

MAX_PROPOSALS = 2000  # demos proposed for in one request: a few seconds of work
PROPOSER = "segment proposer"  # who a proposal's entry in a demo's history names


def propose(session: Session, demo_ids: list[int] | None) -> dict:
    """Fit on every non-rejected demo with segments; propose for ``demo_ids`` (default: every demo
    without segments, at most MAX_PROPOSALS). Conflict with fewer than two labelled demos."""
    labelled_rows = session.scalars(usable_demos()).all()
    labelled = [SegmentedDemo(d.array, d.rate_hz, d.segments) for d in labelled_rows if d.segments]
    try:
        segmenter = fit_segmenter(labelled)
    except ValueError as error:
        raise Conflict(f"{error}: label the segments of a few demos first") from None
    if demo_ids is None:
        targets = [d for d in session.scalars(select(Demo).order_by(Demo.id)) if not d.segments][:MAX_PROPOSALS]
    else:
        found = {i: session.get(Demo, i) for i in dict.fromkeys(demo_ids)}
        missing = [i for i, d in found.items() if d is None]
        if missing:
            raise NotFound(f"no demo with id {missing[0]}")
        targets = [d for d in found.values() if d is not None]
    # Every proposal is made before the first is written: a write takes the database's write lock
    # (on SQLite, the whole database's) until the commit, and proposing is seconds of work.
    proposals = [segmenter.propose(demo.array, demo.rate_hz) for demo in targets]
    for demo, proposed in zip(targets, proposals, strict=True):
        current = {"proposed_segments": demo.proposed_segments}
        apply_labels(session, demo.id, current, {"proposed_segments": proposed}, PROPOSER)
    session.commit()
    return {
        "trained_on": len(labelled),
        "order": segmenter.order,
        "proposed": len(targets),
        "held_out": held_out_scores(labelled),
    }
