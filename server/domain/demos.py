"""Demonstrations: validated creation, all-or-nothing import of files and bulk changes,
plotting-sized samples."""

from __future__ import annotations

import hashlib
import json
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np
from sqlalchemy import Row, bindparam, insert, select, update
from sqlalchemy.orm import Session

from server.core.records import (
    DemoRecord,
    FormatError,
    ImportBudget,
    declared_npz_samples,
    validate_joint_array,
    validate_rate,
    validate_samples,
)
from server.core.roles import Principal, Role, check_owner
from server.core.timing import check_times, on_nominal_clock
from server.domain.errors import Conflict, Forbidden, Invalid, NotFound, Stale, row_or_raise
from server.exchange.files import export_file, read_demo_file
from server.jobs.snapshot import keep_samples
from server.learning.dataset import nearest_targets
from server.learning.outliers import suspicions
from server.learning.template import motion_span
from server.robot.kinematics import ARMS, as_arm
from storage.arrays import decode_array
from storage.artifacts import ArtifactStore
from storage.db import lock_rows, read_rows
from storage.models import (
    Demo,
    DemoSamples,
    LabelChange,
    Observation,
    Target,
    demo_content_sha256,
    storable_id,
    usable_demos,
    used_samples,
)


def new_demo(arm: str, rate_hz: float, samples, where: str, **fields) -> Demo:
    """A validated demo row (not yet added); FormatError names the problem."""
    rate = validate_rate(rate_hz, where)
    array = validate_samples(arm, samples, where, rate)  # type: ignore[arg-type]
    demo = Demo(arm=arm, rate_hz=rate, **fields)
    demo.array = array
    return demo


def timed_demo(arm: str, rate_hz: float, samples, times: np.ndarray | None, where: str, **fields) -> Demo:
    """``new_demo`` of samples ``(T,5)`` taken at ``times`` ``(T,)`` s (None: on the nominal clock):
    those that arrived unevenly are resampled onto ``rate_hz`` over their real duration, tagged
    ``gaps`` where samples were missed; the demo's ``timing`` says how they arrived."""
    if times is None:
        return new_demo(arm, rate_hz, samples, where, **fields)
    rate = validate_rate(rate_hz, where)
    array = validate_joint_array(arm, samples, where)  # type: ignore[arg-type]
    resampled, timing = on_nominal_clock(array, check_times(times, len(array), f"{where} times"), rate)
    fields["meta"] = {**fields.get("meta", {}), "timing": timing.as_dict()}
    if timing.gaps:
        fields["tags"] = list(dict.fromkeys([*fields.get("tags", []), "gaps"]))
        fields["notes"] = "; ".join(n for n in (fields.get("notes", ""), timing.note) if n)
    return new_demo(arm, rate, resampled, where, **fields)


LABELS = ("status", "tags", "segments")  # what an export carries besides the motion, and an import restores


def import_demo_files(
    session: Session, files: Iterable[tuple[str, bytes]], by: str, allow_duplicates: bool = False
) -> list[Demo]:
    """Demo files (name, bytes: teachbench CSV/JSON/NPZ, robomimic HDF5, MCAP, or a zip of a LeRobot
    dataset or of such files) → stored demos with the labels they carry; the first bad file refuses
    them all, and so does a motion already stored or given twice (Conflict naming both), unless
    ``allow_duplicates``. The demos are ``by``'s (who recorded them first stays in their meta,
    where the file says)."""
    rows = []
    files = list(files)
    budget = ImportBudget()  # one for the whole request: many small files cannot add up to a bomb
    if len(files) > 1:  # one file alone is refused by its own reader, naming what is wrong with it
        declared = [declared_npz_samples(data) for name, data in files if name.lower().endswith(".npz")]
        budget.refuse_declared(sum(declared), f"{len(files)} files")
    for name, data in files:
        parsed = read_demo_file(name, data, budget)
        for i, (demo_file, labels) in enumerate(parsed):
            demo = Demo(
                arm=demo_file.arm,
                rate_hz=demo_file.rate_hz,
                task=demo_file.task,
                source="upload",
                created_by=by,
                notes=demo_file.notes,
                meta={"file": name if len(parsed) == 1 else f"{name}#{i}", **demo_file.meta}
                | ({"recorded_by": labels["recorded_by"]} if labels.get("recorded_by") else {}),
                **{k: labels[k] for k in LABELS if k in labels},
            )
            demo.array = demo_file.samples
            rows.append(demo)
    if not allow_duplicates:
        refuse_duplicates(session, rows)
    session.add_all(rows)
    session.commit()
    return rows


