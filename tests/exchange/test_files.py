"""Every export format reads back as the demos it was given; bad files are refused by name."""

import base64
import io
import json
import zipfile

import h5py
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import IndexType, Writer

from server.core.records import MAX_SEGMENTS, MAX_TAG_CHARS, DemoRecord, FormatError
from server.core.values import text_problem
from server.exchange.files import EXPORT_FORMATS, export_file, read_demo_file
from server.exchange.mcap_log import CAMERA_TOPIC, JOINT_STATES, OBSERVATION_TOPIC, SEGMENTS_TOPIC, TARGET_TOPIC
from server.robot.kinematics import ARMS, arm_joint_names, arm_limits, rest_posture

# Any text the text rule keeps (server.core.values): what it refuses never gets into a demo.
TEXT = st.text(st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=40).filter(
    lambda text: text_problem(text) is None
)
NAMES = st.text("abcdefghijklmnopqrstuvwxyz-_ ", min_size=1, max_size=20).map(str.strip).filter(bool)


@st.composite
def labelled_demos(draw, arm=None, rate=None):
    arm = arm or draw(st.sampled_from(ARMS))
    rate = rate or draw(st.floats(1.0, 500.0, allow_nan=False))
    count = draw(st.integers(2, 40))
    lower, upper = arm_limits(arm)
    unit = np.array(draw(st.lists(st.floats(0, 1), min_size=count * 5, max_size=count * 5))).reshape(count, 5)
    demo = DemoRecord(arm, rate, lower + unit * (upper - lower), draw(NAMES), "upload", draw(TEXT), {})
    labels = {
        "status": draw(st.sampled_from(["new", "accepted", "rejected"])),
        "tags": draw(st.lists(NAMES, max_size=3)),
        "segments": [{"name": draw(NAMES), "start_s": 0.0, "end_s": (count - 1) / rate}] if draw(st.booleans()) else [],
    }
    return demo, labels


def same_arm_and_rate():
    return st.tuples(st.sampled_from(ARMS), st.sampled_from([10.0, 25.0, 50.0, 100.0]), st.integers(1, 4)).flatmap(
        lambda t: st.lists(labelled_demos(t[0], t[1]), min_size=t[2], max_size=t[2])
    )


def assert_round_trip(written, read, *, float32=False):
    assert len(read) == len(written)
    for (a, labels_a), (b, labels_b) in zip(written, read, strict=True):
        assert (b.arm, b.rate_hz, b.task, b.notes) == (a.arm, a.rate_hz, a.task, a.notes)
        expected = a.samples.astype(np.float32) if float32 else a.samples
        assert np.array_equal(b.samples, expected)
        assert {k: labels_b.get(k) for k in labels_a} == labels_a


PROPERTY = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@PROPERTY
@given(st.lists(labelled_demos(), min_size=1, max_size=4), st.sampled_from(["mcap", "csv", "json", "npz"]))
def test_formats_for_any_demos_read_back_identical(demos, format):
    data = export_file(format, demos)
    assert_round_trip(demos, read_demo_file(f"export.{EXPORT_FORMATS[format].suffix}", data))


@PROPERTY
@given(same_arm_and_rate())
def test_robomimic_reads_back_identical(demos):
    assert_round_trip(demos, read_demo_file("export.hdf5", export_file("robomimic", demos)))


@PROPERTY
@given(same_arm_and_rate(), st.sampled_from(["lerobot", "lerobot-v3.0"]))
def test_lerobot_reads_back_identical_to_float32(demos, format):
    # LeRobot's observation.state is float32 by its spec: the round trip is exact at that precision.
    assert_round_trip(demos, read_demo_file("export.zip", export_file(format, demos)), float32=True)


def example_demos(count=12, arm="left"):
    rest = rest_posture(arm)
    out = []
    for i in range(count):
        ramp = np.linspace(0, 1, 30)[:, None] * (0.01 * (i + 1))
        demo = DemoRecord(arm, 50.0, np.clip(rest + ramp, *arm_limits(arm)), "grasp-cube", "upload", f"demo {i}", {})
        status = "rejected" if i == 0 else "accepted" if i % 2 else "new"
        out.append((demo, {"demo_id": 100 + i, "status": status, "tags": [], "segments": []}))
    return out


