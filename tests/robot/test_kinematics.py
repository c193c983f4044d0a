import numpy as np
import pybullet as pb
import pytest
import yourdfpy
from hypothesis import given, settings
from hypothesis import strategies as st

from server.robot import workbench as wb
from server.robot.kinematics import (
    ARMS,
    TORSO_HEIGHT,
    URDF_PATH,
    arm_chain,
    arm_fk,
    arm_joint_names,
    arm_limits,
    chain_fk,
    chain_jacobian,
    grasp_frame,
    mirror_arm,
    rest_posture,
    solve_grasp_ik,
)

_URDF = yourdfpy.URDF.load(str(URDF_PATH))


def in_limit_configs(arm: str):
    lower, upper = arm_limits(arm)
    return st.tuples(*(st.floats(float(lo), float(hi)) for lo, hi in zip(lower, upper, strict=True))).map(np.array)


@pytest.mark.parametrize("arm", ARMS)
@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_fk_matches_yourdfpy(arm, data):
    q = data.draw(in_limit_configs(arm))
    _URDF.update_cfg(dict(zip(arm_joint_names(arm), q, strict=True)))
    expected = _URDF.get_transform(grasp_frame(arm), "torso")
    for batch in (q[None], np.stack([q, q])):  # one configuration takes another path than a batch
        positions, poses = arm_fk(arm, batch)
        np.testing.assert_allclose(poses, np.broadcast_to(expected, poses.shape), atol=1e-9)
        np.testing.assert_allclose(positions, np.broadcast_to(expected[:3, 3], positions.shape), atol=1e-9)


@pytest.mark.parametrize("arm", ARMS)
def test_fk_matches_pybullet(arm):
    client = pb.connect(pb.DIRECT)
    try:
        robot = pb.loadURDF(str(URDF_PATH), [0, 0, TORSO_HEIGHT], useFixedBase=True, physicsClientId=client)
        index = {
            pb.getJointInfo(robot, i, physicsClientId=client)[1].decode(): i
            for i in range(pb.getNumJoints(robot, physicsClientId=client))
        }
        tip = next(
            i
            for i in range(pb.getNumJoints(robot, physicsClientId=client))
            if pb.getJointInfo(robot, i, physicsClientId=client)[12].decode() == grasp_frame(arm)
        )
        lower, upper = arm_limits(arm)
        qs = np.random.default_rng(7).uniform(lower, upper, (50, 5))
        positions, _ = arm_fk(arm, qs)
        for q, expected in zip(qs, positions, strict=True):
            for name, value in zip(arm_joint_names(arm), q, strict=True):
                pb.resetJointState(robot, index[name], value, physicsClientId=client)
            state = pb.getLinkState(robot, tip, computeForwardKinematics=True, physicsClientId=client)
            np.testing.assert_allclose(np.array(state[4]) - [0, 0, TORSO_HEIGHT], expected, atol=1e-6)
    finally:
        pb.disconnect(client)


def test_fk_shapes_and_mirror_symmetry():
    q = np.random.default_rng(0).uniform(*arm_limits("left"), (100, 5))
    left, poses = arm_fk("left", q)
    right, _ = arm_fk("right", mirror_arm(q))
    assert left.shape == (100, 3) and poses.shape == (100, 4, 4)
    np.testing.assert_allclose(right, left * [1, -1, 1], atol=1e-12)
    np.testing.assert_allclose(poses[:, 3], np.tile([0, 0, 0, 1], (100, 1)))


def test_ik_reaches_every_placement_within_2mm(grasp_postures):
    for p, xy in enumerate(wb.PLACEMENTS):
        errors = []
        for arm in ARMS:
            if p in grasp_postures[arm]:
                reached, _ = arm_fk(arm, grasp_postures[arm][p][None])
                errors.append(np.linalg.norm(reached[0] - wb.mark_centre(xy)))
        assert min(errors) < 0.002, f"placement {p}"


def test_ik_respects_limits_and_reports_out_of_reach():
    approach, up = wb.grasp_style("left")
    far = solve_grasp_ik("left", np.array([0.9, 0.2, 0.0]), approach, up, rest_posture("left"))
    assert not far.success and "out of reach" in far.reason
    lower, upper = arm_limits("left")
    assert np.all(far.q >= lower) and np.all(far.q <= upper)


