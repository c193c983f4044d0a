import numpy as np

from server.robot import workbench as wb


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
