"""Target records: a new one is stored only when the user means it (not a second record of a
grasp already taught, not taking demos from another target unasked), and each camera sighting is
checked against where the target's other sightings put the mark, so a photo taken after the cube
moved is flagged rather than kept silently."""

from __future__ import annotations

import uuid
from dataclasses import dataclass

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from server.core.records import validate_joint_array, validate_observation
from server.core.roles import Principal, check_owner
from server.domain.errors import Conflict, Invalid, NotFound, get_or_raise
from server.jobs.data import newest_robot_model
from server.learning.dataset import nearest_targets
from server.robot import workbench as wb
from server.robot.camera import CameraModel, pixel_to_plane
from server.robot.kinematics import Arm, arm_fk
from server.robot.vision import decode_image, detect_mark
from storage.artifacts import ArtifactStore
from storage.models import Observation, RobotRun, Target, usable_demos


@dataclass
class Sighting:
    """One camera sighting of a target's mark as a client gives it: where the mark is in the image
    (0..1), the head angles, and the picture it was found in (PNG/JPEG bytes, if any)."""

    cx: float
    cy: float
    head_pitch: float
    head_yaw: float
    image: bytes | None = None
    detected: bool = False  # found in ``image`` by the detector, not typed in


def _observation(sighting: Sighting, where: str) -> Observation:
    """A validated observation row (FormatError names the problem)."""
    values = {"cx": sighting.cx, "cy": sighting.cy, "head_pitch": sighting.head_pitch, "head_yaw": sighting.head_yaw}
    record = validate_observation(values, where)
    return Observation(
        cx=record.cx, cy=record.cy, head_pitch=record.head_pitch, head_yaw=record.head_yaw, detected=sighting.detected
    )


def _store_image(artifacts: ArtifactStore, target: Target, observation: Observation, image: bytes) -> None:
    suffix = ".png" if image[:4] == b"\x89PNG" else ".jpg"
    observation.image = f"images/target{target.id}-{uuid.uuid4().hex}{suffix}"
    observation.image_sha256 = artifacts.write(observation.image, image)


def create_target(
    session: Session,
    artifacts: ArtifactStore,
    arm: str,
    joints,
    sightings: list[Sighting],
    notes: str = "",
    meta: dict | None = None,
    allow_duplicate: bool = False,
    *,
    by: str,
) -> Target:
    """A target record (``by``'s) stored with its sightings (and their pictures), all or nothing: J_T and
    every sighting validated first (FormatError), then refused where the user would not mean it
    (``refuse_unmeant_target``) unless ``allow_duplicate``. The API, the 3D view and the bridge
    (through the API) all make targets here."""
    target = Target(arm=arm, notes=notes, meta=meta or {}, created_by=by)
    target.array = validate_joint_array(arm, [joints], "joints")[0]  # type: ignore[arg-type]
    observations = [_observation(s, f"observations[{i}]") for i, s in enumerate(sightings)]
    if not allow_duplicate:
        refuse_unmeant_target(session, target)
    session.add(target)
    session.flush()  # its id names its pictures
    for observation, sighting in zip(observations, sightings, strict=True):
        if sighting.image is not None:
            _store_image(artifacts, target, observation, sighting.image)
        target.observations.append(observation)
    session.commit()
    return target


# A real robot's hand sits on the mark to within its calibration (about 17 mm through the URDF
# before calibrating, half a millimetre after): farther than this, the hand is not on the mark.
ROBOT_CAPTURE_TOLERANCE_M = 0.03


def mark_on_bench(cx: float, cy: float, head_pitch: float, head_yaw: float, session: Session) -> np.ndarray | None:
    """Where a sighting puts the mark ``(3,)`` (torso frame, on the cube-top plane) through the
    robot model in use (the newest calibration, else the URDF); None when the ray misses the plane."""
    robot, _ = newest_robot_model(session)
    points, valid = pixel_to_plane(CameraModel(), np.array([[cx, cy]]), head_pitch, head_yaw, wb.CUBE_TOP_Z, robot)
    return points[0] if valid[0] else None


def hand_point(session: Session, arm: Arm, joints: np.ndarray) -> np.ndarray:
    """The grasp point ``(3,)`` of ``joints`` ``(5,)`` through the robot model in use."""
    robot, _ = newest_robot_model(session)
    return arm_fk(arm, np.asarray(joints, float)[None], robot)[0][0]


