import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from server.robot import workbench as wb
from server.robot.camera import CameraModel, camera_pose, pixel_to_plane, project


def test_intrinsics_match_the_spec_sheet():
    small, large = CameraModel(), CameraModel(640, 480)
    assert abs(small.horizontal_fov_deg - 56.3) < 0.1
    assert abs(large.focal_px - 598) < 1.0  # PEPPER.md: fx ≈ fy ≈ 598 px at 640×480
    assert abs(large.focal_px - 2 * small.focal_px) < 1e-9


def test_camera_follows_the_head():
    _, level = camera_pose(0.0, 0.0)
    _, down = camera_pose(0.4, 0.0)
    _, left = camera_pose(0.0, 0.5)
    # The optical axis (z) points 40° below horizontal at zero pitch, lower when pitched down.
    assert np.isclose(np.degrees(np.arcsin(-level[0, 2, 2])), 40.0, atol=1e-6)
    assert down[0, 2, 2] < level[0, 2, 2]
    assert left[0, 1, 2] > 0  # yawing left turns the view toward +y


@settings(max_examples=100, deadline=None)
@given(
    u=st.floats(0.02, 0.98),
    v=st.floats(0.3, 0.98),
    pitch=st.floats(-0.1, 0.6),
    yaw=st.floats(-1.0, 1.0),
)
def test_pixel_to_plane_inverts_project(u, v, pitch, yaw):
    model = CameraModel()
    points, valid = pixel_to_plane(model, np.array([[u, v]]), pitch, yaw, wb.CUBE_TOP_Z)
    if valid[0]:
        assert np.isclose(points[0, 2], wb.CUBE_TOP_Z)
        uv, depth = project(model, points, pitch, yaw)
        assert depth[0] > 0
        np.testing.assert_allclose(uv[0], [u, v], atol=1e-9)


def test_project_vectorises_over_head_angles():
    model = CameraModel()
    points = np.tile(wb.mark_centre(wb.PLACEMENTS[8]), (3, 1))
    pitch, yaw = np.array([0.1, 0.2, 0.3]), np.array([0.3, 0.3, 0.3])
    batched, _ = project(model, points, pitch, yaw)
    for i in range(3):
        single, _ = project(model, points[i : i + 1], pitch[i], yaw[i])
        np.testing.assert_allclose(batched[i], single[0])


def test_pixel_to_plane_takes_one_head_posture_or_one_per_pixel_and_meets_the_plane_only_ahead():
    model = CameraModel()
    # the top row of the image with the head up looks above the horizon; the bottom row, at the bench
    uv = np.array([[0.5, 0.95], [0.2, 0.9], [0.5, 0.0]])
    shared, shared_valid = pixel_to_plane(model, uv, -0.6, 0.1, wb.CUBE_TOP_Z)
    each, each_valid = pixel_to_plane(model, uv, np.full(3, -0.6), np.full(3, 0.1), wb.CUBE_TOP_Z)
    np.testing.assert_array_equal(shared_valid, [True, True, False])
    np.testing.assert_array_equal(each_valid, shared_valid)
    np.testing.assert_allclose(each, shared, equal_nan=True)
    assert np.isnan(shared[2]).all() and np.allclose(shared[:2, 2], wb.CUBE_TOP_Z)
    with pytest.raises(ValueError, match="3 pixels for 2 head postures"):
        pixel_to_plane(model, uv, np.array([0.1, 0.2]), 0.0, wb.CUBE_TOP_Z)
    with pytest.raises(ValueError, match=r"pixels of shape \(3, 1\)"):
        pixel_to_plane(model, uv[:, :1], -0.6, 0.1, wb.CUBE_TOP_Z)
