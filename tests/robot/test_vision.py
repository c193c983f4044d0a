import cv2
import numpy as np
import pytest

from server.robot import workbench as wb
from server.robot.camera import CameraModel, project
from server.robot.vision import decode_image, detect_mark
from server.sim.demonstrator import sample_head_angles
from server.sim.scene import AWAY


@pytest.mark.parametrize("resolution", [(320, 240), (640, 480)])
def test_detection_on_renders_is_within_one_pixel(scene, resolution):
    model = CameraModel(*resolution)
    scene.rest_arms()
    rng = np.random.default_rng(3)
    for placement in range(0, 24, 3):
        xy = wb.PLACEMENTS[placement]
        scene.place_cube(xy)
        for _ in range(2):
            pitch, yaw = sample_head_angles(rng, xy, model)
            found = detect_mark(scene.render_camera(pitch, yaw, model))
            expected, _ = project(model, wb.mark_centre(xy)[None], pitch, yaw)
            assert found.found, found.reason
            error_px = np.abs((np.array([found.cx, found.cy]) - expected[0]) * [model.width, model.height])
            assert error_px.max() < 1.0, (placement, pitch, yaw, error_px)


def test_renders_are_deterministic(scene):
    scene.place_cube_at(5)
    assert np.array_equal(scene.render_camera(0.2, -0.3), scene.render_camera(0.2, -0.3))


def test_no_cube_gives_no_mark_with_a_reason(scene):
    scene.place_cube(AWAY)
    scene.rest_arms()
    found = detect_mark(scene.render_camera(0.2, 0.0))
    assert not found.found and found.cx is None and "no red" in found.reason


def _photo(mark_centre: tuple[int, int], quality: int = 85) -> np.ndarray:
    """A photo-like image: dark textured bench, a lit beige block, a slightly uneven red mark."""
    rng = np.random.default_rng(1)
    image = np.clip(rng.normal(28, 8, (480, 640, 3)), 0, 255).astype(np.uint8)
    u, v = mark_centre
    cv2.rectangle(image, (u - 40, v - 35), (u + 40, v + 45), (200, 185, 150), -1)
    cv2.ellipse(image, (u, v), (18, 14), 10, 0, 360, (205, 25, 30), -1)
    cv2.circle(image, (u - 5, v - 4), 3, (235, 120, 120), -1)  # a glare spot
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality])
    assert ok
    return decode_image(jpeg.tobytes())


def test_detection_on_a_photo():
    found = detect_mark(_photo((400, 150)))
    assert found.found
    assert abs(found.cx * 640 - 400.5) < 1.5 and abs(found.cy * 480 - 150.5) < 1.5


def test_a_tiny_speck_is_not_a_mark():
    image = np.full((240, 320, 3), 20, np.uint8)
    image[100:102, 100:102] = (220, 20, 20)
    found = detect_mark(image)
    assert not found.found


def test_undecodable_bytes_are_refused():
    with pytest.raises(ValueError, match="PNG or JPEG"):
        decode_image(b"not an image")
