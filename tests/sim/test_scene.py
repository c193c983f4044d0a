import numpy as np

from server.robot import workbench as wb
from server.robot.camera import CameraModel, project
from server.robot.kinematics import arm_fk, rest_posture
from server.robot.robot_model import RobotModel
from server.robot.vision import detect_mark
from server.sim.demonstrator import sample_head_angles, solve_grasp_postures
from server.sim.scene import Scene


def test_executing_to_a_grasp_posture_reaches_the_cube(scene, grasp_postures):
    placement = 8
    scene.place_cube_at(placement)
    arm = wb.arm_for_side(wb.PLACEMENTS[placement][1])
    target = grasp_postures[arm][placement]
    start = target + np.array([-0.3, 0.3, 0.0, 0.2, 0.0])
    trajectory = start + (target - start) * np.linspace(0, 1, 25)[:, None] ** 2
    result = scene.execute(arm, trajectory, rate_hz=10)
    assert result.distance_to_target < 0.005
    assert not result.hit_bench


def test_pressing_the_hand_down_into_the_bench_is_reported(scene, grasp_postures):
    scene.place_cube_at(3)
    above = grasp_postures["right"][3]
    pressed = above + np.array([0.5, 0.0, 0.0, 0.0, 0.0])  # shoulder pitch lowers the arm
    result = scene.execute("right", np.linspace(above, pressed, 20), rate_hz=20)
    assert result.hit_bench
    assert any(c.startswith(("RForeArm", "r_wrist")) for c in result.contacts)
    assert result.grasp_point[2] > wb.BENCH_TOP_Z - 0.01  # the bench stopped the hand


def test_a_scene_of_a_robot_with_errors_reports_angles_as_its_encoders_and_renders_through_its_camera():
    truth = RobotModel.random(5)
    with Scene(truth) as scene:
        reported = rest_posture("left") + 0.1
        scene.set_arm("left", reported)
        assert np.allclose(scene._read_arm("left"), reported)
        xy = wb.PLACEMENTS[20]
        scene.place_cube(xy)
        camera = CameraModel()
        pitch, yaw = sample_head_angles(np.random.default_rng(0), xy, camera, truth)
        found = detect_mark(scene.render_camera(pitch, yaw))
        uv_truth, _ = project(camera, wb.mark_centre(xy)[None], pitch, yaw, truth)
        uv_urdf, _ = project(camera, wb.mark_centre(xy)[None], pitch, yaw)
        pixels = np.array([camera.width, camera.height])
        seen = np.array([found.cx, found.cy])
        assert np.linalg.norm((seen - uv_truth[0]) * pixels) < 1.0
        assert np.linalg.norm((seen - uv_urdf[0]) * pixels) > 3.0
        # Executing a posture: the grasp point is where that robot's arm puts it, not the URDF's.
        target = solve_grasp_postures("left", [20], truth)[20]
        start = target + np.array([-0.3, 0.3, 0.0, -0.2, 0.0])
        result = scene.execute("left", start + (target - start) * np.linspace(0, 1, 25)[:, None] ** 2, rate_hz=10)
        assert result.distance_to_target < 0.003
        assert np.linalg.norm(arm_fk("left", target[None])[0][0] - wb.mark_centre(xy)) > 0.003
