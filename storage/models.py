"""ORM tables (SQLAlchemy 2). Arrays live in rows as float32 blobs; big files are artefacts."""

from __future__ import annotations

import hashlib
from datetime import UTC, datetime
from typing import Any, Protocol

import numpy as np
from sqlalchemy import (
    JSON,
    BigInteger,
    DateTime,
    ForeignKey,
    LargeBinary,
    Row,
    Select,
    String,
    Text,
    TypeDecorator,
    select,
)
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

from storage.arrays import decode_array, encode_array

MAX_ID = 2**31 - 1  # the largest id every database holds: PostgreSQL's INTEGER is 32-bit


def storable_id(item_id: int) -> bool:
    """Whether a row may have ``item_id`` (PostgreSQL refuses to compare an id to a larger one)."""
    return 0 < item_id <= MAX_ID


def now() -> datetime:
    return datetime.now(UTC)


class UTCDateTime(TypeDecorator):
    """Timestamps stored in UTC and always read back timezone-aware (SQLite drops the zone)."""

    impl = DateTime
    cache_ok = True

    def process_bind_param(self, value: datetime | None, dialect) -> datetime | None:
        if value is not None and value.tzinfo is not None:
            value = value.astimezone(UTC).replace(tzinfo=None)
        return value

    def process_result_value(self, value: datetime | None, dialect) -> datetime | None:
        return value.replace(tzinfo=UTC) if value is not None and value.tzinfo is None else value


class Base(DeclarativeBase):
    type_annotation_map = {dict[str, Any]: JSON, list[Any]: JSON, datetime: UTCDateTime}
    # SQLite reuses the largest rowid after a delete without AUTOINCREMENT; ids must never come back.
    __table_args__ = {"sqlite_autoincrement": True}


class ArrayColumns:
    """A row holding one array in ``data`` + ``shape``."""

    data: Mapped[bytes] = mapped_column(LargeBinary)
    shape: Mapped[str] = mapped_column(String(64))

    @property
    def array(self) -> np.ndarray:
        return decode_array(self.data, self.shape)

    @array.setter
    def array(self, values: np.ndarray) -> None:
        self.data, self.shape = encode_array(values)


class DemoSamples(ArrayColumns, Base):
    """A demo's samples, in a row of their own: listing, labelling and counting demos never read
    them. (In one row, SQLite walks a long demo's overflow pages to reach any column stored after
    the samples.)"""

    __tablename__ = "demo_samples"
    __table_args__ = {}  # keyed by its demo: no rowid alias to protect
    demo_id: Mapped[int] = mapped_column(ForeignKey("demo.id", ondelete="CASCADE"), primary_key=True)


