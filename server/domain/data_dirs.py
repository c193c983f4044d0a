"""A data directory as ``teachbench example-data`` writes it (``demos/``, ``targets/`` with their
observations, ``images/``, ``manifest.json``) into the database, all or nothing."""

from __future__ import annotations

import uuid
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from server.core.records import FormatError, TargetRecord, load_data_dir
from server.domain.demos import refuse_duplicates
from server.domain.errors import Conflict
from storage.arrays import encode_array
from storage.artifacts import ArtifactStore
from storage.models import Demo, Observation
from storage.models import Target as TargetRow

MAX_IMAGE_BYTES = 20_000_000  # a mouth-camera frame is tens of kB; 640×480 raw RGB is under 1 MB
IMAGE_MAGICS = (b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff")


def is_data_dir(root: Path) -> bool:
    """Whether ``root`` is laid out as a teachbench data directory (rather than, say, a LeRobot dataset)."""
    return (root / "manifest.json").is_file() or (root / "demos").is_dir() or (root / "targets").is_dir()


def import_data_dir(
    session: Session,
    artifacts: ArtifactStore,
    root: Path,
    by: str,
    allow_duplicates: bool = False,
    source: str = "upload",
) -> tuple[list[Demo], list[TargetRow]]:
    """Every demo and target (with its observations' images) under ``root`` → stored rows, made
    ``by``, the demos with ``source`` (demo files do not say where they came from).
    FormatError names the first bad file, Conflict a motion or target posture already stored (unless
    ``allow_duplicates``); either way nothing is stored."""
    data = load_data_dir(root)
    demos: list[Demo] = []
    for demo in data.demos:
        row = Demo(
            arm=demo.arm,
            rate_hz=demo.rate_hz,
            task=demo.task,
            source=source,
            notes=demo.notes,
            meta=demo.meta,
            created_by=by,
        )
        row.array = demo.samples
        demos.append(row)
    images = [_observation_images(root, target, i) for i, target in enumerate(data.targets)]
    if not allow_duplicates:
        refuse_duplicates(session, demos)
        _refuse_duplicate_targets(session, data.targets)
    written: list[str] = []
    try:
        targets: list[TargetRow] = []
        for target, target_images in zip(data.targets, images, strict=True):
            target_row = TargetRow(arm=target.arm, notes=target.notes, meta=target.meta, created_by=by)
            target_row.array = target.joints
            for record, image in zip(target.observations, target_images, strict=True):
                observation = Observation(
                    cx=record.cx,
                    cy=record.cy,
                    head_pitch=record.head_pitch,
                    head_yaw=record.head_yaw,
                    detected=record.detected,
                )
                if image is not None:
                    observation.image = f"images/import-{uuid.uuid4().hex}{image.suffix.lower()}"
                    observation.image_sha256 = artifacts.write(observation.image, image.read_bytes())
                    written.append(observation.image)
                target_row.observations.append(observation)
            targets.append(target_row)
        session.add_all([*demos, *targets])
        session.commit()
    except BaseException:
        session.rollback()
        for name in written:
            artifacts.remove(name)
        raise
    return demos, targets


def _observation_images(root: Path, target: TargetRecord, index: int) -> list[Path | None]:
    """Each observation's image file, checked before anything is stored: inside ``root``, a PNG or
    JPEG, of a sensible size."""
    base = root.resolve()
    out: list[Path | None] = []
    for k, record in enumerate(target.observations):
        if not record.image:
            out.append(None)
            continue
        where = f"target {index}, observation {k}: image {record.image!r}"
        image = (root / "targets" / record.image).resolve()
        if not image.is_relative_to(base):
            raise FormatError(f"{where} lies outside the data directory")
        if not image.is_file():
            raise FormatError(f"{where} does not exist")
        if image.stat().st_size > MAX_IMAGE_BYTES:
            raise FormatError(f"{where} is larger than {MAX_IMAGE_BYTES // 1_000_000} MB")
        with image.open("rb") as file:
            if not file.read(8).startswith(IMAGE_MAGICS):
                raise FormatError(f"{where} is not a PNG or JPEG")
        out.append(image)
    return out


def _refuse_duplicate_targets(session: Session, targets: list[TargetRecord]) -> None:
    """Conflict when a target's grasp posture J_T is already stored for its arm (the same folder
    imported twice)."""
    stored = session.scalars(select(TargetRow)).all()
    for i, target in enumerate(targets):
        for row in stored:
            if row.arm == target.arm and row.data == encode_array(target.joints)[0]:  # compared as stored
                raise Conflict(
                    f"target {i} ({target.arm} arm) has the same grasp posture as target {row.id} (already "
                    "imported); import with allow_duplicates=true (CLI: --allow-duplicates) to keep both",
                    code="duplicate_target",
                )
