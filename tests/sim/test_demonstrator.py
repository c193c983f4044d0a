import numpy as np
import pytest

from server.robot import workbench as wb
from server.robot.camera import CameraModel
from server.robot.kinematics import ARMS, arm_limits
from server.sim.demonstrator import BENCH_CLEARANCE_M, DEMO_RATE_HZ, kinesthetic_demo, observe, varied_rest
from tests.conftest import side_placements


@pytest.mark.parametrize("arm", ARMS)
def test_demos_are_human_like_and_end_at_the_grasp(arm, grasp_postures, scene):
    rng = np.random.default_rng(11)
    lower, upper = arm_limits(arm)
    durations = []
    for placement in side_placements(arm)[::3]:
        target = grasp_postures[arm][placement]
        demo = kinesthetic_demo(rng, arm, varied_rest(rng, arm), target, scene)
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
        # A careful teacher's demo: every arm link at least 1 cm above the bench throughout.
        assert scene.bench_clearance(arm, demo) >= BENCH_CLEARANCE_M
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


def test_every_bundled_demo_and_grasp_clears_the_bench_by_a_centimetre(scene):
    """The example data as a careful teacher gives it: executed pose by pose in pybullet, no arm
    link comes within 1 cm of the bench, at the grasps (the inner columns too) or on the way."""
    from server.core.records import load_data_dir
    from server.sim.example_data import BUNDLED_EXAMPLE_DIR

    data = load_data_dir(BUNDLED_EXAMPLE_DIR)
    for demo in data.demos:
        assert scene.bench_clearance(demo.arm, demo.samples) >= BENCH_CLEARANCE_M, demo.meta
    for target in data.targets:
        assert scene.bench_clearance(target.arm, target.joints[None]) >= BENCH_CLEARANCE_M, target.meta
