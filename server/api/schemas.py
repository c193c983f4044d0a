"""Request and response bodies per resource (apart from the ORM tables in ``storage.models``)."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, AliasChoices, BaseModel, ConfigDict, Field, field_validator

from server.core.records import (
    MAX_DEMO_SECONDS,
    MAX_NOTES_CHARS,
    MAX_RATE_HZ,
    MAX_SEGMENTS,
    MAX_TAG_CHARS,
    MAX_TAGS,
    MAX_TASK_CHARS,
    MIN_RATE_HZ,
    SOURCES,
)
from server.jobs.kinds import KINDS
from server.jobs.params import OneOf
from storage.models import MAX_ID

ArmName = Literal["left", "right"]
DemoStatus = Literal["new", "accepted", "rejected"]
DemoSource = Annotated[str, OneOf(SOURCES)]


class Body(BaseModel):
    """A request body, or a part of one. Strict: a JSON true is not a number nor 1 a text (lax mode
    would read them as 1.0 and "1"), numbers are finite, and a field the body does not have is
    refused, not dropped (a misspelt "nots" would lose the notes). What text and integers may
    hold is the guard's rule (``server.core.values``), met before any body is parsed."""

    model_config = ConfigDict(strict=True, allow_inf_nan=False, extra="forbid")


class Segment(Body):
    name: str = Field(min_length=1, max_length=MAX_TAG_CHARS)
    start_s: float = Field(ge=0)
    end_s: float = Field(ge=0)

    @field_validator("end_s")
    @classmethod
    def _ordered(cls, end: float, info) -> float:
        if end <= info.data.get("start_s", 0.0):
            raise ValueError("a segment must end after it starts")
        return end


Tag = Annotated[str, Field(min_length=1, max_length=MAX_TAG_CHARS)]
Task = Annotated[str, Field(min_length=1, max_length=MAX_TASK_CHARS)]
Notes = Annotated[str, Field(max_length=MAX_NOTES_CHARS)]
# One arm's five joint angles (rad, NAOqi's order); the arm's limits are checked by the server.
# Numbers of a JSON body are strict: a JSON true is not an angle (lax mode would read it as 1.0).
Angle = Annotated[float, Field(strict=True, allow_inf_nan=False)]  # rad
JointValues = Annotated[list[Angle], Field(min_length=5, max_length=5)]
RateHz = Annotated[float, Field(strict=True, ge=MIN_RATE_HZ, le=MAX_RATE_HZ)]
ImageFraction = Annotated[float, Field(strict=True, ge=0, le=1)]  # a pixel coordinate over the image size


class DemoCreate(Body):
    arm: ArmName
    rate_hz: RateHz = 50.0
    samples: list[JointValues] = Field(min_length=2)
    times: SampleTimes = None
    task: Task = "grasp-cube"
    source: DemoSource = "upload"
    notes: Notes = ""
    tags: list[Tag] = Field([], max_length=MAX_TAGS)


class DemoUpdate(Body):
    status: DemoStatus | None = None
    arm: ArmName | None = None
    task: Task | None = None
    tags: list[Tag] | None = Field(None, max_length=MAX_TAGS)
    notes: Notes | None = None
    segments: list[Segment] | None = Field(None, max_length=MAX_SEGMENTS)
    proposed_segments: list[Segment] | None = Field(None, max_length=MAX_SEGMENTS)  # [] clears the proposal
    trim: list[Annotated[float, Field(ge=0, allow_inf_nan=False)]] | None = Field(
        None, max_length=2, description="[start_s, end_s] to use only that span (samples kept); [] removes the trim"
    )


RowId = Annotated[int, Field(ge=1, le=MAX_ID)]  # what the database's integer ids can hold


class DemosBulkUpdate(Body):
    """One change to many demos at once, all or nothing: tags are added and removed (never
    replaced), so demos on other pages keep the tags they had."""

    ids: list[RowId] = Field(min_length=1, max_length=10_000)
    status: DemoStatus | None = None
    add_tags: list[Tag] = Field(default_factory=list, max_length=50)
    remove_tags: list[Tag] = Field(default_factory=list, max_length=50)


class DemosBulkResult(BaseModel):
    updated: int


class DemosBulkDelete(Body):
    """Many demos deleted in one transaction: all of them, or (an unknown id) none."""

    ids: list[RowId] = Field(min_length=1, max_length=10_000)


class DemosDeleted(BaseModel):
    deleted: int


