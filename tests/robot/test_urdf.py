import numpy as np
import pybullet as pb
import yourdfpy

from server.robot.kinematics import CAMERA_OPTICAL_FRAME, URDF_PATH, arm_chain, arm_joint_names, grasp_frame, head_chain


def test_urdf_loads_identically_in_yourdfpy_and_pybullet():
    urdf = yourdfpy.URDF.load(str(URDF_PATH))
    client = pb.connect(pb.DIRECT)
    try:
        robot = pb.loadURDF(str(URDF_PATH), useFixedBase=True, physicsClientId=client)
        infos = [
            pb.getJointInfo(robot, i, physicsClientId=client)
            for i in range(pb.getNumJoints(robot, physicsClientId=client))
        ]
        bullet = {i[1].decode(): (i[8], i[9], i[11]) for i in infos if i[2] == pb.JOINT_REVOLUTE}
        bullet_links = {i[12].decode() for i in infos}
    finally:
        pb.disconnect(client)
    ours = {j.name: (j.limit.lower, j.limit.upper, j.limit.velocity) for j in urdf.robot.joints if j.type == "revolute"}
    assert set(ours) == set(bullet) == {"HeadYaw", "HeadPitch", *arm_joint_names("left"), *arm_joint_names("right")}
    for name, limits in ours.items():
        np.testing.assert_allclose(bullet[name], limits, atol=1e-9, err_msg=name)
    for frame in ("CameraBottom_frame", CAMERA_OPTICAL_FRAME, "l_gripper", "r_gripper", "base_link"):
        assert frame in urdf.link_map and frame in bullet_links


def test_chains_follow_pepper_facts():
    left, right = arm_chain("left"), arm_chain("right")
    assert [j.name for j in left.revolute] == arm_joint_names("left")
    assert left.tip == grasp_frame("left") and right.tip == grasp_frame("right")
    # The roll limits flip sign between the arms (PEPPER.md).
    np.testing.assert_allclose(left.lower[[1, 3]], [0.00872665, -1.56207])
    np.testing.assert_allclose(right.lower[[1, 3]], [-1.56207, 0.00872665])
    assert [j.name for j in head_chain().revolute] == ["HeadYaw", "HeadPitch"]


def test_robot_looks_like_pepper():
    urdf = yourdfpy.URDF.load(str(URDF_PATH))
    colours = {m.name: tuple(m.color.rgba) for m in urdf.robot.materials}
    assert colours["white"][0] > 0.9 and colours["black"][0] < 0.1
    torso_materials = {v.material.name for v in urdf.link_map["torso"].visuals}
    assert {"white", "black"} <= torso_materials  # white shell, black tablet
    wheels = [name for name in urdf.link_map if name.startswith("Wheel")]
    assert len(wheels) == 3
