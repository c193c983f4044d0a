import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from server.learning.transform import augment, scaled_joints, transform_to_endpoints
from server.robot.kinematics import arm_limits

angles = st.floats(-1.5, 1.5)
template_arrays = arrays(np.float64, (25, 5), elements=angles)
joint_vectors = arrays(np.float64, (5,), elements=angles)


@settings(max_examples=200, deadline=None)
@given(template=template_arrays, start=joint_vectors, end=joint_vectors)
def test_transform_passes_through_its_new_endpoints_and_keeps_shape(template, start, end):
    out = transform_to_endpoints(template, start, end)
    assert out.shape == template.shape
    np.testing.assert_array_equal(out[0], start)
    np.testing.assert_array_equal(out[-1], end)
    assert np.all(np.isfinite(out))


@settings(max_examples=100, deadline=None)
@given(template=template_arrays, start=joint_vectors, end=joint_vectors)
def test_transform_keeps_the_templates_shape_up_to_scale(template, start, end):
    motion = template[-1] - template[0]
    out = transform_to_endpoints(template, start, end)
    moving = scaled_joints(template)
    # Normalised progress along each moving joint is the template's.
    progress = (template[:, moving] - template[0, moving]) / motion[moving]
    new_motion = end[moving] - start[moving]
    ok = np.abs(new_motion) > 1e-6
    new_progress = (out[:, moving][:, ok] - start[moving][ok]) / new_motion[ok]
    np.testing.assert_allclose(new_progress[1:-1], progress[1:-1, ok], atol=1e-6)


def test_the_thesis_situations_are_special_cases():
    rng = np.random.default_rng(0)
    template = np.cumsum(rng.normal(0, 0.05, (25, 5)), axis=0) + np.linspace(0, 1, 25)[:, None]
    j1, jt = template[0], template[-1]
    new_end = jt + 0.3
    alpha = (new_end - j1) / (jt - j1)  # thesis eq. 3.1 / 3.3: keep the start
    np.testing.assert_allclose(transform_to_endpoints(template, j1, new_end), alpha * (template - j1) + j1)
    new_start = j1 - 0.2
    alpha = (new_start - jt) / (j1 - jt)  # thesis eq. 3.4 / 3.5: keep the end
    np.testing.assert_allclose(transform_to_endpoints(template, new_start, jt), alpha * (template - jt) + jt)


def test_a_joint_that_swings_far_beyond_its_endpoints_is_shifted_not_scaled():
    template = np.zeros((25, 5))
    template[:, :] = np.linspace(0, 1, 25)[:, None]
    template[:, 1] = 0.1 + 0.1 * np.linspace(0, 1, 25) + 1.2 * np.sin(np.linspace(0, np.pi, 25))  # lift and lower
    assert scaled_joints(template).tolist() == [True, False, True, True, True]
    start, end = np.array([0.0, 0.1, 0, 0, 0]), np.array([1.0, 0.6, 1, 1, 1])
    out = transform_to_endpoints(template, start, end)
    # Scaling by (0.6 - 0.1) / 0.1 = 5 would lift the shoulder by 6 rad; the ramp keeps the 1.2 rad swing.
    assert abs((out[:, 1] - np.linspace(0.1, 0.6, 25)).max() - 1.2) < 0.01
    assert out[-1, 1] == 0.6


def test_a_joint_that_barely_moves_gets_a_smooth_ramp():
    template = np.zeros((25, 5))
    template[:, 0] = np.linspace(0, 1, 25)
    template[:, 1] = 0.3 + 0.05 * np.sin(np.linspace(0, np.pi, 25))  # returns to where it began
    out = transform_to_endpoints(template, np.array([0.0, 0.1, 0, 0, 0]), np.array([1.0, 0.5, 0, 0, 0]))
    assert out[0, 1] == 0.1 and out[-1, 1] == 0.5
    np.testing.assert_allclose(out[:, 1] - template[:, 1], np.linspace(-0.2, 0.2, 25), atol=1e-12)
    assert np.abs(np.diff(out[:, 1], 2)).max() < 0.01  # no kink


def test_augmentation_shapes_limits_and_spread():
    lower, upper = arm_limits("left")
    template = np.linspace([1.5, 0.1, -1.2, -0.5, -0.8], [0.6, 0.2, -0.6, -1.35, 0.27], 25)
    targets = np.array([[0.6, 0.2, -0.6, -1.35, 0.27], [0.4, 0.5, -0.4, -1.1, 0.3]])
    observations = np.array([[0.4, 0.5, 0.1, 0.2], [0.6, 0.3, 0.2, 0.3], [0.5, 0.5, 0.0, 0.1]])
    data = augment(template, targets, observations, np.array([0, 1, 1]), 100, lower, upper, np.random.default_rng(1))
    assert data.inputs.shape == (300, 9) and data.trajectories.shape == (300, 25, 5)
    np.testing.assert_array_equal(data.inputs[:, 4:], data.trajectories[:, 0])
    np.testing.assert_allclose(data.trajectories[:, -1], targets[data.target_index], atol=1e-6)
    np.testing.assert_allclose(data.inputs[100:, :4], np.repeat(observations[1:], 100, axis=0), rtol=1e-6)
    starts = data.inputs[:, 4:]
    assert np.all(starts >= lower - 1e-6) and np.all(starts <= upper + 1e-6)
    assert np.abs(starts - template[0]).max() <= 0.2 + 1e-6
    assert starts[:, 1].min() >= lower[1] - 1e-7  # ShoulderRoll 0.1 - 0.2 is clipped to its limit
    assert np.all(data.trajectories >= lower - 1e-6) and np.all(data.trajectories <= upper + 1e-6)


def test_augmentation_with_a_template_per_target_uses_each_target_s_own():
    lower, upper = arm_limits("left")
    first = np.linspace([1.5, 0.1, -1.2, -0.5, -0.8], [0.6, 0.2, -0.6, -1.35, 0.27], 25)
    second = first.copy()
    second[5:20, 1] += 0.3  # the second grasp's own demos lift the shoulder on the way
    targets = np.array([[0.6, 0.2, -0.6, -1.35, 0.27], [0.55, 0.25, -0.55, -1.3, 0.3]])
    observations = np.array([[0.4, 0.5, 0.1, 0.2], [0.6, 0.3, 0.2, 0.3]])
    templates = np.stack([first, second])
    data = augment(templates, targets, observations, np.array([0, 1]), 50, lower, upper, np.random.default_rng(1))
    np.testing.assert_array_equal(data.inputs[:, 4:], data.trajectories[:, 0])
    np.testing.assert_allclose(data.trajectories[:, -1], targets[data.target_index], atol=1e-6)
    lifted = data.trajectories[:, 12, 1] - data.trajectories[:, 0, 1]
    assert lifted[data.target_index == 1].min() > lifted[data.target_index == 0].max()
