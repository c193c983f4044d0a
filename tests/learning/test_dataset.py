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
    template = average_template(data.demos, data.rate_hz).mean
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
    template = average_template(data.demos, data.rate_hz).mean
    with pytest.raises(ValueError, match="nothing left to train on"):
        training_set(data, template, "pixel", "augmented", np.arange(12), 10, np.random.default_rng(0))


def test_interpolated_targets_blend_neighbouring_training_grasps_only():
    from server.learning.dataset import with_interpolated_targets

    data = example_arm("left")
    held = np.array([4])
    widened = with_interpolated_targets(data, held, 3)
    added = np.arange(len(data.targets), len(widened.targets))
    assert len(added) > 0 and widened.demos is data.demos
    np.testing.assert_array_equal(widened.targets[: len(data.targets)], data.targets)
    marks = observation_features(widened.observations, "bench", data.camera)
    own_marks = np.stack([marks[widened.observation_target == k].mean(axis=0) for k in range(len(data.targets))])
    for k in added:
        blended = marks[widened.observation_target == k]
        assert np.ptp(blended, axis=0).max() < 1e-6  # every view of it sees the same blended mark
        # The blended mark lies on the segment between two training marks, never the held-out one's.
        d = np.linalg.norm(own_marks - blended[0], axis=1)
        assert d[held[0]] > 0.01
    assert with_interpolated_targets(data, held, 0) is data
