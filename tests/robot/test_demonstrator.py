import numpy as np
import pytest

from server.robot import workbench as wb
from server.robot.camera import CameraModel
from server.robot.demonstrator import DEMO_RATE_HZ, kinesthetic_demo, observe, varied_rest
from server.robot.kinematics import ARMS, arm_fk, arm_limits
from tests.conftest import side_placements


@pytest.mark.parametrize("arm", ARMS)
def test_demos_are_human_like_and_end_at_the_grasp(arm, grasp_postures):
    rng = np.random.default_rng(11)
    lower, upper = arm_limits(arm)
    durations = []
    for placement in side_placements(arm)[::3]:
        target = grasp_postures[arm][placement]
        demo = kinesthetic_demo(rng, arm, varied_rest(rng, arm), target)
        assert demo.shape[1] == 5 and np.all(demo >= lower) and np.all(demo <= upper)
        np.testing.assert_allclose(demo[-1], target, atol=0.01)
        durations.append(len(demo) / DEMO_RATE_HZ)
        # Bell-shaped speed: slow at both ends, its peak well inside the motion.
        kernel = np.ones(9) / 9
        speed = np.convolve(np.linalg.norm(np.diff(demo, axis=0), axis=1) * DEMO_RATE_HZ, kernel, mode="same")
        moving = np.flatnonzero(speed > 0.1 * speed.max())
        peak = np.argmax(speed)
        assert moving[0] + 0.15 * len(moving) < peak < moving[-1] - 0.15 * len(moving)
        assert speed[:5].max() < 0.1 * speed.max() and speed[-5:].max() < 0.1 * speed.max()
        # Smooth: no sample-to-sample jumps beyond what noise and speed explain.
        assert np.abs(np.diff(demo, axis=0)).max() < 0.1
        # The hand is lifted above the bench before it gets over it.
        positions, _ = arm_fk(arm, demo)
        over_bench = (positions[:, 0] > wb.BENCH_X_RANGE[0] + 0.01) & (np.abs(positions[:, 1]) < wb.BENCH_Y_RANGE[1])
        assert positions[over_bench, 2].min() > wb.BENCH_TOP_Z
    assert np.ptp(durations) > 0.3  # timing varies demo to demo
    assert min(durations) >= 2.0 and max(durations) <= 4.8  # 2-4 s of motion plus short holds


def test_grasp_postures_vary_smoothly_over_the_bench(grasp_postures):
    for arm in ARMS:
        for p, q in grasp_postures[arm].items():
            for r, q_other in grasp_postures[arm].items():
                if np.isclose(np.linalg.norm(wb.PLACEMENTS[p] - wb.PLACEMENTS[r]), wb.GRID_SPACING):
                    assert np.abs(q - q_other).max() < 0.4, (arm, p, r)


def test_observations_see_the_mark(scene):
    scene.rest_arms()
    observations = observe(scene, np.random.default_rng(0), wb.PLACEMENTS[20], 3, CameraModel())
    assert len(observations) == 3
    for obs in observations:
        assert 0 < obs.cx < 1 and 0 < obs.cy < 1 and obs.image.shape == (240, 320, 3)
    assert len({round(o.head_yaw, 4) for o in observations}) == 3
