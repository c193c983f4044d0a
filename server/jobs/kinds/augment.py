"""Augment: the transform model's training set per arm, written as ``{arm}.npz`` datasets."""

from __future__ import annotations

import io
from typing import ClassVar

import numpy as np
from pydantic import Field
from sqlalchemy.orm import Session

from server.core.files import atomic_write
from server.jobs.data import JobProgress, Workspace, arms_of
from server.jobs.kind import JobKind, register
from server.jobs.params import Arm, InputMode, JobParams, Seed, Template
from server.jobs.snapshot import DataSnapshot
from server.learning.dataset import ArmData, training_set
from server.learning.specs import THESIS_ROWS_PER_ARM
from server.learning.template import average_template
from storage.models import Dataset

ROWS_PER_S = 500_000  # rough: trajectory sets built per second on the bench's 2-core machine


class AugmentParams(JobParams):
    """The transform model's training set: random starts × every (J_T, observation)."""

    title: ClassVar[str] = "Augment"
    arm: Arm = Field("both", description="left, right or both.")
    rows: int = Field(THESIS_ROWS_PER_ARM, ge=100, le=2_000_000, description="Trajectory sets per arm.")
    template: Template = Field("mean", description="Template: mean (resample + average) or dtw (align first).")
    input_mode: InputMode = Field("pixel", description="Observation inputs: pixel (Cx, Cy, Hp, Hy) or bench (x, y).")
    seed: Seed = 0


def augmented_npz(data: ArmData, params: AugmentParams) -> tuple[int, bytes]:
    """One arm's augmented training set as an augment job and ``teachbench augment`` write it: the
    number of rows and an ``.npz`` of inputs ``(N,F)``, trajectories ``(N,T,5)``, target_index
    ``(N,)`` and the template ``(T,5)``."""
    template = average_template(data.demos, data.rates_hz, method=params.template)  # type: ignore[arg-type]
    rows = training_set(
        data,
        template.mean,
        params.input_mode,  # type: ignore[arg-type]  # one of INPUT_MODES: the field checks it
        "augmented",
        np.array([], int),
        -(-params.rows // len(data.observations)),
        np.random.default_rng(params.seed),
    )
    buffer = io.BytesIO()
    np.savez(
        buffer,
        inputs=rows.inputs,
        trajectories=rows.trajectories,
        target_index=rows.target_index,
        template=template.mean,
    )
    return len(rows.inputs), buffer.getvalue()


def run_augment(
    session: Session, work: Workspace, params: AugmentParams, progress: JobProgress, data: DataSnapshot
) -> dict:
    made = []
    arms = arms_of(params)
    for i, arm in enumerate(arms):
        rows, contents = augmented_npz(data.arm_data(arm), params)
        relative = f"{work.relative}/{arm}.npz"
        sha = atomic_write(work.path / f"{arm}.npz", contents)  # an artefact once published
        made.append(Dataset(arm=arm, params=params.model_dump(), rows=rows, artifact=relative, sha256=sha))
        progress((i + 1) / len(arms), f"{arm}: {rows:,} trajectory sets", None)
    session.add_all(made)
    session.flush()
    return {"dataset_ids": [d.id for d in made]}


def estimate(params: AugmentParams) -> dict[str, float]:
    return {"augmentation": len(arms_of(params)) * params.rows / ROWS_PER_S}


KIND = register(JobKind("augment", AugmentParams, run_augment, estimate, position=2))