def capture_target(
    session: Session,
    artifacts: ArtifactStore,
    arm: Arm,
    joints,
    head_pitch: float,
    head_yaw: float,
    image: bytes,
    allow_duplicate: bool = False,
    *,
    by: str,
) -> Target:
    """A target captured on a robot: its posture J_T, head angles and the mouth camera's picture.
    Invalid (nothing stored) when the picture is unreadable, shows no mark, or the hand's grasp
    point is farther than ROBOT_CAPTURE_TOLERANCE_M from the mark it shows; then ``create_target``."""
    q = validate_joint_array(arm, [joints], "joints")[0]
    try:
        found = detect_mark(decode_image(image))
    except ValueError as error:
        raise Invalid(f"image: {error}") from None
    if not found.found:
        raise Invalid(f"the mouth camera does not see the mark: {found.reason}; turn the head towards the cube")
    cx, cy = found.centre()
    mark = mark_on_bench(cx, cy, head_pitch, head_yaw, session)
    if mark is None:
        raise Invalid("the mark the camera sees is above the horizon for these head angles: check the head sensors")
    miss = float(np.linalg.norm(hand_point(session, arm, q) - mark))
    if miss > ROBOT_CAPTURE_TOLERANCE_M:
        raise Invalid(
            f"the {arm} hand's grasp point is {1000 * miss:.0f} mm from the mark the camera sees (at most "
            f"{1000 * ROBOT_CAPTURE_TOLERANCE_M:.0f} mm): put the hand on the cube"
        )
    sighting = Sighting(cx, cy, head_pitch, head_yaw, image=image, detected=True)
    return create_target(
        session, artifacts, arm, q, [sighting], "captured on the robot", allow_duplicate=allow_duplicate, by=by
    )


def target_from_correction(session: Session, run: RobotRun, joints: np.ndarray, demo_id: int, by: str) -> str:
    """The end of a correction is a taught target: the teacher's hand put the grasp point on the
    mark the run saw (before the plan and after the motion; the cube has not moved since). Added,
    not committed, when the run saw the mark and the hand ended within ROBOT_CAPTURE_TOLERANCE_M
    of it; what became of it, in words (for the demo's notes)."""
    rows = [row for row in (run.seen_after, run.seen_before) if row is not None]
    if not rows:
        return "no target from it: the run saw no mark"
    cx, cy, pitch, yaw = rows[0]
    mark = mark_on_bench(cx, cy, pitch, yaw, session)
    if mark is None:
        return "no target from it: the mark the run saw is above the horizon"
    miss = float(np.linalg.norm(hand_point(session, run.arm, joints) - mark))  # type: ignore[arg-type]
    if miss > ROBOT_CAPTURE_TOLERANCE_M:
        return f"no target from it: the hand ended {1000 * miss:.0f} mm from the mark the run saw"
    target = Target(
        arm=run.arm,
        notes=f"the end of demo {demo_id}, correcting robot run {run.id}",
        meta={"correction_of": run.id, "demo_id": demo_id},
        created_by=by,
    )
    target.array = np.asarray(joints, np.float32)
    target.observations = [Observation(cx=r[0], cy=r[1], head_pitch=r[2], head_yaw=r[3], detected=True) for r in rows]
    session.add(target)
    session.flush()
    return f"its end is target {target.id}"


def add_sighting(
    session: Session, artifacts: ArtifactStore, target_id: int, sighting: Sighting, by: Principal
) -> Observation:
    """Another sighting of a stored target (with its picture, if any): its teacher's, or a reviewer's."""
    target = get_or_raise(session, Target, target_id)
    check_owner(by, target.created_by, f"target {target_id}")
    observation = _observation(sighting, "observation")
    if sighting.image is not None:
        _store_image(artifacts, target, observation, sighting.image)
    target.observations.append(observation)
    session.commit()
    return observation


def delete_target(session: Session, artifacts: ArtifactStore, target_id: int) -> None:
    """The target, its sightings and their pictures."""
    target = get_or_raise(session, Target, target_id)
    images = [o.image for o in target.observations if o.image]
    session.delete(target)
    session.commit()
    for image in images:
        artifacts.remove(image)


