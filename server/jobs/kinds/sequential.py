"""Sequential A/B: two sets of models on the same closed-loop trials, in batches, until an exact
McNemar test separates them or the trial budget is spent (``server.evaluation.sequential``: each
look tests at α / looks, Bonferroni over the planned looks). Started from the Models page's Compare."""

from __future__ import annotations

import json
from typing import ClassVar

from pydantic import Field, model_validator
from sqlalchemy.orm import Session

from server.core.files import atomic_write
from server.evaluation.sequential import SequentialPlan, compare_until_separated
from server.jobs.data import TRIAL_S, JobProgress, Workspace, simulated_truth
from server.jobs.kind import JobKind, register
from server.jobs.kinds.evaluate import ModelId
from server.jobs.params import JobParams, Seed
from server.jobs.snapshot import DataSnapshot
from server.learning.pipeline import policy_from_meta
from server.learning.policy import ArmPolicy
from server.robot.camera import CameraModel
from server.serving import generator_of, serving_selector
from storage.artifacts import ArtifactStore
from storage.models import Model

MAX_SIDE = 2  # a side is a generator per arm at most


class SequentialParams(JobParams):
    """Closed-loop trials of two sides (a generator per arm each) until the data separate them."""

    title: ClassVar[str] = "Sequential A/B: closed-loop trials until two sets of models are separated"
    first: list[ModelId] = Field(min_length=1, max_length=MAX_SIDE, description="Generator models, one per arm.")
    second: list[ModelId] = Field(min_length=1, max_length=MAX_SIDE, description="The models to compare with.")
    batch: int = Field(12, ge=1, le=1_000, description="Trials between looks at the data.")
    budget: int = Field(120, ge=1, le=10_000, description="Trials at most.")
    seed: Seed = 0

    @model_validator(mode="after")
    def _budget_holds_a_batch(self) -> SequentialParams:
        if self.budget < self.batch:
            raise ValueError(f"budget: at least one batch ({self.batch} trials)")
        return self


def side_policies(session: Session, artifacts: ArtifactStore, ids: list[int], key: str) -> dict[str, ArmPolicy]:
    """Per arm, how each of the side's generator models acts (ValueError naming the bad id)."""
    policies: dict[str, ArmPolicy] = {}
    for model_id in ids:
        model = session.get(Model, model_id)
        if model is None or model.arm is None:
            raise ValueError(f"params.{key}: model {model_id} is {'unknown' if model is None else 'a hand selector'}")
        if model.arm in policies:
            raise ValueError(f"params.{key}: two {model.arm}-arm models; a side has one generator per arm")
        policies[model.arm] = policy_from_meta(*generator_of(model, artifacts))
    return policies


def run_sequential(
    session: Session, work: Workspace, params: SequentialParams, progress: JobProgress, data: DataSnapshot
) -> dict:
    """Plays the served and the given models in the simulation: its trials learn nothing from
    ``data`` (kept on the job all the same, as every job's is)."""
    first = side_policies(session, work.artifacts, params.first, "first")
    second = side_policies(session, work.artifacts, params.second, "second")
    if not set(first) & set(second):
        raise ValueError("params.second: no arm in common with params.first")
    selector, served = serving_selector(session, work.artifacts)
    plan = SequentialPlan(params.batch, params.budget)

    def on_look(look: dict) -> None:
        progress.check()
        progress(
            look["trials"] / plan.budget,
            f"{look['trials']} trials: first {look['first_successes']}, second {look['second_successes']} "
            f"(only one: {look['only_first']} / {look['only_second']}), p = {look['p']:.4f} "
            f"(separated at ≤ {plan.alpha_per_look:.4f})",
            None,
        )

    progress(0.0, f"hand selector: model {served.id}; up to {plan.budget} trials, a look every {plan.batch}", None)
    result = compare_until_separated(
        selector, first, second, CameraModel(), plan, params.seed, simulated_truth(), on_look
    )
    result = {**result, "selector_id": served.id, "first_ids": params.first, "second_ids": params.second}
    atomic_write(work.path / "results.json", json.dumps(result, indent=1).encode())
    return {**result, "report": work.relative}


def estimate(params: SequentialParams) -> dict[str, float]:
    return {"closed-loop trials, at most": 2 * params.budget * TRIAL_S}


KIND = register(JobKind("sequential", SequentialParams, run_sequential, estimate, form="models", position=7))