def test_robomimic_layout_masks_and_attrs():
    demos = example_demos()
    with h5py.File(io.BytesIO(export_file("robomimic", demos)), "r") as file:
        data = file["data"]
        assert data.attrs["total"] == 12 * 30
        env = json.loads(data.attrs["env_args"])
        assert env["env_kwargs"]["joint_names"] == arm_joint_names("left")
        demo = data["demo_3"]
        assert demo.attrs["num_samples"] == 30
        assert {"actions", "obs", "next_obs", "states", "rewards", "dones"} <= set(demo)
        np.testing.assert_array_equal(demo["actions"][0], demo["obs/joint_pos"][1])  # the next sample
        assert demo["dones"][-1] == 1 and demo["dones"][:-1].sum() == 0 and demo["rewards"][-1] == 1.0
        train = [n.decode() for n in file["mask/train"][()]]
        valid = [n.decode() for n in file["mask/valid"][()]]
        assert "demo_0" not in train + valid  # rejected: in neither split
        assert valid == ["demo_10"] and len(train) == 10
        assert [n.decode() for n in file["mask/rejected"][()]] == ["demo_0"]


def test_mcap_is_read_by_the_mcap_package_at_the_demos_rate_with_target_and_sightings():
    demo, labels = example_demos(1)[0]
    labels["target"] = {
        "id": 7,
        "joints": demo.samples[-1].tolist(),
        "observations": [
            {"cx": 320.0, "cy": 400.0, "head_pitch": 0.3, "head_yaw": 0.0, "detected": True, "png": b"\x89PNG-ish"}
        ],
    }
    reader = make_reader(io.BytesIO(export_file("mcap", [(demo, labels)])))
    messages = {}
    for schema, channel, message in reader.iter_messages():
        assert (schema.encoding, channel.message_encoding) == ("jsonschema", "json")
        messages.setdefault(channel.topic, []).append((message.log_time, json.loads(message.data)))
    states = messages[JOINT_STATES]
    assert len(states) == 30 and states[0][1]["name"] == arm_joint_names("left")
    assert [t for t, _ in states] == [i * 20_000_000 for i in range(30)]  # 50 Hz
    assert states[1][1]["header"]["stamp"] == {"sec": 0, "nsec": 20_000_000}
    assert messages[TARGET_TOPIC][0][1]["target_id"] == 7
    assert messages[OBSERVATION_TOPIC][0][1] == {
        "cx": 320.0,
        "cy": 400.0,
        "head_pitch": 0.3,
        "head_yaw": 0.0,
        "detected": True,
    }
    ((_, image),) = messages[CAMERA_TOPIC]
    assert base64.b64decode(image["data"]) == b"\x89PNG-ish" and image["format"] == "png"


