"""The virtual Pepper against NAOqi 2.5's documented behaviour, through a plain libqi client: one
test per method (or per documented rule) the bridge or a user's script calls."""

import time

import pytest
import qi

from server.sim.virtual_pepper import BODY, POSTURES, serve
from tests.live import free_port

STAND_INIT = [float(POSTURES["StandInit"][j]) for j in BODY]


@pytest.fixture(scope="module")
def robot():
    url = f"tcp://127.0.0.1:{free_port()}"
    server, state, _ = serve(url)
    client = qi.Session()
    client.connect(url)
    yield client
    client.close()
    state.stop.set()
    server.close()


@pytest.fixture
def motion(robot):
    """ALMotion, with every motion stopped and the robot stiff in StandInit at the start of a test."""
    motion = robot.service("ALMotion")
    motion.killAll()
    motion.setStiffnesses("Body", 1.0)
    motion.angleInterpolationWithSpeed("Body", STAND_INIT, 1.0)
    return motion


def settle(motion, names, seconds: float = 30.0) -> list[float]:
    """Wait until the sensed angles reach the commanded ones; return them."""
    deadline = time.monotonic() + seconds
    while motion.getAngles(names, True) != pytest.approx(motion.getAngles(names, False), abs=1e-9):
        assert time.monotonic() < deadline, "the joints never reached their command"
        time.sleep(0.02)
    return motion.getAngles(names, True)


def test_get_body_names_gives_pepper_s_chains(motion):
    body = motion.getBodyNames("Body")
    assert len(body) == 17 and body[:2] == ["HeadYaw", "HeadPitch"] and body[-1] == "RHand"
    assert motion.getBodyNames("LArm") == [
        "LShoulderPitch",
        "LShoulderRoll",
        "LElbowYaw",
        "LElbowRoll",
        "LWristYaw",
        "LHand",
    ]
    assert motion.getBodyNames("Leg") == ["HipRoll", "HipPitch", "KneePitch"]


def test_get_angles_takes_a_joint_a_chain_or_a_list(motion):
    assert len(motion.getAngles("LArm", True)) == 6
    assert len(motion.getAngles("Body", True)) == 17
    assert len(motion.getAngles("HeadYaw", True)) == 1
    assert len(motion.getAngles(["Head", "RWristYaw"], True)) == 3
    with pytest.raises(RuntimeError, match="not a joint or chain"):
        motion.getAngles("LFoot", True)


def test_set_angles_clamps_to_the_joint_limit(motion):
    motion.setAngles(["LShoulderPitch"], [5.0], 0.2)
    assert motion.getAngles("LShoulderPitch", False) == [pytest.approx(2.08567)]
    assert settle(motion, ["LShoulderPitch"]) == [pytest.approx(2.08567)]


def test_set_angles_returns_at_once_and_moves_at_the_fraction_of_max_speed(motion):
    start = motion.getAngles("LShoulderPitch", True)[0]
    began = time.monotonic()
    motion.setAngles("LShoulderPitch", -1.5, 0.5)  # the scalar form
    returned = time.monotonic() - began
    settle(motion, ["LShoulderPitch"])
    took = time.monotonic() - began
    lower_bound = abs(start + 1.5) / (0.5 * 7.33998)  # distance over half the maximum velocity
    assert took >= lower_bound and returned < took


def test_angle_interpolation_takes_nao_qi_s_scalar_form_and_honours_its_time(motion):
    began = time.monotonic()
    motion.angleInterpolation("LShoulderPitch", 1.0, 1.0, True)
    assert time.monotonic() - began >= 1.0
    assert motion.getAngles("LShoulderPitch", True) == [pytest.approx(1.0)]


def test_angle_interpolation_lists_per_joint_and_relative_angles(motion):
    before = motion.getAngles(["LElbowYaw", "LWristYaw"], True)
    motion.angleInterpolation(["LElbowYaw", "LWristYaw"], [[0.1, 0.2], [-0.1]], [[0.2, 0.4], [0.3]], False)
    after = motion.getAngles(["LElbowYaw", "LWristYaw"], True)
    assert after == [pytest.approx(before[0] + 0.2), pytest.approx(before[1] - 0.1)]