def filter_values(session: Session, **filters: str | None) -> dict[str, Any]:
    """The Demos page's filters that are given, as the values ``narrowed`` binds: arm, status and
    source as they are, the task as a pattern for the text anywhere in it (any case), a tag as
    the ids of the demos that carry it, ``recorded_by`` the demos of that teacher; what the list
    shows, an export takes."""
    values: dict[str, Any] = {key: filters[key] for key in ("arm", "status", "source") if filters.get(key) is not None}
    if filters.get("recorded_by") is not None:
        values["created_by"] = filters["recorded_by"]
    task = filters.get("task")
    if task:
        literal = task.replace("\\", "\\\\").replace("%", "\\%").replace("_", "\\_")  # the text, not a pattern
        values["task"] = f"%{literal}%"
    tag = filters.get("tag")
    if tag:  # tags are a JSON list: matched in Python, portable across databases
        values["tagged"] = [demo_id for demo_id, tags in session.execute(select(Demo.id, Demo.tags)) if tag in tags]
    return values


def narrowed(query, names: Iterable[str]):
    """``query`` (a select of demo columns) narrowed by the filters ``names`` (``filter_values``'
    keys), their values bound when it runs: one statement for each set of filters given, built
    once, serves every value of them."""
    for name in names:
        if name == "task":
            query = query.where(Demo.task.ilike(bindparam("task"), escape="\\"))
        elif name == "tagged":
            query = query.where(Demo.id.in_(bindparam("tagged", expanding=True)))
        else:
            query = query.where(getattr(Demo, name) == bindparam(name))
    return query


def export_demos(
    session: Session,
    format: str,
    ids: list[int] | None,
    artifacts: ArtifactStore | None = None,
    **filters: str | None,
) -> bytes:
    """The demos with ``ids``, or those the Demos page shows with ``filters`` (``filter_values``),
    as one file in ``format`` (``server.exchange.files``), each with its labels and the target it
    grasps (in an MCAP log with the camera's images of the mark, from ``artifacts``); FormatError
    when there are none or they cannot go into one file of that format."""
    query = select(Demo).order_by(Demo.id)
    if ids is not None:
        query = query.where(Demo.id.in_(ids))
    values = filter_values(session, **filters)
    return export_rows(session, format, list(session.scalars(narrowed(query, values), values)), artifacts)


def export_rows(session: Session, format: str, demos: list[Demo], artifacts: ArtifactStore | None) -> bytes:
    """``demos`` (stored, or a snapshot's as they were) as one file in ``format``."""
    labelled = []
    for demo, target in zip(demos, grasped_targets(session, demos), strict=True):
        labels = {"demo_id": demo.id, "notes": demo.notes, **{k: getattr(demo, k) for k in LABELS}}
        labels["recorded_by"] = demo.created_by
        labels["segments"] = demo.used_segments  # the samples go out trimmed: their segments with them
        if target is not None:
            labels["target"] = target_label(target, target.observations, artifacts if format == "mcap" else None)
        file = DemoRecord(as_arm(demo.arm), demo.rate_hz, demo.used, demo.task, demo.source, demo.notes, demo.meta)
        labelled.append((file, labels))
    try:
        return export_file(format, labelled)
    except ValueError as error:  # "nothing matches", "one arm / one fps per dataset"
        raise FormatError(f"export: {error}") from None


def target_label(target: Target, observations: list[Observation], artifacts: ArtifactStore | None = None) -> dict:
    """A target and camera sightings of it as an export carries them; with ``artifacts``, each
    sighting's stored image too (``png``: bytes)."""
    sightings = []
    for o in observations:
        sighting: dict[str, Any] = {
            "cx": o.cx,
            "cy": o.cy,
            "head_pitch": o.head_pitch,
            "head_yaw": o.head_yaw,
            "detected": o.detected,
        }
        image = artifacts.path(o.image) if artifacts is not None and o.image else None
        if image is not None and image.is_file():
            sighting["png"] = image.read_bytes()
        sightings.append(sighting)
    return {"id": target.id, "joints": target.array.tolist(), "observations": sightings}


