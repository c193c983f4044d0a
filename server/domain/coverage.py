"""A generator's entry in its evaluation report, its bench map and its "teach here next"
suggestions (the map is measured when the model is evaluated; suggesting reads it)."""

from __future__ import annotations

import json

from sqlalchemy.orm import Session

from server.domain.errors import Conflict
from server.learning.coverage import BenchMap, teach_next
from server.robot.kinematics import Arm
from server.trained import serving_row
from storage.artifacts import ArtifactStore
from storage.models import Model


def report_entry(artifacts: ArtifactStore, model: Model) -> dict | None:
    """This generator's entry in its evaluation report (held-out errors, bench, robustness…), or
    None when it has not been evaluated."""
    report_file = artifacts.path(model.report) / "report.json" if model.report and model.arm else None
    if report_file is None or not report_file.exists():
        return None
    entries = json.loads(report_file.read_text())["models"]
    return next((e for e in entries if model.artifact.endswith(e["name"] + ".pt")), None)


def bench_map_of(artifacts: ArtifactStore, model: Model) -> BenchMap:
    """The map in ``model``'s evaluation report; Conflict when it has none (not evaluated yet, or
    not a generator)."""
    if model.arm is None:
        raise Conflict(f"model {model.id} is a hand selector: bench maps belong to generators")
    entry = report_entry(artifacts, model)
    if entry is None:
        raise Conflict(f"model {model.id} has no evaluation report yet: run an evaluate job on it")
    if not entry.get("bench_map"):
        raise Conflict(f"model {model.id}'s report has no bench map: evaluate it again")
    return BenchMap.from_dict(entry["bench_map"])


def suggest_for_model(artifacts: ArtifactStore, model: Model, count: int) -> list[dict]:
    return teach_next(bench_map_of(artifacts, model), count)


def suggest_for_arm(session: Session, artifacts: ArtifactStore, arm: Arm, count: int) -> tuple[Model, list[dict]]:
    """Suggestions from the generator predict serves for the arm; NoModel before training."""
    model = serving_row(session, arm)
    return model, suggest_for_model(artifacts, model, count)
