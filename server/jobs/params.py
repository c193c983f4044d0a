"""What the job kinds' params models are made of: the strict base model, the parameter types they
share, the training settings with their presets, and refusals in a user's words.

Each kind's own model lives in its module (``server/jobs/kinds/``). The API validates a job's
params with it, ``GET /api/jobs/kinds`` describes it (the web UI's forms are built from that), and
the CLI's options are generated from it: one definition of every parameter, its default, its range
and its help text, so the same options give the same model wherever a job is started.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Annotated, Any, ClassVar

from pydantic import BaseModel, ConfigDict, Field, GetCoreSchemaHandler, ValidationError, model_validator
from pydantic_core import core_schema

from server.learning.dataset import INPUT_MODES, TRAINING_SOURCES
from server.learning.methods import METHODS
from server.learning.specs import THESIS_ROWS_PER_ARM, GeneratorJob
from server.learning.template import TEMPLATE_METHODS
from server.learning.training import DEFAULT_TRAINING, DEVICES, TrainConfig
from server.robot.kinematics import ARMS

MAX_MODEL_IDS = 100


class InvalidParams(ValueError):
    """A job's params that its kind does not take (422); the message names every bad one,
    ``"params.NAME: problem"``, ``"; "``-separated."""

    code = "invalid_params"


@dataclass(frozen=True)
class OneOf:
    """A string parameter that takes one of ``allowed`` (a registry's names, read when the module
    loads, so a method added to the registry is a choice everywhere)."""

    allowed: tuple[str, ...]

    def __get_pydantic_core_schema__(self, source: Any, handler: GetCoreSchemaHandler) -> core_schema.CoreSchema:
        return core_schema.literal_schema(list(self.allowed))


Arm = Annotated[str, OneOf(("both", *ARMS))]
InputMode = Annotated[str, OneOf(INPUT_MODES)]
Template = Annotated[str, OneOf(TEMPLATE_METHODS)]
Source = Annotated[str, OneOf(TRAINING_SOURCES)]
Method = Annotated[str, OneOf(tuple(METHODS))]
Seed = Annotated[int, Field(ge=0, le=2**32 - 1, description="Random seed (splits, starts, initial weights).")]
# Closed-loop trials off the grid besides every grid placement, for each configuration or curve point.
LoopOrNone = Annotated[
    int,
    Field(ge=-1, le=1_000, description="Closed-loop trials off the grid, besides every grid placement (-1: no loop)."),
]
OffGrid = Annotated[
    int, Field(ge=0, le=1_000, description="Closed-loop trials off the grid (every grid placement runs once).")
]

# What a job does unless its params say otherwise: the preset's values over the kind's defaults.
# ``teachbench`` generalises over the bench (bench-point inputs, grasps synthesised on a 1 cm grid
# between the taught ones, the final posture refined onto the seen mark) with a fixed epoch budget,
# so the same seed gives the same model on a busy or an idle machine; ``thesis`` is Gao's method as
# published (pixel inputs, the thesis-size augmented set, nothing synthesised or refined).
PRESETS: dict[str, dict[str, Any]] = {
    "teachbench": {"input_mode": "bench", "rows": 30_000, "synthesise": 10.0, "refine": True, "local_templates": True},
    "thesis": {
        "input_mode": "pixel",
        "rows": THESIS_ROWS_PER_ARM,
        "synthesise": 0.0,
        "refine": False,
        "local_templates": False,
    },
}
DEFAULT = PRESETS["teachbench"]
ROBOT_MODELS = ("calibrated", "urdf")


def _settings_help(settings: type) -> str:
    """A method's settings and their defaults, for the help text."""
    return ", ".join(f"{f.name} {f.default}" for f in fields(settings))


