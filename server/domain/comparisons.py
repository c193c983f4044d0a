"""Evaluated generators of one arm side by side, with what separates them: each one's errors
between the taught placements (median and bootstrap interval) and closed-loop rates (Wilson
intervals) from its evaluation report, pairwise tests Holm-adjusted, and significance groups."""

from __future__ import annotations

import numpy as np
from sqlalchemy.orm import Session

from server.domain.coverage import report_entry
from server.domain.errors import Conflict, Invalid, get_or_raise
from server.domain.snapshots import same_data
from server.evaluation.statistics import (
    compare_independent_errors,
    compare_independent_rates,
    compare_paired_errors,
    median_interval,
    rate_of,
    significance_groups,
)
from storage.artifacts import ArtifactStore
from storage.models import Model


def compare_models(session: Session, artifacts: ArtifactStore, ids: list[int]) -> dict:
    """``ids``: two or more evaluated generators of one arm. Errors are paired (Wilcoxon) when their
    reports measured the same placements (one evaluate job, one seed), else compared as independent
    samples (Mann–Whitney); closed-loop rates by Fisher's exact test on their counts."""
    if len(set(ids)) < 2:
        raise Invalid("compare two or more different models")
    models = [get_or_raise(session, Model, i) for i in dict.fromkeys(ids)]
    if any(m.arm is None for m in models):
        raise Invalid("hand selectors have no bench errors: compare generators")
    if len({m.arm for m in models}) > 1:
        raise Invalid("compare models of one arm at a time: a left-arm and a right-arm error measure different grasps")
    entries = {}
    for m in models:
        entry = report_entry(artifacts, m)
        if entry is None or "between" not in entry.get("bench", {}):
            raise Conflict(f"model {m.id} has no evaluation report yet: run an evaluate job on it")
        entries[str(m.id)] = entry
    errors = {name: np.asarray(e["bench"]["between"]["mm"], float) for name, e in entries.items()}
    placements = {
        name: np.round(np.asarray(e["bench"]["between"]["xy"], float), 6).tobytes() for name, e in entries.items()
    }
    paired = len(set(placements.values())) == 1
    error_pairs = compare_paired_errors(errors) if paired else compare_independent_errors(errors)
    by_error = sorted(errors, key=lambda name: float(np.median(errors[name])))
    out: dict = {
        "arm": models[0].arm,
        "data": same_data(session, models),
        "models": [],
        "between_mm": {
            "test": "Wilcoxon signed-rank on the same placements"
            if paired
            else "Mann–Whitney U (different placements)",
            "paired": paired,
            "pairs": [c.as_dict() for c in error_pairs],
            "groups": significance_groups(by_error, error_pairs),
        },
    }
    counts: dict[str, tuple[int, int]] = {}
    for m in models:
        name = str(m.id)
        row: dict = {"id": m.id, "kind": m.kind, "between_mm": median_interval(errors[name]).as_dict()}
        rates = m.metrics.get("closed_loop")
        if rates:
            parts = {where: rates[where][m.arm] for where in ("on_grid", "off_grid")}
            row["closed_loop"] = {where: rate_of(r["successes"], r["trials"]).as_dict() for where, r in parts.items()}
            counts[name] = (sum(r["successes"] for r in parts.values()), sum(r["trials"] for r in parts.values()))
        out["models"].append(row)
    if len(counts) == len(models):
        loop_pairs = compare_independent_rates(counts)
        by_rate = sorted(counts, key=lambda name: -counts[name][0] / max(counts[name][1], 1))
        out["closed_loop"] = {
            "test": "Fisher's exact test on each model's successes and trials",
            "pairs": [c.as_dict() for c in loop_pairs],
            "groups": significance_groups(by_rate, loop_pairs),
        }
    return out