def test_angle_interpolation_saturates_at_the_velocity_limit(motion):
    motion.angleInterpolation("LShoulderPitch", 1.0, 1.0, True)
    began = time.monotonic()
    motion.angleInterpolation("LShoulderPitch", -2.0, 0.05, True)  # asks for 60 rad/s
    assert time.monotonic() - began >= 3.0 / 7.33998  # the joint's 7.34 rad/s at most: late, not fast
    assert motion.getAngles("LShoulderPitch", True) == [pytest.approx(-2.0)]


def test_angle_interpolation_refuses_bad_times_and_shapes(motion):
    with pytest.raises(RuntimeError, match="positive and increasing"):
        motion.angleInterpolation("LShoulderPitch", [1.0, 0.5], [1.0, 0.5], True)
    with pytest.raises(RuntimeError, match="positive and increasing"):
        motion.angleInterpolation("LShoulderPitch", 1.0, -1.0, True)
    with pytest.raises(RuntimeError, match="one entry per joint"):
        motion.angleInterpolation("LArm", [1.0, 0.5], [1.0, 2.0], True)
    with pytest.raises(RuntimeError, match="angles but"):
        motion.angleInterpolation("LShoulderPitch", [1.0, 0.5], [1.0], True)


def test_angle_interpolation_with_speed_blocks_until_there(motion):
    motion.angleInterpolationWithSpeed("RArm", [1.0, -0.5, 1.0, 0.5, 0.0, 0.3], 0.8)
    assert motion.getAngles("RArm", True) == pytest.approx([1.0, -0.5, 1.0, 0.5, 0.0, 0.3])


def test_stiffness_scalar_or_list_clamped_and_a_compliant_joint_ignores_commands(motion):
    motion.setStiffnesses("LArm", 0.0)
    assert motion.getStiffnesses("LArm") == [0.0] * 6
    motion.setStiffnesses(["HeadYaw", "HeadPitch"], [3.0, -1.0])
    assert motion.getStiffnesses("Head") == [1.0, 0.0]
    before = motion.getAngles("LShoulderPitch", True)
    motion.setAngles("LShoulderPitch", -1.0, 1.0)
    time.sleep(0.3)
    assert motion.getAngles("LShoulderPitch", True) == before  # nobody moved it
    motion.setStiffnesses("LArm", 1.0)
    assert motion.getAngles("LShoulderPitch", False) == before  # stiffened, it holds where it is


def test_stiffness_interpolation_ramps_to_the_value(motion):
    motion.stiffnessInterpolation("RArm", 0.4, 0.2)
    assert motion.getStiffnesses("RArm") == pytest.approx([0.4] * 6)


def test_get_limits_gives_min_max_velocity_and_torque(motion):
    assert motion.getLimits("LShoulderPitch") == [pytest.approx([-2.08567, 2.08567, 7.33998, 5.428])]
    arm = motion.getLimits("RArm")
    assert len(arm) == 6 and arm[1] == pytest.approx([-1.56207, -0.00872665, 9.22756, 2.666])
    assert arm[5] == pytest.approx([0.02, 0.98, 12.56, 0.144])
    assert len(motion.getLimits("Body")) == 17


def test_memory_holds_every_joint_s_sensor_actuator_and_stiffness_values(robot, motion):
    memory = robot.service("ALMemory")
    motion.setAngles("RElbowYaw", 0.5, 0.1)
    for joint in BODY:
        sensed = memory.getData(f"Device/SubDeviceList/{joint}/Position/Sensor/Value")
        assert isinstance(sensed, float)
    assert memory.getData("Device/SubDeviceList/RElbowYaw/Position/Actuator/Value") == pytest.approx(0.5)
    assert memory.getData("Device/SubDeviceList/LHand/Stiffness/Actuator/Value") == 1.0
    settle(motion, ["RElbowYaw"])
    assert memory.getData("Device/SubDeviceList/RElbowYaw/Position/Sensor/Value") == pytest.approx(0.5)
    with pytest.raises(RuntimeError, match="no data for key"):
        memory.getData("Device/SubDeviceList/LFoot/Position/Sensor/Value")
    memory.insertData("teachbench/note", "hello")
    assert memory.getData("teachbench/note") == "hello"


def test_tasks_are_listed_and_killed(motion):
    running = motion.angleInterpolation("LShoulderPitch", [1.0, 0.0], [3.0, 6.0], True, _async=True)
    deadline = time.monotonic() + 10
    while not motion.getTaskList() and time.monotonic() < deadline:
        time.sleep(0.02)
    ((name, motion_id),) = motion.getTaskList()
    assert name == "angleInterpolation"
    assert motion.killTask(motion_id) is True
    running.wait()
    assert motion.getTaskList() == [] and motion.killTask(motion_id) is False
    assert motion.getAngles("LShoulderPitch", False) == motion.getAngles("LShoulderPitch", True)  # it stopped