def observation_of(session: Session, target_id: int, observation_id: int) -> Observation:
    """The sighting ``observation_id`` of target ``target_id``; NotFound when either is unknown or
    the sighting is another target's."""
    observation = get_or_raise(session, Observation, observation_id)
    if observation.target_id != target_id:
        raise NotFound(f"target {target_id} has no observation {observation_id}")
    return observation


def delete_sighting(session: Session, artifacts: ArtifactStore, target_id: int, observation_id: int) -> None:
    observation = observation_of(session, target_id, observation_id)
    image = observation.image
    session.delete(observation)
    session.commit()
    if image:
        artifacts.remove(image)


INCONSISTENT_MM = 20.0  # well past detection noise (a few mm), well under the gap between placements (5 cm)


def refuse_unmeant_target(session: Session, target: Target) -> None:
    """Conflict when storing ``target`` (not yet added) would not be what the user means: a target
    of its arm already grasps within INCONSISTENT_MM of the same point, or demos now counted as
    another target's would count as this one's (templates and odd-demo scores would change). A
    caller stores it anyway only when told to (the user has seen the reason and means it)."""
    reasons = _what_it_would_change(session, target)
    if reasons:
        raise Conflict(
            f"{'; '.join(reasons)}. Nothing was stored: add the sighting to that target instead, "
            "or make this one anyway",
            code="duplicate_target",
        )


def _what_it_would_change(session: Session, candidate: Target) -> list[str]:
    reasons = []
    taught = list(session.scalars(select(Target).where(Target.arm == candidate.arm).order_by(Target.id)))
    if taught:
        points = arm_fk(candidate.arm, np.stack([candidate.array, *[t.array for t in taught]]))[0]  # type: ignore[arg-type]
        gaps_mm = 1000 * np.linalg.norm(points[1:] - points[0], axis=1)
        nearest = int(np.argmin(gaps_mm))
        if gaps_mm[nearest] <= INCONSISTENT_MM:
            reasons.append(
                f"target {taught[nearest].id} of the {candidate.arm} arm already grasps here "
                f"(its grasp point {gaps_mm[nearest]:.0f} mm from this one)"
            )
    demos = list(session.scalars(usable_demos(candidate.arm)))
    moved: dict[int, list[int]] = {}
    if demos and taught:
        ends = np.stack([d.used[-1] for d in demos])  # each demo decoded once, for both questions
        joints = np.stack([t.array for t in taught])
        before = nearest_targets(ends, joints)
        after = nearest_targets(ends, np.vstack([joints, candidate.array[None]]))
        for demo, was, now in zip(demos, before, after, strict=True):
            if now == len(taught):  # the candidate would be its nearest
                moved.setdefault(taught[was].id, []).append(demo.id)
    for target_id, demo_ids in moved.items():
        reasons.append(f"it would take demos {_ids(demo_ids)} from target {target_id}")
    return reasons


def _ids(ids: list[int]) -> str:
    return ", ".join(map(str, ids[:10])) + (f" and {len(ids) - 10} more" if len(ids) > 10 else "")


def sighting_offsets_mm(observations: list[Observation]) -> list[float | None]:
    """For each sighting, the distance (mm) on the cube's top plane between the point its pixel and
    head angles see and the median of the point the others see; None where there are no others to
    compare with or a ray misses the bench. The mouth camera's model is the URDF's."""
    if len(observations) < 2:
        return [None] * len(observations)
    rows = np.array([o.row for o in observations], float)
    points, valid = pixel_to_plane(CameraModel(), rows[:, :2], rows[:, 2], rows[:, 3], wb.CUBE_TOP_Z)
    offsets: list[float | None] = []
    for i in range(len(observations)):
        others = valid.copy()
        others[i] = False
        if not valid[i] or not others.any():
            offsets.append(None)
            continue
        centre = np.median(points[others, :2], axis=0)
        offsets.append(round(float(1000 * np.linalg.norm(points[i, :2] - centre)), 1))
    return offsets


def sighting_warning(offset_mm: float | None) -> str | None:
    if offset_mm is None or offset_mm <= INCONSISTENT_MM:
        return None
    return (
        f"this sighting puts the mark {offset_mm:.0f} mm from where the target's other sightings put it: "
        "was the cube moved, or is it another target's photo?"
    )
