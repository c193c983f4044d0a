import numpy as np

from server.core.records import load_data_dir
from server.learning.hand_selector import ARM_LABEL, decision_grid, fit_hand_selector
from server.sim.example_data import BUNDLED_EXAMPLE_DIR


def example_features(with_placements: bool = False):
    data = load_data_dir(BUNDLED_EXAMPLE_DIR)
    rows = [
        (o.cx, o.cy, o.head_pitch, o.head_yaw, ARM_LABEL[t.arm], k)
        for k, t in enumerate(data.targets)
        for o in t.observations
    ]
    array = np.array(rows)
    if with_placements:
        return array[:, :4], array[:, 4].astype(int), array[:, 5].astype(int)
    return array[:, :4], array[:, 4].astype(int)


def test_grid_search_fills_the_whole_table_and_separates_the_arms():
    features, labels = example_features()
    selector = fit_hand_selector(features, labels, "pixel", c_values=(1.0, 100.0), gamma_values=(0.01, 0.1, 1.0))
    assert selector.cv_accuracy.shape == (2, 3)
    assert np.all((selector.cv_accuracy > 0) & (selector.cv_accuracy <= 1))
    assert selector.best_accuracy == selector.cv_accuracy.max()
    assert selector.best_accuracy >= 0.97
    assert np.mean(selector.predict(features) == labels) >= 0.97


def test_decision_grid_over_cx_and_head_pitch():
    features, labels = example_features()
    selector = fit_hand_selector(features, labels, "pixel", c_values=(100.0,), gamma_values=(0.1,))
    fixed = features.mean(axis=0)
    xs, ys, values = decision_grid(selector, 0, 2, (0.0, 1.0), (-0.1, 0.45), fixed, resolution=30)
    assert values.shape == (30, 30) and xs.shape == ys.shape == (30,)
    np.testing.assert_allclose(values[3, 7], selector.decision_function([[xs[7], fixed[1], ys[3], fixed[3]]])[0])


def test_the_arrays_decide_as_scikit_learn_does_and_survive_their_file(tmp_path):
    """The selector keeps the fitted SVM as arrays (its file needs no pickle): its decision
    function is the SVC pipeline's, and the file rebuilds the same selector."""
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import StandardScaler
    from sklearn.svm import SVC

    from server.learning.checkpoint import load_hand_selector, save_hand_selector

    features, labels = example_features()
    selector = fit_hand_selector(features, labels, "pixel", c_values=(10.0,), gamma_values=(1.0,))
    reference = make_pipeline(StandardScaler(), SVC(kernel="rbf", C=10.0, gamma=1.0)).fit(features, labels)
    rng = np.random.default_rng(0)
    probes = features[rng.integers(len(features), size=200)] + rng.normal(0, 0.05, (200, 4))
    np.testing.assert_allclose(selector.decision_function(probes), reference.decision_function(probes), atol=1e-9)
    assert (selector.predict(probes) == reference.predict(probes)).all()
    save_hand_selector(tmp_path / "hand-selector.npz", selector, {"seed": 0})
    loaded, meta = load_hand_selector(tmp_path / "hand-selector.npz")
    assert meta == {"seed": 0} and loaded.summary() == selector.summary()
    np.testing.assert_array_equal(loaded.decision_function(probes), selector.decision_function(probes))


def test_the_bench_selector_learns_where_the_mark_is_and_says_what_its_targets_do_not_cover(tmp_path):
    """On bench inputs the selector sees through the camera model: it is measured on head angles
    and placements it was not fitted on, names an arm's uncovered bench, and keeps all of it in its
    file."""
    from server.learning.checkpoint import load_hand_selector, save_hand_selector
    from server.robot.camera import CameraModel, project

    observations, labels, placements = example_features(with_placements=True)
    selector = fit_hand_selector(observations, labels, "bench", folds=5, placements=placements)
    assert selector.inputs == "bench" and selector.features(observations).shape == (len(labels), 2)
    assert selector.new_views_accuracy is not None and selector.new_views_accuracy >= 0.97
    assert selector.new_placements_accuracy is not None and selector.new_placements_accuracy >= 0.95
    assert len(selector.taught) == len(set(placements.tolist()))
    assert np.mean(selector.predict(observations) == labels) >= 0.99

    def seen(x: float, y: float) -> np.ndarray:
        uv, _ = project(CameraModel(), np.array([[x, y, 0.0]]) + [0, 0, _CUBE_TOP], 0.3, 0.0)
        return np.array([[*uv[0], 0.3, 0.0]])

    left_taught = selector.taught[selector.taught[:, 2] == ARM_LABEL["left"]]
    on_a_target = seen(*left_taught[0, :2])
    assert selector.uncovered(on_a_target, ARM_LABEL["left"]) is None
    far_left = seen(left_taught[:, 0].mean(), left_taught[:, 1].max() + 0.15)
    note = selector.uncovered(far_left, ARM_LABEL["left"])
    assert note is not None and "left arm's nearest taught target" in note
    save_hand_selector(tmp_path / "s.npz", selector, {})
    loaded, _ = load_hand_selector(tmp_path / "s.npz")
    assert loaded.summary() == selector.summary()
    np.testing.assert_array_equal(loaded.taught, selector.taught)
    np.testing.assert_array_equal(loaded.decision_function(observations), selector.decision_function(observations))


from server.robot.workbench import CUBE_TOP_Z as _CUBE_TOP  # noqa: E402


def test_with_half_the_placements_taught_the_bench_selector_keeps_each_side_to_its_arm():
    """Every other target of each arm taught (the left's innermost at y 0.025, the right's at
    −0.075): on its taught rows alone the boundary falls between those, so a cube at y −0.025
    went to the left arm; each arm's rows mirrored as the other's keep it on the body's midline."""
    from server.robot import workbench as wb
    from server.robot.camera import CameraModel, project

    data = load_data_dir(BUNDLED_EXAMPLE_DIR)
    kept = [t for arm in ("left", "right") for t in [t for t in data.targets if t.arm == arm][0::2]]
    rows = np.array(
        [
            (o.cx, o.cy, o.head_pitch, o.head_yaw, ARM_LABEL[t.arm], k)
            for k, t in enumerate(kept)
            for o in t.observations
        ]
    )
    selector = fit_hand_selector(rows[:, :4], rows[:, 4].astype(int), "bench", placements=rows[:, 5].astype(int))
    chosen, expected = [], []
    for xy in wb.PLACEMENTS:
        for turn in (-0.3, 0.0, 0.3):
            yaw = float(np.arctan2(xy[1], xy[0] + 0.038)) + turn
            uv, depth = project(CameraModel(), wb.mark_centre(xy)[None], 0.3, yaw)
            if depth[0] > 0 and np.all((uv > 0) & (uv < 1)):
                chosen.append(int(selector.predict(np.array([[*uv[0], 0.3, yaw]]))[0]))
                expected.append(ARM_LABEL[wb.arm_for_side(xy[1])])
    assert len(chosen) >= 40 and chosen == expected