class Demo(Base):
    __tablename__ = "demo"
    id: Mapped[int] = mapped_column(primary_key=True)
    arm: Mapped[str] = mapped_column(String(8), index=True)
    rate_hz: Mapped[float]
    source: Mapped[str] = mapped_column(String(16), index=True, default="upload")  # sim|robot|upload
    status: Mapped[str] = mapped_column(String(16), index=True, default="new")  # new|accepted|rejected
    task: Mapped[str] = mapped_column(String(64), index=True, default="grasp-cube")
    tags: Mapped[list[Any]] = mapped_column(default=list)
    notes: Mapped[str] = mapped_column(Text, default="")
    segments: Mapped[list[Any]] = mapped_column(default=list)  # [{name, start_s, end_s}]
    proposed_segments: Mapped[list[Any]] = mapped_column(default=list)  # the segmenter's, until accepted
    suspicion: Mapped[float] = mapped_column(default=0.0, index=True)  # how unlike its arm's others it is
    # A trim keeps the samples and says which span templates, training and demos of a grasp use.
    trim_start_s: Mapped[float | None] = mapped_column()
    trim_end_s: Mapped[float | None] = mapped_column()
    suspicion_reasons: Mapped[list[Any]] = mapped_column(default=list)
    meta: Mapped[dict[str, Any]] = mapped_column(default=dict)
    created_at: Mapped[datetime] = mapped_column(default=now)
    created_by: Mapped[str] = mapped_column(String(64), index=True, default="")  # who recorded or imported it
    # Kept beside the samples so that listing never decodes them.
    sample_count: Mapped[int] = mapped_column(default=0)
    duration_s: Mapped[float] = mapped_column(default=0.0)
    # The same motion imported twice is found by this (arm, rate and samples), not by file name.
    content_sha256: Mapped[str] = mapped_column(String(64), index=True, default="")
    # Loaded when asked for; deleted with the demo by the database (ON DELETE CASCADE).
    stored_samples: Mapped[DemoSamples] = relationship(cascade="all, delete-orphan", passive_deletes=True)

    @property
    def data(self) -> bytes:
        """The samples as stored (float32 bytes)."""
        return self.stored_samples.data

    @property
    def array(self) -> np.ndarray:
        """The samples ``(T,5)``."""
        return self.stored_samples.array

    @array.setter
    def array(self, values: np.ndarray) -> None:
        if self.stored_samples is None:
            self.stored_samples = DemoSamples()
        self.stored_samples.array = values
        self.sample_count = int(np.shape(values)[0])
        self.duration_s = (self.sample_count - 1) / self.rate_hz
        self.content_sha256 = demo_content_sha256(self.arm, self.rate_hz, self.data)

    @property
    def used(self) -> np.ndarray:
        """The samples ``(T',5)`` inside the trim (all of them when untrimmed)."""
        return used_samples(self, self.array)

    @property
    def used_segments(self) -> list[dict[str, Any]]:
        """The segments on ``used``'s clock (its first sample at 0 s): a span partly trimmed off is
        cut at the trim, one wholly trimmed off is left out."""
        first, end = used_span(self)
        offset, length = first / self.rate_hz, max(0, end - first - 1) / self.rate_hz
        kept = []
        for segment in self.segments:
            start = min(max(segment["start_s"] - offset, 0.0), length)
            stop = min(max(segment["end_s"] - offset, 0.0), length)
            if stop > start:
                kept.append({**segment, "start_s": round(start, 6), "end_s": round(stop, 6)})
        return kept


def usable_demos(arm: str | None = None) -> Select[Demo]:
    """The demos that templates, training and the checks learn from (of ``arm``, or of both): all
    but the rejected ones, by id."""
    query = select(Demo).where(Demo.status != "rejected")
    return (query if arm is None else query.where(Demo.arm == arm)).order_by(Demo.id)


class Spanned(Protocol):
    """What a trim is read from: a Demo, a row of its columns, a snapshot's entry."""

    @property
    def rate_hz(self) -> float: ...
    @property
    def sample_count(self) -> int: ...
    @property
    def trim_start_s(self) -> float | None: ...
    @property
    def trim_end_s(self) -> float | None: ...


def used_span(demo: Spanned | Row) -> tuple[int, int]:
    """The first and one-past-last index of the samples ``demo``'s trim keeps (a Demo, or a row
    of its columns)."""
    if demo.trim_start_s is None or demo.trim_end_s is None:
        return 0, demo.sample_count
    first = max(0, round(demo.trim_start_s * demo.rate_hz))
    return first, min(demo.sample_count, round(demo.trim_end_s * demo.rate_hz) + 1)


def used_samples(demo: Spanned | Row, samples: np.ndarray) -> np.ndarray:
    """Of ``demo``'s samples ``(T,5)``, those ``(T',5)`` inside its trim."""
    first, end = used_span(demo)
    return samples[first:end]


def demo_content_sha256(arm: str, rate_hz: float, data: bytes) -> str:
    return hashlib.sha256(f"{arm}|{float(rate_hz)!r}|".encode() + data).hexdigest()