def grasped_targets(session: Session, demos: list[Demo]) -> list[Target | None]:
    """For each demo, the target of its arm whose J_T is nearest its final posture (None when its
    arm has no targets)."""
    out: list[Target | None] = []
    by_arm = {arm: list(session.scalars(select(Target).where(Target.arm == arm).order_by(Target.id))) for arm in ARMS}
    joints = {arm: np.stack([t.array for t in targets]) for arm, targets in by_arm.items() if targets}
    for demo in demos:
        if demo.arm not in joints:
            out.append(None)
            continue
        out.append(by_arm[demo.arm][int(nearest_targets(demo.used[-1][None], joints[demo.arm])[0])])
    return out


def refuse_duplicates(session: Session, rows: list[Demo]) -> None:
    """Conflict when a new demo's motion is already stored, or comes twice in one import."""
    hashes = [d.content_sha256 for d in rows]
    stored = dict(session.execute(select(Demo.content_sha256, Demo.id).where(Demo.content_sha256.in_(hashes))).all())
    seen: dict[str, str] = {}
    for demo in rows:
        name = demo.meta.get("file", "a file")
        if demo.content_sha256 in stored:
            raise Conflict(
                f"{name} is the same motion as demo {stored[demo.content_sha256]} (already imported); "
                "import with allow_duplicates=true (CLI: --allow-duplicates) to keep both",
                code="duplicate_motion",
            )
        if demo.content_sha256 in seen:
            raise Conflict(f"{name} and {seen[demo.content_sha256]} are the same motion", code="duplicate_motion")
        seen[demo.content_sha256] = name


def bulk_update(
    session: Session, ids: list[int], status: str | None, add_tags: list[str], remove_tags: list[str], by: Principal
) -> int:
    """Set ``status`` and add / remove tags on every demo in ``ids`` in one transaction, each change
    in the demo's history as made ``by``; NotFound for an unknown id, Forbidden for a demo ``by``
    may not label (``check_may_label``), and then nothing changes."""
    wanted = list(dict.fromkeys(ids))
    lock_rows(session, Demo, wanted)  # concurrent tag changes add up instead of overwriting each other
    query = select(Demo.id, Demo.tags, Demo.status, Demo.created_by).where(Demo.id.in_(wanted))
    demos = {row.id: row._mapping for row in read_rows(session, query)}
    missing = [i for i in wanted if i not in demos]
    if missing:
        raise NotFound(
            f"no demo with id {missing[0]}" + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
        )
    for demo_id, demo in demos.items():
        kept = [t for t in demo["tags"] if t not in remove_tags]
        changes: dict[str, Any] = {"tags": kept + [t for t in dict.fromkeys(add_tags) if t not in kept]}
        if status is not None:
            changes["status"] = status
        check_may_label(by, demo_id, demo, changes)
        apply_labels(session, demo_id, demo, changes, by.name)
    session.commit()
    return len(demos)


def check_may_label(by: Principal, demo_id: int, demo: Mapping[Any, Any], changes: dict) -> None:
    """Forbidden unless ``by`` may make ``changes`` to the demo (its columns ``demo``): a reviewer
    any change; a teacher any but its status, on the demos they recorded."""
    if by.may(Role.reviewer):
        return
    if "status" in changes and changes["status"] != demo["status"]:
        raise Forbidden(f"accepting or rejecting a demo needs the reviewer role; {by.name} is a {by.role.name}")
    check_owner(by, demo["created_by"], f"demo {demo_id}")


