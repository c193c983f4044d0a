"""The execution correction learns how a stiff arm misses its command from runs alone."""

import numpy as np

from server.learning.execution import end_direction, fit_execution_correction
from server.robot.kinematics import arm_limits, rest_posture
from server.sim.execution import ExecutionErrors, execution_errors


def runs_on(robot: ExecutionErrors, count: int, rng: np.random.Generator):
    """``count`` runs of the left arm from rest to random postures in its workspace: commanded
    ends, where the arm settled and the direction each joint last moved."""
    lower, upper = arm_limits("left")
    rest = rest_posture("left")
    ends = rng.uniform(lower + 0.3 * (upper - lower), upper - 0.3 * (upper - lower), (count, 5))
    directions = np.array([end_direction(np.linspace(rest, end, 10)) for end in ends])
    reached = np.array([robot.settled("left", end, d) for end, d in zip(ends, directions, strict=True)])
    return ends, reached, directions


def test_the_correction_learnt_from_runs_lands_new_commands_where_they_were_meant():
    robot = ExecutionErrors.random(7)
    rng = np.random.default_rng(0)
    commanded, reached, directions = runs_on(robot, 10, rng)
    correction = fit_execution_correction("left", commanded, reached, directions)
    assert correction is not None and correction.runs == 10
    new_ends, _, new_directions = runs_on(robot, 20, rng)
    before, after = [], []
    for end, direction in zip(new_ends, new_directions, strict=True):
        trajectory = np.linspace(rest_posture("left"), end, 25)
        sent, applied, std = correction.corrected(trajectory)
        np.testing.assert_array_equal(sent[0], trajectory[0])  # the start is untouched
        assert np.all(std > 0)
        before.append(np.abs(robot.settled("left", end, direction) - end).max())
        after.append(np.abs(robot.settled("left", sent[-1], end_direction(sent)) - end).max())
    assert np.median(after) < 0.25 * np.median(before)


def test_no_runs_no_correction_and_the_option_s_words():
    assert fit_execution_correction("left", np.zeros((0, 5)), np.zeros((0, 5)), np.zeros((0, 5))) is None
    assert execution_errors("none") is None
    np.testing.assert_array_equal(execution_errors(3).sag["left"], execution_errors("3").sag["left"])
    for bad in ("-1", "lots"):
        try:
            execution_errors(bad)
        except ValueError as error:
            assert "execution errors" in str(error)
        else:
            raise AssertionError(bad)