class JobParams(BaseModel):
    """Strict: a number is a JSON number (a whole one where the parameter counts), a switch true
    or false, nothing unknown."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)
    title: ClassVar[str]

    snapshot: int = Field(
        0,
        ge=0,
        le=2**31 - 1,
        description="Learn from this dataset snapshot (a model's data, exactly as it was) instead of the data now (0).",
    )

    @model_validator(mode="before")
    @classmethod
    def _whole_floats_count(cls, values: Any) -> Any:
        """``3.0`` for a count is 3 (JSON writers differ on whether a whole number has a point)."""
        if not isinstance(values, dict):
            return values
        counts = {name for name, field in cls.model_fields.items() if field.annotation is int}
        return {k: int(v) if k in counts and isinstance(v, float) and v.is_integer() else v for k, v in values.items()}


class TrainingParams(JobParams):
    """What every kind that trains generators shares: the preset and the data and optimiser settings."""

    preset: Annotated[str, OneOf(tuple(PRESETS))] = Field(
        "teachbench",
        description="The values the job starts from: teachbench (bench inputs, grasps synthesised every "
        f"{DEFAULT['synthesise']:g} mm, refined final posture, {DEFAULT['rows']:,} rows, "
        f"{DEFAULT_TRAINING.max_epochs} epochs) or thesis (Gao's method as published).",
    )
    input_mode: InputMode = Field(
        DEFAULT["input_mode"], description="Observation inputs: pixel (Cx, Cy, Hp, Hy) or bench (x, y)."
    )
    rows: int = Field(DEFAULT["rows"], ge=100, le=2_000_000, description="Augmented trajectory sets per arm.")
    synthesise: float = Field(
        DEFAULT["synthesise"],
        ge=0.0,
        le=100.0,
        description="Spacing (mm) of grasps synthesised between the taught ones, 0: none.",
    )
    refine: bool = Field(DEFAULT["refine"], description="Refine the final posture onto the seen mark.")
    local_templates: bool = Field(
        DEFAULT["local_templates"], description="Shape each grasp's trajectories by its own demos."
    )
    template: Template = Field("mean", description="Template: mean or dtw.")
    robot_model: Annotated[str, OneOf(ROBOT_MODELS)] = Field(
        "calibrated",
        description="The robot the planner side (grasp synthesis, refinement, bench inputs) assumes: calibrated "
        "(the newest calibration; the URDF while there is none) or urdf.",
    )
    epochs: int = Field(
        DEFAULT_TRAINING.max_epochs, ge=1, le=10_000, description="Most epochs (early stopping may end sooner)."
    )
    batch_size: int = Field(DEFAULT_TRAINING.batch_size, ge=1, le=65_536, description="Mini-batch size.")
    learning_rate: float = Field(DEFAULT_TRAINING.learning_rate, ge=1e-7, le=1.0, description="Adam's learning rate.")
    patience: int = Field(
        DEFAULT_TRAINING.patience, ge=1, le=10_000, description="Epochs without validation improvement before stopping."
    )
    max_minutes: float = Field(
        DEFAULT_TRAINING.max_seconds / 60,
        ge=0.05,
        le=24 * 60,
        description="A safety net: stop after this long, keeping the best epoch.",
    )
    threads: int = Field(
        DEFAULT_TRAINING.threads,
        ge=1,
        le=256,
        description="CPU threads a training uses (a study's and a curve's configurations always train on one, so "
        "their scores do not depend on where they run).",
    )
    method_settings: dict[str, dict[str, Any]] = Field(
        default_factory=dict,
        description='Per method, its own settings over its defaults, e.g. {"act": {"width": 128, "heads": 8}}: '
        + "; ".join(f"{name}: {_settings_help(method.settings)}" for name, method in METHODS.items() if method.settings)
        + ".",
    )
    device: Annotated[str, OneOf(DEVICES)] = Field(
        DEFAULT_TRAINING.device,
        description="Where networks train: auto (the worker's CUDA GPU when it has one, else the CPU), cpu or cuda.",
    )
    seed: Seed = 0

    @model_validator(mode="after")
    def _known_method_settings(self) -> TrainingParams:
        for name, values in self.method_settings.items():
            settings = METHODS[name].settings if name in METHODS else None
            if settings is None:
                having = ", ".join(n for n, m in METHODS.items() if m.settings)
                raise ValueError(
                    f"method_settings: {name!r:.100} has no settings a job may change (those that do: {having})"
                )
            try:
                settings(**values)
            except ValidationError as error:
                problems = "; ".join(
                    ": ".join(filter(None, (".".join(map(str, e["loc"])), e["msg"].removeprefix("Value error, "))))
                    for e in error.errors()
                )
                raise ValueError(f"method_settings: {name}: {problems}") from None
        return self

    def training_settings(self, model: str, fold: int = 0, seed: int | None = None) -> tuple[GeneratorJob, TrainConfig]:
        """One generator's training settings (the learning library's job and optimiser settings):
        the one function a train job, a pipeline, a study configuration and the CLI all train
        through, so equal params give the same model."""
        seed = self.seed if seed is None else seed
        job = GeneratorJob(
            model,
            getattr(self, "source", "augmented"),
            self.input_mode,  # type: ignore[arg-type]  # one of INPUT_MODES: the field checks it
            self.template,  # type: ignore[arg-type]
            self.rows,
            fold=fold,
            seed=seed,
            synthesise_mm=self.synthesise,
            refine=self.refine,
            local_templates=self.local_templates,
            settings=dict(self.method_settings.get(model, {})),
        )
        config = TrainConfig(
            self.learning_rate,
            self.batch_size,
            self.epochs,
            self.patience,
            max_seconds=60 * self.max_minutes,
            seed=seed,
            threads=self.threads,
            device=self.device,
        )
        return job, config

    @model_validator(mode="before")
    @classmethod
    def _preset_under_given(cls, values: Any) -> Any:
        """The named preset's values fill in what the params leave out (an unknown preset is left
        for the field's own check to name)."""
        if isinstance(values, dict):
            preset = values.get("preset", "teachbench")
            if isinstance(preset, str) and preset in PRESETS:
                return {**PRESETS[preset], **values}
        return values


def problem(kind: str, model: type[JobParams], error: Any) -> str:
    """One validation error as ``params.NAME: problem`` in a user's words."""
    names = [part for part in error["loc"] if isinstance(part, str)]
    name = names[0] if names else error["msg"].split(":")[0].removeprefix("Value error, ")
    item = "".join(f"[{part}]" for part in error["loc"] if isinstance(part, int))
    value = error.get("input")
    field = model.model_fields.get(name)
    if error["type"] == "extra_forbidden":
        return f"params.{name}: unknown for a {kind} job (known: {sorted(model.model_fields)})"
    if error["type"] == "literal_error":
        return f"params.{name}{item}: {value!r:.100} is not one of {error['ctx']['expected']}"
    if field is not None and field.annotation is bool:
        return f"params.{name}: must be true or false"
    if field is not None and field.annotation in (int, float):
        low, high = _bounds(field)
        whole = field.annotation is int and isinstance(value, float) and low <= value <= high
        if whole and value != int(value):
            return f"params.{name}: must be a whole number, got {value!r}"
        return f"params.{name}: must be a number in {low:g}..{high:g}, got {value!r:.100}"
    return f"params.{name}{item}: {error['msg'].removeprefix('Value error, ').removeprefix(f'{name}: ')}"


def _bounds(field: Any) -> tuple[float, float]:
    low, high = float("-inf"), float("inf")
    for rule in field.metadata:
        low = getattr(rule, "ge", low)
        high = getattr(rule, "le", high)
    return low, high