def delete_demos(session: Session, ids: list[int]) -> int:
    """Delete every demo in ``ids`` in one transaction (their label history with them); NotFound
    naming an unknown id, and then none is deleted. The samples of one a dataset snapshot may name
    are kept (``server.domain.snapshots.keep_samples``)."""
    wanted = list(dict.fromkeys(ids))
    if not all(map(storable_id, wanted)):  # no row has such an id (and no database compares one)
        raise NotFound(f"no demo with id {next(i for i in wanted if not storable_id(i))}")
    lock_rows(session, Demo, wanted)
    found = set(session.scalars(select(Demo.id).where(Demo.id.in_(wanted))))
    missing = [i for i in wanted if i not in found]
    if missing:
        raise NotFound(
            f"no demo with id {missing[0]}" + (f" (and {len(missing) - 1} more)" if len(missing) > 1 else "")
        )
    keep_samples(session, wanted)
    for demo in session.scalars(select(Demo).where(Demo.id.in_(wanted))):
        session.delete(demo)
    session.commit()
    return len(wanted)


def apply_labels(session: Session, demo_id: int, current: Mapping[Any, Any], changes: dict, by: str) -> None:
    """Set label ``changes`` on the demo ``demo_id`` (``current``: at least those fields' values
    now) and add a LabelChange (by whom, each field before and after), for the fields whose value
    really changes; the caller commits both together. Two Core statements, run at once (the write
    lock is held from then until the commit: work out the changes first); the ORM's unit of work
    took longer than the rest of a label edit's reads and checks. A Demo the session holds keeps
    its old values."""
    changed = {key: [current[key], value] for key, value in changes.items() if current[key] != value}
    if changed:
        connection = session.connection()
        connection.execute(DEMO_UPDATE, {"demo_to_update": demo_id} | {k: v for k, (_, v) in changed.items()})
        connection.execute(LABEL_CHANGE_INSERT, {"demo_id": demo_id, "by": by, "changes": changed})


# One statement for every edit of a demo's columns: it sets those given with the id, by name
# (SQLAlchemy compiles it once for each set of them); building one per edit cost about as much
# as running it.
DEMO_UPDATE = update(Demo).where(Demo.id == bindparam("demo_to_update"))
LABEL_CHANGE_INSERT = insert(LabelChange)


LABEL_FIELDS = ("status", "arm", "task", "tags", "notes", "segments", "proposed_segments", "trim_start_s", "trim_end_s")


def label_etag(demo: Mapping[Any, Any]) -> str:
    """A strong HTTP entity tag of the labels of ``demo`` (its columns): it changes whenever an
    edit would."""
    labels = json.dumps([demo[f] for f in LABEL_FIELDS], sort_keys=True, default=str)
    return '"' + hashlib.sha256(labels.encode()).hexdigest()[:20] + '"'


def checked_label_changes(session: Session, demo: Mapping[Any, Any], changes: dict) -> dict:
    """``changes`` (a label edit's fields given, each of a valid form) checked against ``demo``
    (its columns): a new arm must fit its samples, segments must end within it, a trim
    ``[start_s, end_s]`` (``[]``: none) must lie inside it; returned with the trim as the two
    fields it sets. Invalid names what does not fit."""
    changes = dict(changes)
    duration_s = demo["duration_s"]
    if changes.get("arm") and changes["arm"] != demo["arm"]:
        try:
            validate_samples(changes["arm"], read_demo_samples(session, demo["id"]), "samples", demo["rate_hz"])
        except FormatError as error:
            raise Invalid(f"arm: the samples do not fit the {changes['arm']} arm ({error})") from None
    for field in ("segments", "proposed_segments"):
        for segment in changes.get(field) or []:
            if segment["end_s"] > duration_s + 1e-6:
                raise Invalid(f"{field}: {segment['name']!r} ends after the demo ({duration_s:.2f} s)")
    trim = changes.pop("trim", None)
    if trim is not None:
        if trim and (len(trim) != 2 or not trim[0] < trim[1] <= duration_s + 1e-6):
            raise Invalid(f"trim: [start_s, end_s] with start < end ≤ {duration_s:.2f} s, got {trim}")
        changes["trim_start_s"], changes["trim_end_s"] = (trim[0], trim[1]) if trim else (None, None)
    return changes


