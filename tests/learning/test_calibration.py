import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from server.learning.calibration import ArmTargets, CalibrationError, calibrate
from server.robot.robot_model import PARAMETERS, URDF_MODEL, RobotModel
from server.sim.demonstrator import projected_targets

CAMERA_TOLERANCE_RAD = 0.003


def target_sets(robot: RobotModel, seed: int = 0, noise: float = 0.2) -> list[ArmTargets]:
    made = projected_targets(robot, np.random.default_rng(seed), pixel_noise=noise)
    return [ArmTargets(arm, *made[arm]) for arm in made]  # type: ignore[arg-type]


@settings(max_examples=3, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(truth_seed=st.integers(0, 10_000))
def test_calibration_recovers_a_random_robot_within_its_stated_uncertainty(truth_seed):
    truth = RobotModel.random(truth_seed)
    result = calibrate(target_sets(truth, truth_seed), leave_one_out=False)
    for p in PARAMETERS:
        if p.name not in result.free:
            assert result.robot.value(p.name) == 0.0
            continue
        stated = np.hypot(result.std[p.name], result.bias[p.name])
        assert abs(result.robot.value(p.name) - truth.value(p.name)) <= 3 * stated + 1e-4, p.name
        if p.group == "camera" and p.unit == "rad":
            assert abs(result.robot.value(p.name) - truth.value(p.name)) <= CAMERA_TOLERANCE_RAD, p.name
    for arm, after in result.residuals_after_mm.items():
        assert np.median(after) <= 1.5 < np.median(result.residuals_before_mm[arm]), arm


def test_calibration_of_a_robot_that_is_its_urdf_finds_nothing_to_correct():
    result = calibrate(target_sets(URDF_MODEL, noise=0.0))
    # The teacher's postures are IK solutions, on the mark to a micron except one per arm at the
    # elbow's limit (0.8 mm off); the robust fit spreads that over weakly determined offsets.
    assert np.abs(result.robot.vector).max() < 2e-3
    for arm in result.residuals_after_mm:
        assert np.median(result.residuals_after_mm[arm]) < 0.2
        assert np.median(result.leave_one_out_mm[arm]) < 0.2
    summary = result.summary()
    assert {p["name"] for p in summary["parameters"]} == {p.name for p in PARAMETERS}
    assert set(summary["held"]) == {p.name for p in PARAMETERS} - set(result.free)


def test_held_parameters_are_those_one_grasp_style_cannot_tell_apart():
    result = calibrate(target_sets(RobotModel.random(2), 2), leave_one_out=False)
    held = {p.name for p in PARAMETERS} - set(result.free)
    assert {"camera_roll", "camera_pitch", "camera_yaw", "focal"}.isdisjoint(held)
    assert held  # the wrist's yaw barely moves a grasp point held level over the bench


def test_too_few_targets_is_a_clear_error():
    sets = target_sets(URDF_MODEL)
    first = sets[0].owner < 3
    few = ArmTargets("left", sets[0].joints[:3], sets[0].observations[first], sets[0].owner[first])
    with pytest.raises(CalibrationError, match="at least 4"):
        calibrate([few, sets[1]])


def test_one_head_angle_only_is_a_clear_error():
    sets = target_sets(URDF_MODEL)
    one = sets[0].observations.copy()
    one[:, 2:] = one[0, 2:]
    with pytest.raises(CalibrationError, match="one head angle"):
        calibrate([ArmTargets("left", sets[0].joints, one, sets[0].owner)])


def test_values_that_are_not_numbers_are_a_clear_error():
    sets = target_sets(URDF_MODEL)
    joints = sets[0].joints.copy()
    joints[1, 2] = np.nan
    with pytest.raises(CalibrationError, match="finite"):
        calibrate([ArmTargets("left", joints, sets[0].observations, sets[0].owner)])


def test_the_stated_95_percent_interval_holds_the_truth():
    """Standard error and the bias bound from held parameters together: over a few robots, at
    least 90 % of the fitted estimates lie within their stated 95 % interval (the bench measures
    it over 20: 98.9 %), where the standard error alone holds far fewer."""
    inside, alone, total = 0, 0, 0
    for seed in range(4):
        truth = RobotModel.random(1000 + seed)
        result = calibrate(target_sets(truth, seed, noise=0.3), leave_one_out=False)
        for name in result.free:
            error = abs(result.robot.value(name) - truth.value(name))
            inside += error <= result.interval(name)
            alone += error <= 1.96 * result.std[name]
            total += 1
        assert {p["name"]: p["interval95"] for p in result.summary()["parameters"] if p["fitted"]} == {
            name: result.interval(name) for name in result.free
        }
    assert inside >= 0.9 * total and alone < inside


def test_observability_says_why_a_parameter_is_held_and_what_target_would_pin_it():
    from server.learning.observability import observability
    from server.robot.camera import CameraModel

    sets = target_sets(RobotModel.random(2), 2)
    result = calibrate(sets, leave_one_out=False)
    report = observability(sets, CameraModel(), result.free, result.robot, result.marks)
    assert set(report) == {"left", "right", "camera"}
    named = {e["name"]: e for entries in report.values() for e in entries}
    assert set(named) == {p.name for p in PARAMETERS}
    assert {n for n, e in named.items() if e["determined"]} == set(result.free)
    for name in {p.name for p in PARAMETERS} - set(result.free):
        entry = named[name]
        assert "the targets pin it to ±" in entry["why"] and "moves the grasp point by up to" in entry["why"]
        add = entry["add"]
        assert add["arm"] == ("left" if name.startswith(("L", "left")) else "right")
        assert add["std_after"] < entry["std_now"]  # one more target there pins it better
        taught = result.marks[add["arm"]]
        assert np.min(np.linalg.norm(taught - [add["x"], add["y"]], axis=1)) >= 0.024  # not where one is
