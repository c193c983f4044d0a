"""What a generator is trained with (``GeneratorJob``) and what its checkpoint says about it
(``GeneratorMeta``): plain settings and records, apart from the code that trains and evaluates."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel, ConfigDict

from server.learning.dataset import InputMode, TrainingSource
from server.learning.template import TemplateMethod
from server.learning.training import EpochReport, TrainConfig

THESIS_ROWS_PER_ARM = 150_528  # the thesis's augmented set: 49 observations × 3,072 starts


@dataclass(frozen=True)
class GeneratorJob:
    """What to train for one arm; the defaults are the thesis's."""

    kind: str = "gru"  # a method in server.learning.methods.METHODS
    source: TrainingSource = "augmented"
    input_mode: InputMode = "pixel"
    template_method: TemplateMethod = "mean"
    rows: int = THESIS_ROWS_PER_ARM  # augmented rows to build (rounded up to whole observations)
    test_fraction: float = 0.1
    fold: int = 0  # which of the rotating held-out target folds to hold out
    seed: int = 0
    synthesise_mm: float = 0.0  # grid spacing of grasps synthesised between the taught (0: the thesis's data only)
    refine: bool = False  # pull the final posture onto the seen mark (not in the thesis)
    local_templates: bool = False  # each grasp's trajectories shaped by its own demos (thesis: one template)
    settings: dict[str, Any] = field(default_factory=dict)  # the method's own settings (Method.settings)


class TemplateMeta(BaseModel):
    """The template a generator was trained with: ``mean`` and ``spread`` ``(T,5)``."""

    mean: list[list[float]]
    spread: list[list[float]]
    demo_count: int
    duration_s: float
    method: str


class GeneratorMeta(BaseModel):
    """What a generator checkpoint says about its model besides the weights: enough to rebuild how
    it acts (arm, inputs, template, grasp offset) and how it was made (job, optimiser, held-out
    targets, history)."""

    model_config = ConfigDict(frozen=True)
    arm: str
    job: GeneratorJob
    method: dict[str, Any] = {}  # absent from the oldest checkpoints
    train: TrainConfig
    inputs: list[str]
    template: TemplateMeta
    held_out: list[int]
    held_out_joints: list[list[float]]  # (H,5) J_T of the held-out targets, to find them in a data set
    # (3,) median mark → taught grasp point over the training targets (None in checkpoints older
    # than refinement, which cannot refine)
    grasp_offset: list[float] | None = None
    synthesised_targets: int = 0
    # The planner's model of the robot it was trained with ({parameter: deviation}, RobotModel;
    # empty: the URDF) and the calibration that gave it.
    robot: dict[str, float] = {}
    calibration_id: int | None = None
    # Where the training grasps were taught (K,2) and the refined posture's corrections there (K,5):
    # refinement keeps the taught J_T (server.learning.refine); empty: nothing kept.
    taught_marks: list[list[float]] = []
    taught_corrections: list[list[float]] = []
    training_rows: int
    history: list[EpochReport]