def edit_labels(session: Session, demo_id: int, changes: dict, if_match: str | None, by: Principal) -> dict[str, Any]:
    """Apply ``changes`` (``checked_label_changes``) to the demo's labels under its lock, kept in
    its history as made ``by``; with ``if_match``, only if nobody changed them since that entity
    tag was read (Stale otherwise), so an edit made elsewhere is never overwritten unseen. The
    demo is read after the lock. Returns its columns as edited."""
    lock_rows(session, Demo, [demo_id])
    demo = read_demo_row(session, demo_id)._mapping
    changes = checked_label_changes(session, demo, changes)
    check_may_label(by, demo_id, demo, changes)
    if if_match is not None and if_match != "*" and label_etag(demo) not in [t.strip() for t in if_match.split(",")]:
        raise Stale(f"demo {demo_id}'s labels changed since you loaded them (elsewhere); reload to see them")
    apply_labels(session, demo_id, demo, changes, by.name)
    edited = {**demo, **changes}
    # The content hash names the arm: the same samples on the other arm are another motion.
    if edited["arm"] != demo["arm"]:
        data = read_rows(session, DEMO_SAMPLES, {"id": demo_id}).one().data
        edited["content_sha256"] = content = demo_content_sha256(edited["arm"], edited["rate_hz"], data)
        session.connection().execute(DEMO_UPDATE, {"demo_to_update": demo_id, "content_sha256": content})
    session.commit()
    return edited


def motion_samples(demo: Demo | Row, samples: np.ndarray) -> np.ndarray:
    """Of ``demo``'s samples ``(T,5)``, those ``(T'',5)`` a template averages: inside the trim,
    without the holds before and after the motion; plotted beside a template, a demo shows this
    part on the same clock."""
    used = used_samples(demo, samples)
    first, last = motion_span(used, demo.rate_hz)
    return used[first : last + 1]


# For reading a demo without loading it into the session: the ORM's load of a Demo and then of
# its samples (the identity map, the instance state, the lazy load) took two and a half times as
# long as these two reads.
DEMO_ROW = select(*Demo.__table__.columns).where(Demo.id == bindparam("id"))
DEMO_SAMPLES = select(DemoSamples.data, DemoSamples.shape).where(DemoSamples.demo_id == bindparam("id"))


def read_demo_row(session: Session, demo_id: int) -> Row:
    """The demo's columns (not its samples), as a row: for reading only. NotFound if none."""
    row = read_rows(session, DEMO_ROW, {"id": demo_id}).first() if storable_id(demo_id) else None
    return row_or_raise(row, Demo, demo_id)


def read_demo_samples(session: Session, demo_id: int) -> np.ndarray:
    """The samples ``(T,5)`` of the demo ``demo_id`` (which exists)."""
    return decode_array(*read_rows(session, DEMO_SAMPLES, {"id": demo_id}).one())


def downsampled(samples: np.ndarray, max_points: int | None) -> np.ndarray:
    """At most ``max_points`` rows of ``samples`` ``(T,5)``, evenly spaced, first and last kept."""
    if max_points is None or len(samples) <= max_points:
        return samples
    return samples[np.unique(np.linspace(0, len(samples) - 1, max_points).round().astype(int))]


def score_suspicions(session: Session) -> dict:
    """Every non-rejected demo scored against its arm's others (``server.learning.outliers``); the
    scores and reasons stored on the demos. Returns how many were scored and flagged."""
    scored = flagged = 0
    for arm in ARMS:
        demos = session.scalars(usable_demos(arm)).all()
        if len(demos) < 3:
            continue
        arrays = [d.used for d in demos]
        targets = session.scalars(select(Target).where(Target.arm == arm)).all()
        if targets:
            grasp = nearest_targets(np.stack([a[-1] for a in arrays]), np.stack([t.array for t in targets]))
        else:
            grasp = np.zeros(len(demos), int)
        for demo, found in zip(demos, suspicions(arrays, [d.rate_hz for d in demos], grasp), strict=True):
            demo.suspicion, demo.suspicion_reasons = round(found.score, 2), found.reasons
            flagged += bool(found.reasons)
        scored += len(demos)
    session.commit()
    return {"scored": scored, "flagged": flagged}


def demos_of_target(session: Session, target: Target) -> list[Demo]:
    """The arm's non-rejected demos that grasp ``target``: those whose final posture is nearer its
    J_T than any other target's of the arm."""
    demos = session.scalars(usable_demos(target.arm)).all()
    return [
        d
        for d, grasped in zip(demos, grasped_targets(session, list(demos)), strict=True)
        if grasped is not None and grasped.id == target.id
    ]