def test_kill_tasks_using_resources_stops_motions_on_those_joints(motion):
    running = motion.angleInterpolation("LArm", [0.0] * 6, [5.0] * 6, True, _async=True)
    time.sleep(0.2)
    motion.killTasksUsingResources(["LShoulderPitch"])
    running.wait()
    assert motion.getTaskList() == []


def test_a_new_motion_on_a_joint_ends_the_one_it_replaces(motion):
    running = motion.angleInterpolation("LShoulderPitch", 0.0, 8.0, True, _async=True)
    time.sleep(0.2)
    motion.setAngles("LShoulderPitch", 1.2, 1.0)
    running.wait()  # ended long before its 8 s
    assert settle(motion, ["LShoulderPitch"]) == [pytest.approx(1.2)]


def test_rest_and_wake_up(motion):
    motion.rest()
    assert motion.getStiffnesses("Body") == [0.0] * 17 and motion.robotIsWakeUp() is False
    motion.wakeUp()
    assert motion.getStiffnesses("Body") == [1.0] * 17 and motion.robotIsWakeUp() is True
    assert motion.getAngles("Body", True) == pytest.approx(STAND_INIT)


def test_go_to_posture(robot, motion):
    posture = robot.service("ALRobotPosture")
    assert {"StandInit", "StandZero", "Crouch"} <= set(posture.getPostureList())
    motion.setStiffnesses("Body", 0.0)
    assert posture.goToPosture("StandZero", 1.0) is True
    assert posture.getPosture() == "StandZero" and motion.getStiffnesses("Body") == [1.0] * 17
    # StandZero's zero rolls lie just outside the roll limits: clamped there, as NAOqi does.
    assert motion.getAngles("LArm", True) == pytest.approx([0.0, 0.00872665, 0.0, -0.00872665, 0.0, 0.6])
    assert posture.goToPosture("Moonwalk", 0.5) is False


def test_summary_names_every_joint(motion):
    summary = motion.getSummary()
    assert all(joint in summary for joint in BODY)


def test_touch_events_reach_a_memory_subscriber(robot):
    memory = robot.service("ALMemory")
    subscriber = memory.subscriber("HandLeftBackTouched")
    seen = []
    subscriber.signal.connect(seen.append)
    robot.service("VirtualPepperHand").touchHandBack("left")
    deadline = time.monotonic() + 10
    while len(seen) < 2 and time.monotonic() < deadline:
        time.sleep(0.02)
    assert sorted(seen) == [0.0, 1.0]  # touch and release (libqi may deliver the two in any order)


def test_with_execution_errors_a_stiff_arm_settles_short_of_its_command_as_the_truth_says():
    """--execution-errors: the encoders read where the arm settled (sag and play), the actuator
    value stays the command, and a limp arm the hand guides has none of it."""
    import numpy as np

    from server.robot.kinematics import arm_joint_names, rest_posture
    from server.sim.execution import ExecutionErrors

    truth = ExecutionErrors.random(7)
    url = f"tcp://127.0.0.1:{free_port()}"
    server, state, _ = serve(url, execution=truth)
    client = qi.Session()
    client.connect(url)
    try:
        motion = client.service("ALMotion")
        names = arm_joint_names("left")
        start = np.array(motion.getAngles(names, False))
        goal = rest_posture("left") + np.array([-0.4, 0.2, 0.1, -0.3, 0.2])
        motion.angleInterpolation(names, [[a] for a in goal.tolist()], [[1.5]] * 5, True)  # blocks until settled
        read = np.array(motion.getAngles(names, True))
        np.testing.assert_allclose(motion.getAngles(names, False), goal, atol=1e-6)
        expected = truth.settled("left", goal, np.sign(goal - start))
        np.testing.assert_allclose(read, expected, atol=1e-6)
        assert 0.001 < np.abs(read - goal).max() < 0.02
        motion.setStiffnesses("LArm", 0.0)
        state.guide(names, goal.tolist())
        np.testing.assert_allclose(motion.getAngles(names, True), goal, atol=1e-6)
    finally:
        client.close()
        state.stop.set()
        server.close()