class ExportCreate(Body):
    """The demos with ``ids``, or every demo the Demos page's filters show (all of them, by name:
    an unknown filter is refused rather than ignored)."""

    model_config = ConfigDict(extra="forbid")
    format: Literal["lerobot", "lerobot-v3.0", "robomimic", "mcap", "csv", "json", "npz"]
    ids: list[RowId] | None = Field(None, max_length=100_000)  # default: every demo matching the filters
    arm: ArmName | None = None
    status: DemoStatus | None = None
    task: Task | None = None
    source: DemoSource | None = None
    tag: Tag | None = None
    recorded_by: str | None = Field(None, max_length=64)
    # A dataset snapshot's demos as they were (a model's data), filtered by arm and status only.
    snapshot: RowId | None = None


class SuspicionsPublic(BaseModel):
    scored: int
    flagged: int  # demos with at least one measure far from their arm's others


class SegmentProposalsRequest(Body):
    demo_ids: list[RowId] | None = Field(None, max_length=2000)  # default: every demo without segments


class SegmentProposalsPublic(BaseModel):
    trained_on: int  # labelled demos the SVM learned from
    order: list[str]  # the segments in the order the labelled demos go through them
    proposed: int  # demos that got a proposal
    held_out: dict[str, Any]  # leave-one-demo-out boundary error (s) and window accuracy


class DemoPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    arm: str
    rate_hz: float
    source: str
    status: str
    task: str
    tags: list[str]
    notes: str
    segments: list[dict[str, Any]]
    proposed_segments: list[dict[str, Any]]
    suspicion: float
    suspicion_reasons: list[str]
    trim_start_s: float | None
    trim_end_s: float | None
    created_at: datetime
    created_by: str  # who recorded or imported it ("" before accounts)
    sample_count: int
    duration_s: float


class DemoDetail(DemoPublic):
    timing: dict[str, Any] | None = None  # how the samples arrived (server.core.timing), where they had times
    robot_condition: dict[str, Any] | None = None  # the robot's as the recording began (RobotCondition)
    samples: list[list[float]]


class DemosPublic(BaseModel):
    data: list[DemoPublic]
    count: int


class ServingPublic(BaseModel):
    """What predict serves for one role (``left``, ``right``: that arm's generator; ``selector``:
    the hand selector), since when and why; ``model_id`` null when nothing is trained for it."""

    role: str
    model_id: int | None
    kind: str | None
    since: datetime | None
    reason: str
    by: str = ""  # who made the change (a decision's maker, a job's launcher)


class ServingsPublic(BaseModel):
    data: list[ServingPublic]
    count: int


class LabelChangePublic(BaseModel):
    """One edit of a demo's labels; ``changes``: each field changed, as ``[before, after]``."""

    model_config = ConfigDict(from_attributes=True)
    id: int
    at: datetime
    by: str
    changes: dict[str, list[Any]]


class LabelChangesPublic(BaseModel):
    data: list[LabelChangePublic]
    count: int


JointName = Annotated[str, Field(pattern=r"^[A-Z][A-Za-z]{1,30}$")]


class RobotCondition(Body):
    """The robot as the bridge read it (``Bridge.condition``): what a lab checks before trusting a
    demo or a run."""

    model_config = ConfigDict(extra="forbid")
    awake: bool
    autonomous_life: str = Field(pattern=r"^[A-Za-z_-]{1,32}$")  # solitary, interactive, disabled, safeguard
    stiffness: dict[Literal["Head", "LArm", "RArm"], Annotated[float, Field(ge=0, le=1)]]
    reflexes: dict[
        Literal["collision_protection_left_arm", "collision_protection_right_arm", "smart_stiffness", "fall_manager"],
        bool | None,
    ]
    temperatures: dict[JointName, Annotated[float, Field(ge=-40, le=200)]] = Field(max_length=40)  # °C
    battery: int = Field(ge=0, le=100)


class RecordingCreate(Body):
    arm: ArmName
    rate_hz: RateHz = 50.0
    source: DemoSource = "robot"
    task: Task = "grasp-cube"
    condition: RobotCondition | None = None  # the robot's as the recording began (the bridge sends it)
    correcting: int | None = Field(None, strict=True, gt=0, lt=2**63)  # the robot run this recording corrects by hand


class RecordingFinish(Body):
    """The labels a finished recording's demo is stored with."""

    tags: list[Tag] = Field(default_factory=list, max_length=MAX_TAGS)
    notes: Notes = ""


SampleTimes = Annotated[
    list[Annotated[float, Field(strict=True, ge=0, le=MAX_DEMO_SECONDS, allow_inf_nan=False)]] | None,
    Field(
        None,
        description="When each sample was taken, s from the recording's start (increasing): samples that "
        "arrived unevenly are resampled onto rate_hz over their real duration",
    ),
]


class RecordingChunkIn(Body):
    seq: int = Field(ge=0, le=MAX_ID)
    samples: list[JointValues] = Field(min_length=1)
    times: SampleTimes = None


class RecordingPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    arm: str
    rate_hz: float
    source: str
    status: str
    chunks: int = Field(validation_alias=AliasChoices("chunks", "chunk_count"))
    samples: int = Field(validation_alias=AliasChoices("samples", "sample_count"))
    demo_id: int | None
    created_by: str


class ObservationCreate(Body):
    cx: ImageFraction
    cy: ImageFraction
    head_pitch: Angle
    head_yaw: Angle


class ObservationPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    cx: float
    cy: float
    head_pitch: float
    head_yaw: float
    detected: bool
    image: str | None
    # mm on the bench from where the target's other sightings see the mark, and why that is odd
    offset_mm: float | None = None
    warning: str | None = None


class TargetCreate(Body):
    arm: ArmName
    joints: JointValues
    notes: Notes = ""
    observations: list[ObservationCreate] = []


class TargetUpdate(Body):
    notes: Notes | None = None


class TargetPublic(BaseModel):
    id: int
    arm: str
    joints: list[float]
    joint_names: list[str]
    grasp_point: list[float]  # where J_T puts the grasp point, torso frame (m)
    cube_xy: list[float] | None  # where the cube was, when the target was captured in the 3D view
    notes: str
    observations: list[ObservationPublic]
    created_by: str


class TargetsPublic(BaseModel):
    data: list[TargetPublic]
    count: int


class CalibrationPublic(BaseModel):
    id: int
    created_at: datetime
    created_by: str
    job_id: int | None
    target_ids: list[int]
    deviations: dict[str, float]  # {parameter: fitted deviation from the URDF}; held ones are 0
    # estimates with uncertainty per parameter, which were held, residuals per arm before / after /
    # leave one target out (server.learning.calibration.Calibration.summary)
    summary: dict[str, Any]
    in_use: bool  # the newest: what training with robot_model "calibrated" plans with


class CalibrationsPublic(BaseModel):
    data: list[CalibrationPublic]
    count: int


class TemplateCreate(Body):
    demo_ids: list[Annotated[int, Field(gt=0, lt=2**63)]] = Field(min_length=1, max_length=10_000)
    method: Literal["mean", "dtw"] = "mean"


class TemplatePublic(BaseModel):
    id: int
    arm: str
    method: str
    steps: int
    demo_ids: list[int]
    duration_s: float
    samples: list[list[float]]
    spread: list[list[float]]


def _registered_kind(kind: str) -> str:
    if kind not in KINDS:  # read at each request: a kind registered after start-up is one too
        raise ValueError(f"{kind!r:.100} is not a job kind (known: {', '.join(sorted(KINDS))})")
    return kind


class JobCreate(Body):
    kind: Annotated[
        str,
        AfterValidator(_registered_kind),
        Field(max_length=64, json_schema_extra=lambda schema: schema.update(enum=sorted(KINDS))),
    ]
    params: dict[str, Any] = {}


class JobPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    kind: str
    params: dict[str, Any]
    status: str
    progress: float
    message: str
    metrics: list[Any]
    result: dict[str, Any]
    created_at: datetime
    created_by: str  # who launched it
    snapshot_id: int | None  # the data it learned from (server.jobs.snapshot)
    started_at: datetime | None
    finished_at: datetime | None


class JobDetail(JobPublic):
    log: list[Any]


class JobsPublic(BaseModel):
    data: list[JobPublic]
    count: int


class ModelPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    kind: str
    arm: str | None
    params: dict[str, Any]
    metrics: dict[str, Any]
    sha256: str
    report: str | None
    job_id: int | None
    snapshot_id: int | None  # the data it learned from, exactly (GET /api/snapshots/{id})
    created_at: datetime
    created_by: str  # who launched the job that trained it
    decision: str | None
    decision_note: str
    decided_at: datetime | None
    decided_by: str
    serving: bool = False  # what predict uses now for its arm (or as the hand selector)
    planned_with: str | None  # the robot model it plans with: "calibration 3 (24 targets)", "the URDF: …"


class ModelUpdate(Body):
    decision: Literal["accepted", "rejected"] | None  # None withdraws the verdict
    decision_note: str = Field("", max_length=2000)


class ModelsPublic(BaseModel):
    data: list[ModelPublic]
    count: int


class Suggestion(BaseModel):
    x: float  # cube centre on the bench, torso frame (m)
    y: float
    error_mm: float  # the generator's grasp-point error there, from its bench map
    spread_mm: float  # how much its generated grasp points there disagree across views and starts


class SuggestionsPublic(BaseModel):
    """Where to teach next by the model's bench map; the model learnt from ``trained_on_grasps`` of
    the arm's ``taught_grasps`` (the rest held out to measure it, or taught since), and no
    suggestion comes near any of them."""

    model_id: int
    arm: str
    data: list[Suggestion]
    count: int
    trained_on_grasps: int
    taught_grasps: int