def test_ik_with_no_iterations_answers_its_clipped_seed_and_with_fewer_refuses():
    approach, up = wb.grasp_style("left")
    target, seed = np.array([0.25, 0.15, 0.05]), np.full(5, 3.0)  # every joint past its upper limit
    lower, upper = arm_limits("left")
    none = solve_grasp_ik("left", target, approach, up, seed, max_iter=0)
    np.testing.assert_array_equal(none.q, np.minimum(np.maximum(seed, lower), upper))
    assert none.position_error == pytest.approx(np.linalg.norm(target - arm_fk("left", none.q[None])[0][0]))
    with pytest.raises(ValueError, match="max_iter"):
        solve_grasp_ik("left", target, approach, up, seed, max_iter=-1)


def test_ik_reaches_a_point_that_needs_a_joint_at_its_limit():
    """A final-posture refinement predict made (the right elbow roll ends at its limit): held at the
    limit its steps push against, the joint leaves the other four to do the work, and the point is
    reached within the refinement's 60 iterations. Left to creep, the solve stopped 0.54 mm off."""
    target = np.array([0.21003656734434878, -0.17486755746936677, 0.044999989979752644])
    approach = np.array([0.7988118270786394, 0.6015128048693177, 0.009055964748836498])
    roll_ref = np.array([0.005151854530607535, -0.021893193606284476, 0.9997470412402394])
    seed = np.array([0.2231787145137787, -0.7112442851066589, 0.15726938843727112, 1.3463295698165894, 0.00513437])
    result = solve_grasp_ik("right", target, approach, roll_ref, seed, max_iter=60)
    _, upper = arm_limits("right")
    assert result.q[3] == upper[3]  # the elbow roll at its limit
    assert result.success and result.position_error < 1e-5


@pytest.mark.parametrize("arm", ARMS)
@given(data=st.data())
@settings(max_examples=30, deadline=None)
def test_an_ik_answer_reports_the_errors_of_the_posture_it_returns(arm, data):
    """The errors a solve reports are those of the posture it returns (its last pass's FK is the
    answer's), wherever it ends: on the target, settled short of it, or out of iterations."""
    q_true = data.draw(in_limit_configs(arm))
    nudge = np.array(data.draw(st.lists(st.floats(-0.3, 0.3), min_size=5, max_size=5)))
    beyond = data.draw(st.sampled_from([0.0, 0.3]))  # metres out of reach, along the torso's x
    max_iter = data.draw(st.sampled_from([1, 5, 31, 300]))
    lower, upper = arm_limits(arm)
    positions, poses = arm_fk(arm, q_true[None])
    target, approach = positions[0] + [beyond, 0.0, 0.0], poses[0, :3, 0]
    seed = np.clip(q_true + nudge, lower, upper)
    result = solve_grasp_ik(arm, target, approach, poses[0, :3, 2], seed, max_iter=max_iter)
    reached, pose = arm_fk(arm, result.q[None])
    assert result.position_error == pytest.approx(float(np.linalg.norm(target - reached[0])), rel=1e-12, abs=1e-16)
    # arccos is steep near 0: compare cosines
    assert np.cos(result.approach_error) == pytest.approx(
        pose[0, :3, 0] @ approach / np.linalg.norm(approach), abs=1e-12
    )


def test_ik_recovers_a_known_pose():
    q_true = np.array([0.4, 0.4, -0.6, -1.0, 0.2])
    positions, poses = arm_fk("left", q_true[None])
    result = solve_grasp_ik("left", positions[0], poses[0, :3, 0], poses[0, :3, 2], q_true + 0.1)
    assert result.success and result.position_error < 1e-4 and result.approach_error < 0.01


@pytest.mark.parametrize("arm", ARMS)
@pytest.mark.parametrize("seed", ["none", "2"])
@given(data=st.data())
@settings(max_examples=30, deadline=None)
def test_the_jacobian_is_the_fk_s_derivative(arm, seed, data):
    from server.robot.robot_model import robot_errors

    chain = arm_chain(arm, robot_errors(seed))  # a robot with offsets and other link lengths too
    q = data.draw(in_limit_configs(arm))
    jacobian = chain_jacobian(chain, q)
    step = 1e-6
    for k in range(5):  # central differences of the FK
        probe = np.zeros(5)
        probe[k] = step
        (p_plus, p_minus), (r_plus, r_minus) = chain_fk(chain, np.stack([q + probe, q - probe]))
        numeric = np.stack([p_plus - p_minus, r_plus[:, 0] - r_minus[:, 0], r_plus[:, 2] - r_minus[:, 2]]) / (2 * step)
        np.testing.assert_allclose(jacobian[:, :, k], numeric, atol=1e-6)