def test_mcap_segments_are_foxglove_events_on_the_timeline_and_status_and_tags_episode_metadata():
    (first, first_labels), (second, second_labels) = example_demos(2)
    first_labels.update(status="accepted", tags=["clean", "slow"])
    first_labels["segments"] = [
        {"name": "reach", "start_s": 0.0, "end_s": 0.3},
        {"name": "grasp", "start_s": 0.4, "end_s": 0.58},
    ]
    second_labels["segments"] = [{"name": "reach", "start_s": 0.1, "end_s": 0.5}]
    reader = make_reader(io.BytesIO(export_file("mcap", [(first, first_labels), (second, second_labels)])))
    events = [
        (schema.name, m.log_time, json.loads(m.data)) for schema, _, m in reader.iter_messages(topics=[SEGMENTS_TOPIC])
    ]
    second_start = 29 * 20_000_000 + 1_000_000_000  # the first demo's last sample, then the gap between demos

    def event(start_ns, end_ns, name, episode, demo_id):
        metadata = [
            {"key": "name", "value": name},
            {"key": "episode", "value": episode},
            {"key": "demo_id", "value": demo_id},
        ]
        start, end = ({"sec": t // 10**9, "nsec": t % 10**9} for t in (start_ns, end_ns))
        return ("foxglove.Event", start_ns, {"start_time": start, "end_time": end, "metadata": metadata})

    assert events == [
        event(0, 300_000_000, "reach", "0", "100"),
        event(400_000_000, 580_000_000, "grasp", "0", "100"),
        event(second_start + 100_000_000, second_start + 500_000_000, "reach", "1", "101"),
    ]
    episodes = [m.metadata for m in reader.iter_metadata()]
    assert [(e["status"], e["tags"]) for e in episodes] == [("accepted", "clean, slow"), ("accepted", "")]


def foreign_mcap(names, rows, step_ns=10_000_000, summary=True, events=()):
    buffer = io.BytesIO()
    writer = Writer(
        buffer,
        index_types=IndexType.ALL if summary else IndexType.NONE,
        repeat_channels=summary,
        repeat_schemas=summary,
        use_statistics=summary,
        use_summary_offsets=summary,
    )
    writer.start()
    schema = writer.register_schema("sensor_msgs/JointState", "jsonschema", b"{}")
    channel = writer.register_channel(JOINT_STATES, "json", schema)
    for i, row in enumerate(rows):
        writer.add_message(channel, i * step_ns, json.dumps({"name": names, "position": row}).encode(), i * step_ns)
    if events:
        marks = writer.register_channel(
            "/events", "json", writer.register_schema("foxglove.Event", "jsonschema", b"{}")
        )
        for log_ns, event in events:
            writer.add_message(marks, log_ns, json.dumps(event).encode(), log_ns)
    writer.finish()
    return buffer.getvalue()


def test_a_foreign_joint_state_log_reads_as_one_demo_of_the_arm_it_carries():
    names = ["HeadYaw", *arm_joint_names("right"), "HipPitch"]
    rest = rest_posture("right").tolist()
    ((demo, labels),) = read_demo_file("robot.mcap", foreign_mcap(names, [[0.0, *rest, 0.1]] * 20))
    assert (demo.arm, demo.rate_hz, len(demo.samples), labels) == ("right", 100.0, 20, {})
    both = names + arm_joint_names("left")
    with pytest.raises(FormatError, match="robot.mcap: /joint_states carries both arms'"):
        read_demo_file("robot.mcap", foreign_mcap(both, [[0.0, *rest, 0.1, *rest_posture("left")]] * 5))


def test_a_foreign_logs_foxglove_events_become_its_segments_clipped_to_the_demo():
    names, rest = arm_joint_names("right"), rest_posture("right").tolist()

    def event(start_ns, end_ns, metadata):
        start, end = ({"sec": t // 10**9, "nsec": t % 10**9} for t in (start_ns, end_ns))
        return start_ns, {
            "start_time": start,
            "end_time": end,
            "metadata": [{"key": k, "value": v} for k, v in metadata.items()],
        }

    events = [
        event(50_000_000, 120_000_000, {"label": "grasp", "by": "annotator"}),
        event(0, 40_000_000, {"name": "reach"}),
        event(150_000_000, 900_000_000, {"name": "hold"}),  # past the demo's last message at 0.19 s
        event(10_000_000, 20_000_000, {"comment": "no name: not a segment"}),
    ]
    ((_, labels),) = read_demo_file("robot.mcap", foreign_mcap(names, [rest] * 20, events=events))
    assert labels == {
        "segments": [
            {"name": "reach", "start_s": 0.0, "end_s": 0.04},
            {"name": "grasp", "start_s": 0.05, "end_s": 0.12},
            {"name": "hold", "start_s": 0.15, "end_s": 0.19},
        ]
    }
    # Their segments are checked as any import's labels are: as many, and names as long, as an edit takes.
    many = [event(i * 100_000, i * 100_000 + 50_000, {"name": f"s{i}"}) for i in range(MAX_SEGMENTS + 1)]
    with pytest.raises(FormatError, match=f"segments must be a list of at most {MAX_SEGMENTS}"):
        read_demo_file("robot.mcap", foreign_mcap(names, [rest] * 20, events=many))
    with pytest.raises(FormatError, match=f"name is {MAX_TAG_CHARS + 1} characters, more than {MAX_TAG_CHARS}"):
        long_name = [event(0, 40_000_000, {"name": "x" * (MAX_TAG_CHARS + 1)})]
        read_demo_file("robot.mcap", foreign_mcap(names, [rest] * 20, events=long_name))
    log_ns, unstarted = event(0, 10_000_000, {"name": "x"})
    del unstarted["start_time"]
    with pytest.raises(FormatError, match="a foxglove.Event on /events needs start_time and end_time"):
        read_demo_file("robot.mcap", foreign_mcap(names, [rest] * 20, events=[(log_ns, unstarted)]))


def corrupt_robomimic(change) -> bytes:
    data = export_file("robomimic", example_demos(3))
    buffer = io.BytesIO(data)
    with h5py.File(buffer, "r+") as file:
        change(file)
    return buffer.getvalue()


def replace_positions(values):
    def change(file):
        del file["data/demo_1/obs/joint_pos"]
        file["data/demo_1/obs/joint_pos"] = values

    return change


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (replace_positions(np.full((30, 5), np.nan)), "demo_1: sample 0, LShoulderPitch is not finite"),
        (replace_positions(np.zeros((30, 4))), r"demo_1/obs/joint_pos must be \(T, 5\)"),
        (replace_positions(np.full((30, 5), 3.0)), "outside its limits"),
        (lambda f: f.move("data", "episodes"), "no 'data' group"),
        (lambda f: f["data/demo_2"].attrs.__setitem__("teachbench", '{"rate_hz": 7000}'), "rate_hz must lie in"),
    ],
)
def test_bad_robomimic_files_are_refused_naming_the_demo_and_problem(change, message):
    with pytest.raises(FormatError, match=message):
        read_demo_file("set.hdf5", corrupt_robomimic(change))


def test_a_robomimic_bomb_is_refused_on_its_declared_shape():
    def bomb(file):
        del file["data/demo_1/obs/joint_pos"]
        file["data/demo_1"].create_dataset(
            "obs/joint_pos", shape=(10**8, 5), dtype="f8", chunks=(10**5, 5), compression="gzip"
        )

    data = corrupt_robomimic(bomb)
    assert len(data) < 2_000_000
    with pytest.raises(FormatError, match="demo_1 has 100000000 samples"):
        read_demo_file("bomb.hdf5", data)


def test_mixed_rates_and_arms_are_refused_where_a_format_has_one():
    left, right = example_demos(1)[0], example_demos(1, "right")[0]
    slow = (DemoRecord("left", 25.0, left[0].samples, "grasp-cube"), {})
    with pytest.raises(ValueError, match="one fps"):
        export_file("lerobot", [left, slow])
    with pytest.raises(ValueError, match="left and right arms separately"):
        export_file("robomimic", [left, right])
    assert len(read_demo_file("both.mcap", export_file("mcap", [left, right, slow]))) == 3


@pytest.mark.parametrize(
    ("name", "data", "message"),
    [
        ("log.mcap", b"\x89MCAP0\r\n" + b"\x00" * 40, "log.mcap: not a readable MCAP log"),
        ("set.hdf5", b"\x89HDF\r\n\x1a\n" + b"\x00" * 40, "set.hdf5: not an HDF5 file"),
        ("nested.zip", None, "a zip inside a zip"),
        ("empty.zip", None, "holds no demo files"),
    ],
)
def test_unreadable_files_are_named(name, data, message):
    if data is None:
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as archive:
            if name == "nested.zip":
                archive.writestr("inner.zip", b"PK")
            else:
                archive.writestr("README.txt/", b"")
        data = buffer.getvalue()
    with pytest.raises(FormatError, match=message):
        read_demo_file(name, data)


def test_an_mcap_without_summary_is_refused_with_what_to_do():
    rows = [rest_posture("left").tolist()] * 3
    with pytest.raises(FormatError, match="no summary"):
        read_demo_file("raw.mcap", foreign_mcap(arm_joint_names("left"), rows, summary=False))
