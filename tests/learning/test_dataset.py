import numpy as np
import pytest

from server.learning.dataset import observation_features, target_folds, training_set
from server.learning.template import average_template
from server.robot import workbench as wb
from tests.learning.factories import example_arm


def test_target_folds_hold_every_target_out_exactly_once():
    folds = target_folds(12, 0.1, np.random.default_rng(0))
    assert len(folds) == 10 and {len(f) for f in folds} == {1, 2}
    assert sorted(np.concatenate(folds).tolist()) == list(range(12))


def test_the_bench_point_of_an_observation_is_where_the_mark_is():
    data = example_arm("left")
    points = observation_features(data.observations, "bench", data.camera)
    # Each target's observations see the same mark from different head angles.
    ends, _ = np.split(points, [2], axis=1)
    for k in range(len(data.targets)):
        mine = ends[data.observation_target == k]
        assert np.ptp(mine, axis=0).max() < 0.004
    assert np.all((points[:, 0] > 0.15) & (points[:, 0] < 0.3)) and np.all(points[:, 1] > 0)
    assert observation_features(data.observations, "pixel", data.camera).shape == (len(data.observations), 4)


def test_bench_points_match_the_placement_grid():
    data = example_arm("right")
    points = observation_features(data.observations, "bench", data.camera)
    nearest = np.linalg.norm(points[:, None] - wb.PLACEMENTS[None], axis=2).min(axis=1)
    assert nearest.max() < 0.003


@pytest.mark.parametrize("source", ["augmented", "original"])
def test_training_sets_leave_the_held_out_targets_out(source):
    data = example_arm("left")
    template = average_template(data.demos, data.rates_hz).mean
    held = np.array([3, 7])
    rows = training_set(data, template, "pixel", source, held, 10, np.random.default_rng(0))
    assert not np.isin(rows.target_index, held).any()
    assert rows.inputs.shape[1] == 9 and rows.trajectories.shape[1:] == (25, 5)
    np.testing.assert_allclose(rows.trajectories[:, 0], rows.inputs[:, 4:], atol=1e-6)
    if source == "original":
        # 4 demos × 5 observations for each of the 10 training targets
        assert len(rows.inputs) == 10 * 4 * 5
        np.testing.assert_allclose(rows.trajectories[:, -1], data.targets[rows.target_index], atol=0.01)
    else:
        np.testing.assert_allclose(rows.trajectories[:, -1], data.targets[rows.target_index], atol=1e-6)


def test_every_target_held_out_is_an_error():
    data = example_arm("left")
    template = average_template(data.demos, data.rates_hz).mean
    with pytest.raises(ValueError, match="nothing left to train on"):
        training_set(data, template, "pixel", "augmented", np.arange(12), 10, np.random.default_rng(0))


def test_synthesised_grasps_fill_the_training_hull_in_the_taught_style():
    from server.learning.dataset import grasp_offsets, target_marks, with_synthesised_targets
    from server.robot.kinematics import arm_fk

    data = example_arm("left")
    held = np.array([4])
    widened = with_synthesised_targets(data, held, 0.02)
    added = np.arange(len(data.targets), len(widened.targets))
    assert len(added) > 10 and widened.demos is data.demos
    np.testing.assert_array_equal(widened.targets[: len(data.targets)], data.targets)
    marks = target_marks(widened)
    training = np.setdiff1d(np.arange(len(data.targets)), held)
    offset = np.median(grasp_offsets("left", data.targets[training], marks[training]), axis=0)
    # Each new J_T puts the grasp point on its mark (plus the teacher's offset), every view of the
    # new mark agrees, and the hand is held as the taught grasps nearby hold it.
    reached, poses = arm_fk("left", widened.targets[added])
    assert np.linalg.norm(reached - marks[added] - offset, axis=1).max() < 0.003
    _, taught_poses = arm_fk("left", data.targets[training])
    nearest = np.linalg.norm(marks[added, None, :2] - marks[None, training, :2], axis=2).argmin(axis=1)
    approach_gap = np.arccos(np.clip((poses[:, :3, 0] * taught_poses[nearest, :3, 0]).sum(axis=1), -1, 1))
    assert approach_gap.max() < 0.45
    lo, hi = marks[training, :2].min(axis=0), marks[training, :2].max(axis=0)
    assert np.all((marks[added, :2] >= lo - 1e-6) & (marks[added, :2] <= hi + 1e-6))
    assert with_synthesised_targets(data, held, 0.0) is data


def test_local_templates_come_from_each_grasp_s_own_demos_and_clear_the_bench(scene):
    from server.learning.dataset import local_templates
    from server.learning.safety import timed
    from server.learning.template import average_template
    from server.learning.transform import transform_to_endpoints
    from server.sim.demonstrator import BENCH_CLEARANCE_M, varied_rest

    data = example_arm("left")
    templates = local_templates(data)
    assert templates.shape == (len(data.targets), 25, 5)
    owners = data.demo_target()
    mine = [d for d, o in zip(data.demos, owners, strict=True) if o == 3]
    np.testing.assert_allclose(templates[3], average_template(mine, 50.0).mean)
    # Re-targeted to its own grasp from a varied start, no grasp's template dips below the bench
    # by more than the demos' own margin allows (the one shared template does, at the inner columns).
    rng = np.random.default_rng(0)
    for k, target in enumerate(data.targets):
        path = transform_to_endpoints(templates[k], varied_rest(rng, "left"), target)
        assert scene.bench_clearance("left", timed(path, 2.5, 50.0)) > BENCH_CLEARANCE_M / 4, k
