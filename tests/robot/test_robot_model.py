import numpy as np
import pybullet as pb
import pytest

from server.robot.camera import CameraModel, pixel_to_plane, project
from server.robot.kinematics import TORSO_HEIGHT, arm_fk, arm_joint_names, grasp_frame, robot_urdf
from server.robot.robot_model import PARAMETERS, URDF_MODEL, RobotModel, robot_errors


def test_the_urdf_model_changes_nothing():
    q = np.array([[0.5, 0.2, -1.0, -0.8, 0.1]])
    assert URDF_MODEL.is_urdf and robot_urdf(URDF_MODEL).name == "pepper.urdf"
    assert np.array_equal(arm_fk("left", q)[0], arm_fk("left", q, URDF_MODEL)[0])


def test_random_robots_stay_within_the_sizes_real_robots_show():
    for seed in range(10):
        robot = RobotModel.random(seed)
        assert all(abs(robot.value(p.name)) <= p.size for p in PARAMETERS)
        assert not robot.is_urdf
    assert RobotModel.random(3) == robot_errors("3") and robot_errors("none") == URDF_MODEL


@pytest.mark.parametrize("bad", ["x", "-1", "1.5"])
def test_robot_errors_other_than_none_or_a_seed_are_refused(bad):
    with pytest.raises(ValueError, match="seed"):
        robot_errors(bad)


def test_unknown_parameter_names_are_refused():
    with pytest.raises(ValueError, match="LKnee"):
        RobotModel.from_dict({"LKnee": 0.1})
    assert RobotModel.from_dict({"camera_yaw": 0.01}).camera_mount_rpy[2] == 0.01


def test_the_written_urdf_and_the_encoder_offsets_agree_with_the_kinematics():
    """pybullet, loading the robot's URDF and posed at true angles (reported + offset), puts each
    gripper where our kinematics says the reported angles put it on that robot."""
    robot = RobotModel.random(7)
    client = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(robot_urdf(robot)), [0, 0, TORSO_HEIGHT], useFixedBase=True, physicsClientId=client)
        index = {
            pb.getJointInfo(body, i, physicsClientId=client)[1].decode(): i
            for i in range(pb.getNumJoints(body, physicsClientId=client))
        }
        links = {pb.getJointInfo(body, i, physicsClientId=client)[12].decode(): i for i in index.values()}
        rng = np.random.default_rng(0)
        for arm in ("left", "right"):
            for _ in range(5):
                q = rng.uniform(-0.8, 0.8, 5) * np.array([1, 0.3, 1, 0.3, 1]) + np.array(
                    [0, 0, 0, -0.6 if arm == "left" else 0.6, 0]
                )
                for name, value in zip(arm_joint_names(arm), q + robot.joint_offsets(arm), strict=True):
                    pb.resetJointState(body, index[name], float(value), physicsClientId=client)
                state = pb.getLinkState(
                    body, links[grasp_frame(arm)], computeForwardKinematics=True, physicsClientId=client
                )
                ours = arm_fk(arm, q[None], robot)[0][0] + [0, 0, TORSO_HEIGHT]
                assert np.linalg.norm(np.array(state[4]) - ours) < 1e-6
                assert np.linalg.norm(ours - arm_fk(arm, q[None])[0][0] - [0, 0, TORSO_HEIGHT]) > 1e-4
    finally:
        pb.disconnect(client)


def test_the_camera_of_a_robot_with_errors_sees_through_its_own_mount_and_focal_length():
    camera = CameraModel()
    robot = RobotModel.from_dict({"camera_pitch": 0.02, "focal": 0.015})
    point = np.array([[0.25, 0.1, -0.0]])
    uv, _ = project(camera, point, 0.3, 0.2, robot)
    back, valid = pixel_to_plane(camera, uv, 0.3, 0.2, 0.0, robot)
    assert valid.all() and np.linalg.norm(back - point) < 1e-9
    urdf_uv, _ = project(camera, point, 0.3, 0.2)
    assert np.linalg.norm((uv - urdf_uv) * [camera.width, camera.height]) > 3  # pixels
