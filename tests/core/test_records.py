import io
import json

import numpy as np
import pytest

from server.core.records import (
    DemoRecord,
    FormatError,
    ObservationRecord,
    TargetRecord,
    demo_to_csv,
    demo_to_json,
    load_data_dir,
    parse_demo,
    parse_target,
    target_to_json,
)
from server.robot.kinematics import rest_posture


def make_demo(arm="left", n=20) -> DemoRecord:
    start = rest_posture(arm)
    samples = start + np.linspace(0, 1, n)[:, None] * np.array([-0.5, 0.2, 0.1, -0.2, 0.1]) * (
        1 if arm == "left" else -1
    )
    return DemoRecord(arm, 50.0, samples, meta={"placement": 3})


@pytest.mark.parametrize("arm", ["left", "right"])
def test_demo_round_trips_through_csv_json_and_npz(arm):
    demo = make_demo(arm)
    buf = io.BytesIO()
    np.savez(buf, arm=arm, rate_hz=50.0, samples=demo.samples)
    for name, data in (
        ("d.csv", demo_to_csv(demo).encode()),
        ("d.json", demo_to_json(demo).encode()),
        ("d.npz", buf.getvalue()),
    ):
        back = parse_demo(name, data)
        assert back.arm == arm and back.rate_hz == 50.0
        np.testing.assert_allclose(back.samples, demo.samples, atol=1e-6)
    assert parse_demo("d.csv", demo_to_csv(demo).encode()).meta == {"placement": 3}


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d.update(samples=[[0.1] * 4] * 3), "has 4 joint values, expected 5"),
        (lambda d: d["samples"][2].__setitem__(1, float("nan")), "NaN is not a JSON number"),
        (lambda d: d["samples"][1].__setitem__(0, 3.0), "LShoulderPitch = 3.0000 rad at sample 1 is outside"),
        (lambda d: d.update(rate_hz=0), "rate_hz must lie in 1..500 Hz"),
        (lambda d: d.update(arm="middle"), "arm must be 'left' or 'right'"),
        (lambda d: d.update(samples=d["samples"][:1]), "at least 2 samples"),
        (lambda d: d.update(joints=["a", "b", "c", "d", "e"]), "joints must be the list"),
    ],
)
def test_bad_demo_files_name_the_problem(mutate, message):
    doc = json.loads(demo_to_json(make_demo()))
    mutate(doc)
    with pytest.raises(FormatError, match=message):
        parse_demo("bad.json", json.dumps(doc).encode())


def test_unknown_extension_and_garbage_are_refused():
    with pytest.raises(FormatError, match="unknown demo format"):
        parse_demo("demo.txt", b"1,2,3")
    with pytest.raises(FormatError, match="not valid JSON"):
        parse_demo("demo.json", b"{oops")
    with pytest.raises(FormatError, match="not a number"):
        parse_demo(
            "demo.csv",
            b"# arm: left\n# rate_hz: 50\n"
            b"time_s,LShoulderPitch,LShoulderRoll,LElbowYaw,LElbowRoll,LWristYaw\n0,a,b,c,d,e\n",
        )


def test_target_round_trip_and_validation():
    target = TargetRecord("right", rest_posture("right"), [ObservationRecord(0.4, 0.6, 0.2, -0.3, "img.png")])
    back = parse_target(target_to_json(target), "t.json")
    np.testing.assert_allclose(back.joints, target.joints, atol=1e-6)
    assert back.observations[0].cx == 0.4
    doc = json.loads(target_to_json(target))
    doc["observations"][0]["cx"] = 1.5
    with pytest.raises(FormatError, match="cx = 1.5 must lie in 0..1"):
        parse_target(json.dumps(doc), "t.json")
    doc["observations"][0]["cx"] = 0.5
    doc["observations"][0]["head_pitch"] = 2.0
    with pytest.raises(FormatError, match="head_pitch"):
        parse_target(json.dumps(doc), "t.json")


def test_the_bundled_example_data_loads():
    from server.sim.example_data import BUNDLED_EXAMPLE_DIR

    data = load_data_dir(BUNDLED_EXAMPLE_DIR)
    for arm in ("left", "right"):
        targets = [t for t in data.targets if t.arm == arm]
        assert len(targets) >= 12 and sum(len(t.observations) for t in targets) >= 49
        assert sum(d.arm == arm for d in data.demos) >= 24
    assert all(d.rate_hz == 50 for d in data.demos)
    assert (BUNDLED_EXAMPLE_DIR / "targets" / data.targets[0].observations[0].image).resolve().is_file()


def test_a_short_csv_row_is_named_not_reported_as_a_numpy_error():
    import pytest

    from server.core.records import FormatError, parse_demo

    text = b"# teachbench-demo/1\n# arm: left\n# rate_hz: 50\n"
    text += b"LShoulderPitch,LShoulderRoll,LElbowYaw,LElbowRoll,LWristYaw\n1,0.1,-1,-0.5,0\n1,0.1,-1\n"
    with pytest.raises(FormatError, match="line 6 has 3 joint values, expected 5"):  # the file's line
        parse_demo("short.csv", text)


def test_every_csv_error_names_the_line_of_the_file_it_is_on():
    import pytest

    from server.core.records import FormatError, parse_demo

    head = "# teachbench-demo/1\n# arm: left\n# rate_hz: 50\n\n"
    head += "LShoulderPitch,LShoulderRoll,LElbowYaw,LElbowRoll,LWristYaw\n"
    good = "1,0.1,-1,-0.5,0\n"
    for bad, problem in (
        ("1,0.1,x,-0.5,0\n", "line 8: a value is not a number"),
        ("1,0.1,nan,-0.5,0\n", "line 8, LElbowYaw is not finite"),
        ("3,0.1,-1,-0.5,0\n", "LShoulderPitch = 3.0000 rad at line 8 is outside"),
    ):
        with pytest.raises(FormatError, match=problem):
            parse_demo("bad.csv", (head + good + "# a comment\n" + bad + good).encode())


@pytest.mark.parametrize("arm", ["left", "right"])
@pytest.mark.parametrize("side", ["lower", "upper"])
def test_a_posture_may_read_past_a_limit_by_the_encoders_tolerance_and_no_further(arm, side):
    """Each joint in turn, just inside and just outside its limit widened by ``LIMIT_TOLERANCE``
    (encoders read slightly past the nominal limits): accepted, then refused, the joint named."""
    from server.core.records import LIMIT_TOLERANCE, validate_joint_array
    from server.robot.kinematics import arm_joint_names, arm_limits

    lower, upper = arm_limits(arm)
    limit, outward = (lower, -1.0) if side == "lower" else (upper, 1.0)
    for joint, name in enumerate(arm_joint_names(arm)):
        posture = (lower + upper) / 2
        posture[joint] = limit[joint] + outward * 0.99 * LIMIT_TOLERANCE
        np.testing.assert_array_equal(validate_joint_array(arm, [posture.tolist()], "posture"), [posture])
        posture[joint] = limit[joint] + outward * 1.01 * LIMIT_TOLERANCE
        with pytest.raises(FormatError, match=f"posture: {name} = .* is outside its limits"):
            validate_joint_array(arm, [posture.tolist()], "posture")
