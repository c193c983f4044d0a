"""A generator's entry in its evaluation report, its bench map and its "teach here next"
suggestions (the map is measured when the model is evaluated; suggesting reads it, and keeps away
from every grasp taught now, held out of the model's training or taught since)."""

from __future__ import annotations

import json
from pathlib import Path

from sqlalchemy.orm import Session

from server.domain.errors import Conflict
from server.evaluation.coverage import BenchMap, teach_next
from server.jobs.snapshot import learned_from
from server.learning.dataset import target_marks
from server.robot.kinematics import Arm
from server.serving import serving_row
from storage.artifacts import ArtifactStore
from storage.models import Model


def report_entry(artifacts: ArtifactStore, model: Model) -> dict | None:
    """This generator's entry in its evaluation report (held-out errors, bench, robustness…), or
    None when it has not been evaluated."""
    report_file = artifacts.path(model.report) / "report.json" if model.report and model.arm else None
    if report_file is None or not report_file.exists():
        return None
    entries = json.loads(report_file.read_text())["models"]
    # Named by the artefact's path; reports written before that named the file's stem.
    return next((e for e in entries if e["name"] in (model.artifact, Path(model.artifact).stem)), None)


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


def suggest_for_model(session: Session, artifacts: ArtifactStore, model: Model, count: int) -> dict:
    """Where the model's map is worst, away from every grasp the arm has now: those it was
    trained on, those held out of its training (their demos exist) and those taught since.
    ``data``: the suggestions; ``trained_on_grasps`` of ``taught_grasps``: how many it learnt from."""
    bench_map = bench_map_of(artifacts, model)
    # Where the mark of each of the arm's targets is, as the bench map places the ones it trained on.
    taught = target_marks(learned_from(session, model).arm_data(model.arm))[:, :2]  # type: ignore[arg-type]
    return {
        "data": teach_next(bench_map, count, avoid_xy=taught),
        "trained_on_grasps": len(bench_map.taught_xy),
        "taught_grasps": len(taught),
    }


def suggest_for_arm(session: Session, artifacts: ArtifactStore, arm: Arm, count: int) -> tuple[Model, dict]:
    """Suggestions from the generator predict serves for the arm; NoModel before training."""
    model = serving_row(session, arm)
    return model, suggest_for_model(session, artifacts, model, count)