class BenchMapPublic(BaseModel):
    model_id: int
    arm: str
    xy: list[list[float]]
    error_mm: list[float]
    spread_mm: list[float]
    taught_xy: list[list[float]]


class Sighting(Body):
    """The mark as the mouth camera saw it: its centre in the image and the head angles."""

    model_config = ConfigDict(extra="forbid")
    cx: ImageFraction
    cy: ImageFraction
    head_pitch: Angle
    head_yaw: Angle


class PredictRequest(Body):
    cx: ImageFraction
    cy: ImageFraction
    head_pitch: Angle
    head_yaw: Angle
    left_joints: JointValues
    right_joints: JointValues


class PredictResponse(BaseModel):
    arm: str
    trajectory: list[list[float]]
    duration_s: float
    safety: dict[str, Any]
    generator_id: int
    selector_id: int
    generator_name: str  # "gru #12 (left)": the model that made the trajectory
    selector_name: str  # the hand selector that chose the arm
    planned_with: str  # the robot model the generator plans with: "calibration 3", "the URDF"
    coverage_note: str | None  # set when the chosen arm's targets do not cover the mark
    observation: Sighting  # what it was made from
    # the feed-forward correction learnt from the arm's runs, applied to the trajectory (None: no runs)
    execution_correction: dict[str, Any] | None


class DatasetPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    arm: str
    template_id: int | None
    params: dict[str, Any]
    rows: int
    sha256: str
    job_id: int | None
    created_at: datetime


class ExportFormatPublic(BaseModel):
    name: str
    label: str
    suffix: str


class FigurePublic(BaseModel):
    name: str  # the figure's file is {name}.png in a model's report
    title: str


class FactsPublic(BaseModel):
    arms: list[str]
    arm_joints: list[str]  # an arm's joints without the L/R prefix, in trajectory order
    joint_names: dict[str, list[str]]  # per arm, as NAOqi names them
    demo_statuses: list[str]
    demo_sources: list[str]
    job_statuses: list[str]
    active_job_statuses: list[str]  # a job in one of these may still change
    export_formats: list[ExportFormatPublic]
    import_suffixes: list[str]
    figures: list[FigurePublic]


# What an event's value may hold (the bridge makes it so, ``server.bridge.event_value``): finite
# numbers, switches and short printable ASCII text, alone or in a short flat list.
EventScalar = (
    Annotated[float, Field(strict=True, allow_inf_nan=False)]
    | bool
    | Annotated[str, Field(pattern=r"^[\x20-\x7e]{0,200}$")]
)


class RunEvent(Body):
    """Something NAOqi raised while the motion ran (velocity clipped, a move that failed)."""

    model_config = ConfigDict(extra="forbid")
    at_s: float = Field(strict=True, ge=0, le=3600, allow_inf_nan=False)
    event: str = Field(pattern=r"^[A-Za-z0-9/_.-]{1,100}$")  # an ALMemory key
    value: EventScalar | Annotated[list[EventScalar], Field(max_length=20)] | None = None


class RobotRunCreate(Body):
    """A replay on a robot as the bridge reports it (``RanPlan``)."""

    model_config = ConfigDict(extra="forbid")
    arm: Literal["left", "right"]
    trajectory: list[JointValues] = Field(min_length=2, max_length=10_000)
    duration_s: float = Field(gt=0, le=600)
    safety: dict[str, Any]
    generator_id: int | None = None
    selector_id: int | None = None
    outcome: Literal["completed", "stopped"]
    final_joints: JointValues
    head_pitch: Angle
    head_yaw: Angle
    robot: str = Field("", max_length=128)
    seen_before: Sighting | None = None  # what the plan was made from (the predict's observation)
    condition: RobotCondition | None = None  # the robot as the run began
    events: list[RunEvent] = Field(default_factory=list, max_length=200)


class RobotRunPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    arm: str
    robot: str
    generator_id: int | None
    selector_id: int | None
    duration_s: float
    safety: dict[str, Any]
    outcome: str
    final_joints: list[float]
    hand_end: list[float]
    mark: list[float] | None
    error_mm: float | None
    detail: str
    seen_before: list[float] | None  # (Cx, Cy, Hp, Hy) the mark for the plan
    seen_after: list[float] | None  # … after the motion
    condition: dict[str, Any] | None  # the robot as the run began (RobotCondition)
    events: list[dict[str, Any]]  # what NAOqi raised during it (RunEvent)
    correction_demo_id: int | None  # the demo in which the teacher corrected it by hand
    created_at: datetime
    created_by: str  # whose link ran it


class RobotRunsPublic(BaseModel):
    data: list[RobotRunPublic]
    count: int