class LabelChange(Base):
    """One edit of a demo's labels: who made it, when, and each field's value before and after."""

    __tablename__ = "label_change"
    id: Mapped[int] = mapped_column(primary_key=True)
    demo_id: Mapped[int] = mapped_column(ForeignKey("demo.id", ondelete="CASCADE"), index=True)
    at: Mapped[datetime] = mapped_column(default=now)
    by: Mapped[str] = mapped_column(String(64), default="")
    changes: Mapped[dict[str, Any]] = mapped_column(default=dict)  # {field: [before, after]}


class Recording(Base):
    """A live capture in progress; samples arrive in numbered chunks."""

    __tablename__ = "recording"
    id: Mapped[int] = mapped_column(primary_key=True)
    arm: Mapped[str] = mapped_column(String(8))
    rate_hz: Mapped[float]
    source: Mapped[str] = mapped_column(String(16), default="robot")
    task: Mapped[str] = mapped_column(String(64), default="grasp-cube")
    status: Mapped[str] = mapped_column(String(16), default="open")  # open|finished|discarded
    demo_id: Mapped[int | None] = mapped_column(ForeignKey("demo.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(default=now)
    created_by: Mapped[str] = mapped_column(String(64), default="")
    # Counted as chunks arrive, so an append or a listing never loads the chunks themselves.
    chunk_count: Mapped[int] = mapped_column(default=0)
    sample_count: Mapped[int] = mapped_column(default=0)
    condition: Mapped[dict[str, Any] | None] = mapped_column(default=None)  # the robot's as it began
    # the robot run whose end the teacher corrects by hand in this recording (its demo: a correction)
    correcting: Mapped[int | None] = mapped_column(ForeignKey("robot_run.id", ondelete="SET NULL"), default=None)


class RecordingChunk(ArrayColumns, Base):
    __tablename__ = "recording_chunk"
    __table_args__ = {}  # a composite key: no rowid alias to protect
    recording_id: Mapped[int] = mapped_column(ForeignKey("recording.id", ondelete="CASCADE"), primary_key=True)
    seq: Mapped[int] = mapped_column(primary_key=True)
    # When each sample was taken, s from the recording's start (float64); None: on the nominal clock.
    times: Mapped[bytes | None] = mapped_column(LargeBinary, nullable=True, default=None)

    @property
    def sample_times(self) -> np.ndarray | None:
        return None if self.times is None else np.frombuffer(self.times, dtype="<f8").copy()


class Target(ArrayColumns, Base):
    __tablename__ = "target"
    id: Mapped[int] = mapped_column(primary_key=True)
    arm: Mapped[str] = mapped_column(String(8), index=True)
    notes: Mapped[str] = mapped_column(Text, default="")
    meta: Mapped[dict[str, Any]] = mapped_column(default=dict)
    created_at: Mapped[datetime] = mapped_column(default=now)
    created_by: Mapped[str] = mapped_column(String(64), default="")
    observations: Mapped[list[Observation]] = relationship(
        back_populates="target", cascade="all, delete-orphan", order_by="Observation.id"
    )


class Observation(Base):
    __tablename__ = "observation"
    id: Mapped[int] = mapped_column(primary_key=True)
    target_id: Mapped[int] = mapped_column(ForeignKey("target.id", ondelete="CASCADE"), index=True)
    cx: Mapped[float]
    cy: Mapped[float]
    head_pitch: Mapped[float]
    head_yaw: Mapped[float]
    detected: Mapped[bool] = mapped_column(default=False)
    image: Mapped[str | None] = mapped_column(String(255))  # artefact path
    image_sha256: Mapped[str | None] = mapped_column(String(64))
    target: Mapped[Target] = relationship(back_populates="observations")

    @property
    def row(self) -> list[float]:
        """``[cx, cy, head_pitch, head_yaw]``: the observation as the learning library reads it."""
        return [self.cx, self.cy, self.head_pitch, self.head_yaw]


class Template(ArrayColumns, Base):
    __tablename__ = "template"
    id: Mapped[int] = mapped_column(primary_key=True)
    arm: Mapped[str] = mapped_column(String(8))
    method: Mapped[str] = mapped_column(String(8))
    steps: Mapped[int]
    demo_ids: Mapped[list[Any]] = mapped_column()
    spread: Mapped[list[Any]] = mapped_column()
    duration_s: Mapped[float]
    created_at: Mapped[datetime] = mapped_column(default=now)


class Job(Base):
    __tablename__ = "job"
    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))  # augment|train|evaluate|pipeline
    params: Mapped[dict[str, Any]] = mapped_column()
    status: Mapped[str] = mapped_column(String(16), index=True, default="queued")
    progress: Mapped[float] = mapped_column(default=0.0)
    message: Mapped[str] = mapped_column(Text, default="")
    metrics: Mapped[list[Any]] = mapped_column(default=list)  # per-epoch reports
    log: Mapped[list[Any]] = mapped_column(default=list)
    result: Mapped[dict[str, Any]] = mapped_column(default=dict)  # ids of what it made
    cancel_requested: Mapped[bool] = mapped_column(default=False)
    created_by: Mapped[str] = mapped_column(String(64), default="")  # who launched it
    snapshot_id: Mapped[int | None] = mapped_column(ForeignKey("dataset_snapshot.id", ondelete="SET NULL"))
    worker_pid: Mapped[int | None]
    worker_host: Mapped[str | None] = mapped_column(String(255))  # workers may run on other machines
    heartbeat_at: Mapped[datetime | None]  # the worker's last sign of life while it runs the job
    created_at: Mapped[datetime] = mapped_column(default=now)
    started_at: Mapped[datetime | None]
    finished_at: Mapped[datetime | None]


