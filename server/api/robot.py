"""The simulated robot: its kinematic facts, mouth-camera renders, and red-mark detection."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, HTTPException, Query, Response, UploadFile
from pydantic import BaseModel

from server.api.deps import ERRORS, SceneDep, SessionRoute, SettingsDep, ViewerDep, read_upload
from server.robot import workbench as wb
from server.robot.camera import RESOLUTIONS, CameraModel
from server.robot.kinematics import ARMS, arm_joint_names, arm_limits, head_limits
from server.robot.vision import MarkDetection, decode_image, detect_mark, encode_png

HEAD_LOWER, HEAD_UPPER = (tuple(float(v) for v in bound) for bound in head_limits())

router = APIRouter(prefix="/api/robot", tags=["robot"], responses=ERRORS, route_class=SessionRoute)


class ArmPublic(BaseModel):
    joints: list[str]
    lower: list[float]
    upper: list[float]


class RobotPublic(BaseModel):
    arms: dict[str, ArmPublic]
    head: ArmPublic
    placements: list[list[float]]
    bench_top_z: float
    cube_size: float
    camera: dict[str, float]


class MarkPublic(BaseModel):
    found: bool
    cx: float | None
    cy: float | None
    area_px: int
    reason: str


@router.get("", response_model=RobotPublic)
def robot_facts() -> RobotPublic:
    arms = {}
    for arm in ARMS:
        lower, upper = arm_limits(arm)
        arms[arm] = ArmPublic(joints=arm_joint_names(arm), lower=lower.tolist(), upper=upper.tolist())
    head_lo, head_hi = head_limits()
    model = CameraModel()
    return RobotPublic(
        arms=arms,
        head=ArmPublic(joints=["HeadPitch", "HeadYaw"], lower=head_lo.tolist(), upper=head_hi.tolist()),
        placements=wb.PLACEMENTS.tolist(),
        bench_top_z=wb.BENCH_TOP_Z,
        cube_size=wb.CUBE_SIZE,
        camera={"width": model.width, "height": model.height, "focal_px": model.focal_px},
    )


@router.get("/camera.png", responses={200: {"content": {"image/png": {}}}})
def render_camera(
    scene: SceneDep,
    head_pitch: Annotated[float, Query(ge=HEAD_LOWER[0], le=HEAD_UPPER[0])] = 0.2,
    head_yaw: Annotated[float, Query(ge=HEAD_LOWER[1], le=HEAD_UPPER[1])] = 0.0,
    placement: Annotated[int | None, Query(ge=0, lt=len(wb.PLACEMENTS))] = None,
    resolution: Annotated[str, Query(pattern="^(320x240|640x480)$")] = "320x240",
) -> Response:
    """The mouth camera's image with the cube at a placement (or no cube), as PNG."""
    scene.rest_arms()
    if placement is None:
        scene.remove_cube()
    else:
        scene.place_cube_at(placement)
    image = scene.render_camera(head_pitch, head_yaw, CameraModel(*RESOLUTIONS[resolution]))
    return Response(encode_png(image), media_type="image/png")


@router.post("/detect", response_model=MarkPublic)
def detect(image: UploadFile, settings: SettingsDep, _: ViewerDep, missing_ok: bool = False) -> MarkPublic:
    """Detect the red mark in an uploaded PNG/JPEG; 422 with the reason if there is none, or
    (``missing_ok``, for live previews where no mark is an ordinary answer) 200 with
    ``found: false`` and the reason. An unreadable image is 422 either way."""
    data = read_upload(image, settings, "image")
    if missing_ok:
        return MarkPublic(**decoded_detection(data).__dict__)
    return MarkPublic(**mark_in_image(data).__dict__)


def decoded_detection(data: bytes) -> MarkDetection:
    """Detection in PNG/JPEG bytes, found or not; 422 if they are not a readable image."""
    try:
        return detect_mark(decode_image(data))
    except ValueError as exc:
        raise HTTPException(422, f"image: {exc}") from None


def mark_in_image(data: bytes) -> MarkDetection:
    """The mark detected in PNG/JPEG bytes; 422 naming the reason if unreadable or not found."""
    found = decoded_detection(data)
    if not found.found:
        raise HTTPException(422, f"image: no mark ({found.reason})")
    return found
