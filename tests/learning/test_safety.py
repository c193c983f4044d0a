import numpy as np

from server.learning.safety import CLIP_TOLERANCE, check_trajectory, timed
from server.robot.kinematics import arm_limits, rest_posture


def straight(arm="left", steps=25):
    lower, upper = arm_limits(arm)
    return np.linspace(rest_posture(arm), (lower + upper) / 2, steps)


def test_a_trajectory_inside_the_limits_passes_unchanged():
    waypoints = straight()
    safe, report = check_trajectory("left", waypoints, 3.0)
    assert report.accepted and not report.clipped and report.stretched_from_s is None
    np.testing.assert_array_equal(safe, waypoints)


def test_small_excess_is_clipped_and_named():
    waypoints = straight()
    lower, _ = arm_limits("left")
    waypoints[10, 1] = lower[1] - 0.03
    safe, report = check_trajectory("left", waypoints, 3.0)
    assert report.accepted and list(report.clipped) == ["LShoulderRoll"]
    assert abs(report.clipped["LShoulderRoll"] - 0.03) < 1e-9 and safe[10, 1] == lower[1]


def test_large_excess_or_nan_is_refused():
    waypoints = straight()
    _, upper = arm_limits("left")
    waypoints[5, 3] = upper[3] + CLIP_TOLERANCE + 0.05
    _, report = check_trajectory("left", waypoints, 3.0)
    assert not report.accepted and "LElbowRoll" in report.reasons[0]
    waypoints[5, 3] = np.nan
    assert not check_trajectory("left", waypoints, 3.0)[1].accepted
    assert not check_trajectory("left", waypoints[:, :4], 3.0)[1].accepted


def test_too_fast_is_slowed_down_not_refused():
    _, report = check_trajectory("right", straight("right"), 0.05)
    assert report.accepted and report.stretched_from_s == 0.05 and report.duration_s > 0.05


def test_timed_playback_starts_and_ends_at_the_waypoints():
    waypoints = straight()
    samples = timed(waypoints, 2.0, 50.0)
    assert len(samples) == 101
    np.testing.assert_allclose(samples[0], waypoints[0])
    np.testing.assert_allclose(samples[-1], waypoints[-1])