class Dataset(Base):
    __tablename__ = "dataset"
    id: Mapped[int] = mapped_column(primary_key=True)
    arm: Mapped[str] = mapped_column(String(8))
    template_id: Mapped[int | None] = mapped_column(ForeignKey("template.id", ondelete="SET NULL"))
    params: Mapped[dict[str, Any]] = mapped_column()
    rows: Mapped[int]
    artifact: Mapped[str] = mapped_column(String(255))
    sha256: Mapped[str] = mapped_column(String(64))
    job_id: Mapped[int | None] = mapped_column(ForeignKey("job.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(default=now)


class Model(Base):
    __tablename__ = "model"
    id: Mapped[int] = mapped_column(primary_key=True)
    kind: Mapped[str] = mapped_column(String(16))  # a generator method (gru, gmr, …) or svm
    arm: Mapped[str | None] = mapped_column(String(8))  # None for the hand selector
    params: Mapped[dict[str, Any]] = mapped_column()
    metrics: Mapped[dict[str, Any]] = mapped_column(default=dict)
    artifact: Mapped[str] = mapped_column(String(255))
    sha256: Mapped[str] = mapped_column(String(64))
    report: Mapped[str | None] = mapped_column(String(255))  # artefact directory of its evaluation
    job_id: Mapped[int | None] = mapped_column(ForeignKey("job.id", ondelete="SET NULL"))
    # The data it learned from, exactly as it was when its job began.
    snapshot_id: Mapped[int | None] = mapped_column(ForeignKey("dataset_snapshot.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(default=now)
    created_by: Mapped[str] = mapped_column(String(64), default="")
    # The user's verdict after trying it (Skoglund & Duckett's train → recall → decide): what
    # predict serves follows it, kept as ServingChange rows.
    decision: Mapped[str | None] = mapped_column(String(16))  # accepted|rejected
    decision_note: Mapped[str] = mapped_column(Text, default="")
    decided_at: Mapped[datetime | None] = mapped_column()
    decided_by: Mapped[str] = mapped_column(String(64), default="")

    @property
    def planned_with(self) -> str | None:
        """The robot model it plans with, in words (None: one that needs none, such as a hand
        selector on the thesis's pixel features, or one from before this was recorded)."""
        if "robot_model" in self.metrics:
            return self.metrics["robot_model"]
        if "calibration_id" not in self.metrics:
            return None
        calibration = self.metrics["calibration_id"]
        return "the URDF" if calibration is None else f"calibration {calibration}"


class Calibration(Base):
    """One fit of the robot's deviations from its URDF (server.learning.calibration): versioned by
    id; training uses the newest unless told to use the URDF."""

    __tablename__ = "calibration"
    id: Mapped[int] = mapped_column(primary_key=True)
    deviations: Mapped[dict[str, Any]] = mapped_column()  # {parameter: value}, RobotModel.as_dict()
    summary: Mapped[dict[str, Any]] = mapped_column()  # Calibration.summary(): estimates, uncertainty, residuals
    target_ids: Mapped[list[Any]] = mapped_column()  # the target records it was fitted from
    # What it was fitted from (server.jobs.data.calibration_inputs): equal to the data's now exactly
    # when no target or observation changed since; None for calibrations from before 2026-12-24.
    inputs_sha256: Mapped[str | None] = mapped_column(String(64), default=None)
    job_id: Mapped[int | None] = mapped_column(ForeignKey("job.id", ondelete="SET NULL"))
    created_at: Mapped[datetime] = mapped_column(default=now)
    created_by: Mapped[str] = mapped_column(String(64), default="")


class ServingChange(Base):
    """One change of the model predict serves for a role (an arm's generator, or the hand
    selector): which model, when, and why; the latest whose model is not rejected serves."""

    __tablename__ = "serving_change"
    id: Mapped[int] = mapped_column(primary_key=True)
    role: Mapped[str] = mapped_column(String(16), index=True)  # left|right|selector
    model_id: Mapped[int] = mapped_column(ForeignKey("model.id", ondelete="CASCADE"))
    at: Mapped[datetime] = mapped_column(default=now)
    reason: Mapped[str] = mapped_column(Text)
    by: Mapped[str] = mapped_column(String(64), default="")


class Artifact(Base):
    """An artefact's bytes, for a database shared by machines without a shared disk
    (``storage.artifacts.DatabaseArtifacts``)."""

    __tablename__ = "artifact"
    path: Mapped[str] = mapped_column(String(255), primary_key=True)
    data: Mapped[bytes] = mapped_column(LargeBinary)
    sha256: Mapped[str] = mapped_column(String(64))
    size: Mapped[int] = mapped_column(BigInteger)
    created_at: Mapped[datetime] = mapped_column(default=now)


class RobotRun(Base):
    """A generated trajectory played on a real robot (a real-robot trial): the plan as the safety
    filter passed it, how it ended, and where the hand ended against the mark the camera saw after."""

    __tablename__ = "robot_run"
    id: Mapped[int] = mapped_column(primary_key=True)
    arm: Mapped[str] = mapped_column(String(8))
    robot: Mapped[str] = mapped_column(String(128), default="")  # its name and NAOqi version
    generator_id: Mapped[int | None] = mapped_column(ForeignKey("model.id", ondelete="SET NULL"), index=True)
    selector_id: Mapped[int | None] = mapped_column(ForeignKey("model.id", ondelete="SET NULL"))
    trajectory: Mapped[list[Any]] = mapped_column()  # (S,5) as the robot was sent it
    duration_s: Mapped[float]
    safety: Mapped[dict[str, Any]] = mapped_column()
    outcome: Mapped[str] = mapped_column(String(16))  # completed|stopped
    final_joints: Mapped[list[Any]] = mapped_column()  # (5,) read back after the motion
    hand_end: Mapped[list[Any]] = mapped_column()  # (3,) torso frame, by FK of the robot model in use
    mark: Mapped[list[Any] | None] = mapped_column()  # (3,) where the camera saw the mark after; None: not seen
    error_mm: Mapped[float | None] = mapped_column()  # hand end to mark; None when the mark was not seen
    detail: Mapped[str] = mapped_column(Text, default="")
    image: Mapped[str | None] = mapped_column(String(255))  # artefact: the camera's picture after the motion
    # The mark as the camera saw it (Cx, Cy, Hp, Hy) for the plan and after the motion: one mark seen
    # from two head angles, which calibration adds to the taught targets' views (None: not seen)
    seen_before: Mapped[list[Any] | None] = mapped_column(default=None)
    seen_after: Mapped[list[Any] | None] = mapped_column(default=None)
    condition: Mapped[dict[str, Any] | None] = mapped_column(default=None)  # the robot as the run began
    events: Mapped[list[Any]] = mapped_column(default=list)  # what NAOqi raised during the motion
    # the demo in which the teacher moved the hand from where the run left it onto the mark
    correction_demo_id: Mapped[int | None] = mapped_column(ForeignKey("demo.id", ondelete="SET NULL"), default=None)
    created_at: Mapped[datetime] = mapped_column(default=now)
    created_by: Mapped[str] = mapped_column(String(64), default="")


class Account(Base):
    """A person who signs in: a name (unique, never reused for another), a role, and the argon2
    hash of their password (``server.domain.accounts``)."""

    __tablename__ = "account"
    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[str] = mapped_column(String(16))  # viewer|teacher|reviewer|admin
    password_hash: Mapped[str] = mapped_column(String(255))
    disabled: Mapped[bool] = mapped_column(default=False)
    created_at: Mapped[datetime] = mapped_column(default=now)
    created_by: Mapped[str] = mapped_column(String(64), default="")


class ApiToken(Base):
    """A personal API token (for the CLI, the bridge, scripts): only its SHA-256 is kept, and it
    acts with its own role, never above its owner's."""

    __tablename__ = "api_token"
    id: Mapped[int] = mapped_column(primary_key=True)
    account_id: Mapped[int] = mapped_column(ForeignKey("account.id", ondelete="CASCADE"), index=True)
    name: Mapped[str] = mapped_column(String(64))
    role: Mapped[str] = mapped_column(String(16))
    secret_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    created_at: Mapped[datetime] = mapped_column(default=now)
    last_used_at: Mapped[datetime | None] = mapped_column(default=None)
    revoked_at: Mapped[datetime | None] = mapped_column(default=None)
    expires_at: Mapped[datetime | None] = mapped_column(default=None)  # None: until revoked
    account: Mapped[Account] = relationship()


class LoginSession(Base):
    """A browser's signed-in session: the cookie's SHA-256, the CSRF token its writes must carry,
    and when it was last used (it ends after ``session_idle_minutes`` unused)."""

    __tablename__ = "login_session"
    id: Mapped[int] = mapped_column(primary_key=True)
    account_id: Mapped[int] = mapped_column(ForeignKey("account.id", ondelete="CASCADE"), index=True)
    secret_sha256: Mapped[str] = mapped_column(String(64), unique=True)
    csrf: Mapped[str] = mapped_column(String(64))
    created_at: Mapped[datetime] = mapped_column(default=now)
    last_seen_at: Mapped[datetime] = mapped_column(default=now)
    account: Mapped[Account] = relationship()


class DatasetSnapshot(Base):
    """What a training job learned from, frozen as it began (``server.domain.snapshots``): every
    demo of the arms with its content hash, labels and trim; the targets with their observations;
    the robot runs and the calibration planning reads. Samples are not copied: a demo's stay in
    ``demo_samples`` while it lives, and are copied to ``kept_samples`` when a
    demo is deleted while snapshots exist."""

    __tablename__ = "dataset_snapshot"
    id: Mapped[int] = mapped_column(primary_key=True)
    arms: Mapped[list[Any]] = mapped_column()
    content: Mapped[dict[str, Any]] = mapped_column()
    sha256: Mapped[str] = mapped_column(String(64), index=True)  # of ``content``: equal exactly when the data is
    created_at: Mapped[datetime] = mapped_column(default=now)
    created_by: Mapped[str] = mapped_column(String(64), default="")


class KeptSamples(ArrayColumns, Base):
    """A deleted demo's samples that a snapshot may still name, by the demo's (never reused) id."""

    __tablename__ = "kept_samples"
    __table_args__ = {}
    demo_id: Mapped[int] = mapped_column(primary_key=True, autoincrement=False)
