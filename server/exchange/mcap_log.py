"""MCAP logs for Foxglove and the ROS tools: demos (or a model's generated trajectories) as
``sensor_msgs/JointState``-shaped JSON messages on ``/joint_states``.

Episodes follow one another in log time (a second apart), each at its own rate. Per episode a
``teachbench.episode`` metadata record holds its span and what only teachbench keeps (arm, rate,
task, notes, status, tags, segments, the demo's id), so a round trip loses nothing; its status
and tags are also keys of their own there, for Foxglove's metadata panel. Each segment is a
``foxglove.Event`` on ``/teachbench/segments`` (start and end time, its name, the episode and the
demo's id as metadata), which Foxglove shows on its timeline. An episode's grasp target (J_T) goes
on ``/teachbench/target`` and the mouth camera's sightings of the mark on
``/teachbench/observation`` at the episode's start. A foreign log with one arm's five joints on
``/joint_states`` and no teachbench records reads as one demo at its median message rate, with its
``foxglove.Event`` messages (named by a ``name`` or ``label`` key) as segments.
"""

from __future__ import annotations

import base64
import io
import json
import struct
from typing import Any

import lz4.frame
import numpy as np
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from server.core.records import (
    MAX_SAMPLES,
    DemoRecord,
    FormatError,
    ImportBudget,
    LabelledDemo,
    validate_arm,
    validate_meta,
    validate_rate,
    validate_samples,
)
from server.robot.kinematics import ARMS, arm_joint_names, as_arm

JOINT_STATES = "/joint_states"
TARGET_TOPIC = "/teachbench/target"
OBSERVATION_TOPIC = "/teachbench/observation"
CAMERA_TOPIC = "/camera/mouth/compressed"  # Pepper's CameraBottom, the one the thesis used
SEGMENTS_TOPIC = "/teachbench/segments"
EVENT_SCHEMA_NAME = "foxglove.Event"
EPISODE_RECORD = "teachbench.episode"
GAP_NS = 1_000_000_000

JOINT_STATE_SCHEMA = {
    "title": "sensor_msgs/JointState",
    "type": "object",
    "properties": {
        "header": {
            "type": "object",
            "properties": {
                "stamp": {
                    "type": "object",
                    "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
                },
                "frame_id": {"type": "string"},
            },
        },
        "name": {"type": "array", "items": {"type": "string"}},
        "position": {"type": "array", "items": {"type": "number"}},
        "velocity": {"type": "array", "items": {"type": "number"}},
        "effort": {"type": "array", "items": {"type": "number"}},
    },
}
TARGET_SCHEMA = {
    "title": "teachbench/GraspTarget",
    "type": "object",
    "properties": {
        "arm": {"type": "string"},
        "target_id": {"type": ["integer", "null"]},
        "name": {"type": "array", "items": {"type": "string"}},
        "position": {"type": "array", "items": {"type": "number"}},
    },
}
OBSERVATION_SCHEMA = {
    "title": "teachbench/MarkObservation",
    "type": "object",
    "properties": {
        "cx": {"type": "number", "description": "the mark's centre in the mouth camera, pixels"},
        "cy": {"type": "number"},
        "head_pitch": {"type": "number", "description": "rad"},
        "head_yaw": {"type": "number"},
        "detected": {"type": "boolean"},
    },
}


IMAGE_SCHEMA = {  # Foxglove's CompressedImage; bytes travel base64-encoded in JSON
    "title": "foxglove.CompressedImage",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}},
        },
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}


_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer", "minimum": 0}},
}
EVENT_SCHEMA = {  # Foxglove's Event (docs.foxglove.dev, SDK schemas): a span of log time
    "title": EVENT_SCHEMA_NAME,
    "type": "object",
    "properties": {
        "start_time": {**_TIME, "description": "Event start time (inclusive)"},
        "end_time": {**_TIME, "description": "Event end time (inclusive)"},
        "metadata": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {"key": {"type": "string"}, "value": {"type": "string"}},
                "required": ["key", "value"],
            },
        },
    },
    "required": ["start_time", "end_time"],
}


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def write_mcap(demos: list[LabelledDemo]) -> bytes:
    """One MCAP log of ``demos`` in turn. A label ``target`` ({id, joints (5,), observations:
    [{cx, cy, head_pitch, head_yaw, detected, png?}]}) is published on the target and observation
    topics, and each sighting's image (``png`` bytes) on the camera topic."""
    if not demos:
        raise ValueError("nothing to export: no demos match")
    buffer = io.BytesIO()
    writer = Writer(buffer, compression=CompressionType.ZSTD)
    writer.start(profile="", library="teachbench")
    channels = {}
    for topic, schema in (
        (JOINT_STATES, JOINT_STATE_SCHEMA),
        (TARGET_TOPIC, TARGET_SCHEMA),
        (OBSERVATION_TOPIC, OBSERVATION_SCHEMA),
        (CAMERA_TOPIC, IMAGE_SCHEMA),
        (SEGMENTS_TOPIC, EVENT_SCHEMA),
    ):
        schema_id = writer.register_schema(str(schema["title"]), "jsonschema", json.dumps(schema).encode())
        channels[topic] = writer.register_channel(topic, "json", schema_id)
    sequence = 0

    def publish(topic: str, ns: int, message: dict[str, Any]) -> None:
        nonlocal sequence
        writer.add_message(channels[topic], ns, json.dumps(message).encode(), ns, sequence)
        sequence += 1

    start = 0
    for index, (demo, labels) in enumerate(demos):
        names = arm_joint_names(demo.arm)
        times = start + np.round(np.arange(len(demo.samples)) * 1e9 / demo.rate_hz).astype(np.int64)
        target = labels.get("target")
        if target:
            publish(
                TARGET_TOPIC,
                start,
                {"arm": demo.arm, "target_id": target.get("id"), "name": names, "position": target["joints"]},
            )
            for observation in target.get("observations", []):
                publish(OBSERVATION_TOPIC, start, {k: v for k, v in observation.items() if k != "png"})
                if "png" in observation:
                    image = base64.b64encode(observation["png"]).decode()
                    frame = {"timestamp": _stamp(start), "frame_id": "CameraBottom", "data": image, "format": "png"}
                    publish(CAMERA_TOPIC, start, frame)
        for ns, row in zip(times.tolist(), demo.samples.tolist(), strict=True):
            header = {"stamp": _stamp(ns), "frame_id": ""}
            publish(JOINT_STATES, ns, {"header": header, "name": names, "position": row, "velocity": [], "effort": []})
        for segment in labels.get("segments") or []:
            begin, end = (start + round(segment[k] * 1e9) for k in ("start_s", "end_s"))
            about = {"name": segment["name"], "episode": str(index)}
            if labels.get("demo_id") is not None:
                about["demo_id"] = str(labels["demo_id"])
            metadata = [{"key": k, "value": v} for k, v in about.items()]
            publish(SEGMENTS_TOPIC, begin, {"start_time": _stamp(begin), "end_time": _stamp(end), "metadata": metadata})
        episode = {
            "index": str(index),
            "start_ns": str(start),
            "end_ns": str(int(times[-1])),
            "arm": demo.arm,
            "rate_hz": repr(float(demo.rate_hz)),
            "task": demo.task,
            "notes": demo.notes,
            "meta": json.dumps(demo.meta),
            "labels": json.dumps({k: v for k, v in labels.items() if k != "target"}),
            "status": str(labels.get("status") or ""),
            "recorded_by": str(labels.get("recorded_by") or ""),
            "tags": ", ".join(labels.get("tags") or []),
        }
        writer.add_metadata(EPISODE_RECORD, episode)
        start = int(times[-1]) + GAP_NS
    writer.finish()
    return buffer.getvalue()


def _positions(messages: list[tuple[int, dict]], arm: str, where: str) -> list[list[Any]]:
    """The arm's five joints, by name, from JointState messages."""
    names = arm_joint_names(as_arm(arm))
    rows = []
    for i, (_, message) in enumerate(messages):
        try:
            by_name = dict(zip(message["name"], message["position"], strict=True))
            rows.append([by_name[n] for n in names])
        except (KeyError, TypeError, ValueError):
            raise FormatError(
                f"{where}: {JOINT_STATES} message {i} lacks the {arm} arm's joints {names} "
                "(name and position lists of equal length)"
            ) from None
    return rows


def _foreign_episode(messages: list[tuple[int, dict]], where: str) -> dict[str, str]:
    """What a log without teachbench records says of its one demo: the arm whose joints it carries,
    the median rate."""
    present = set(messages[0][1].get("name") or []) if messages else set()
    arms = [a for a in ARMS if set(arm_joint_names(a)) <= present]
    if len(arms) != 1:
        found = "both arms'" if arms else "neither arm's"
        raise FormatError(f"{where}: {JOINT_STATES} carries {found} five joints; teachbench takes one arm per demo")
    steps = np.diff([ns for ns, _ in messages])
    if len(steps) == 0 or np.median(steps) <= 0:
        raise FormatError(f"{where}: {JOINT_STATES} needs at least 2 messages at increasing log times")
    rate = round(1e9 / float(np.median(steps)), 3)
    return {"arm": arms[0], "rate_hz": repr(rate), "start_ns": "0", "end_ns": str(messages[-1][0])}


def _event_segments(reader: Any, summary: Any, first_ns: int, last_ns: int, where: str) -> list[dict]:
    """A foreign log's ``foxglove.Event`` messages (any topic, JSON) named by a ``name`` or
    ``label`` metadata key, as segments of its one demo: seconds from its first joint state,
    clipped to the demo's span."""
    event_schemas = {i for i, schema in summary.schemas.items() if schema.name == EVENT_SCHEMA_NAME}
    topics = [
        c.topic for c in summary.channels.values() if c.schema_id in event_schemas and c.message_encoding == "json"
    ]
    if not topics:
        return []
    try:
        messages = [(c.topic, m.data) for _, c, m in reader.iter_messages(topics=topics, log_time_order=False)]
    except (McapError, ValueError, EOFError, KeyError, RecursionError) as error:
        raise FormatError(f"{where}: unreadable MCAP messages ({error})") from None
    out = []
    for topic, data in messages:
        try:
            event = json.loads(data)
            begin, end = (
                int(event[k]["sec"]) * 1_000_000_000 + int(event[k]["nsec"]) for k in ("start_time", "end_time")
            )
            about = {kv["key"]: kv["value"] for kv in event.get("metadata") or []}
        except (KeyError, TypeError, ValueError, AttributeError, RecursionError):
            raise FormatError(
                f"{where}: a {EVENT_SCHEMA_NAME} on {topic} needs start_time and end_time "
                "({sec, nsec}) and metadata of {key, value}"
            ) from None
        name = about.get("name") or about.get("label")
        begin, end = max(begin, first_ns), min(end, last_ns)
        if isinstance(name, str) and name and end > begin:
            out.append({"name": name, "start_s": (begin - first_ns) / 1e9, "end_s": (end - first_ns) / 1e9})
    return sorted(out, key=lambda segment: segment["start_s"])


def charge_chunks(data: bytes, where: str, budget: ImportBudget) -> None:
    """Walk every record of the log (chunk indexes or not) and charge each chunk's declared size
    to ``budget``, checking that it inflates to no more than it declares, before the reader
    inflates any: a chunk's header is the only size the format gives, and lz4 does not bound
    itself by it."""
    try:
        for record in StreamReader(io.BytesIO(data), emit_chunks=True, record_size_limit=len(data)).records:
            if not isinstance(record, Chunk):
                continue
            declared = record.uncompressed_size
            budget.take_bytes(declared, f"{where}: a chunk")
            if record.compression == "zstd":
                inflated = len(zstandard.ZstdDecompressor().stream_reader(io.BytesIO(record.data)).read(declared + 1))
            elif record.compression == "lz4":
                inflated = len(lz4.frame.LZ4FrameDecompressor().decompress(record.data, max_length=declared + 1))
            elif record.compression == "":
                inflated = len(record.data)
            else:
                raise FormatError(f"{where}: chunk compression {record.compression!r} is not zstd, lz4 or none")
            if inflated > declared:
                raise FormatError(f"{where}: a chunk inflates past the {declared} bytes it declares")
    except FormatError:
        raise
    except (McapError, ValueError, EOFError, KeyError, RuntimeError, struct.error, zstandard.ZstdError) as error:
        raise FormatError(f"{where}: not a readable MCAP log ({error})") from None


def read_mcap(data: bytes, where: str, budget: ImportBudget | None = None) -> list[LabelledDemo]:
    """The demos of an MCAP log (see the module's docstring); FormatError naming what does not fit.
    Every chunk is charged to ``budget`` before any is inflated."""
    charge_chunks(data, where, ImportBudget() if budget is None else budget)
    try:
        reader = make_reader(io.BytesIO(data))
        summary = reader.get_summary()
    except (McapError, ValueError, EOFError, KeyError) as error:
        raise FormatError(f"{where}: not a readable MCAP log ({error})") from None
    if summary is None or summary.statistics is None:
        raise FormatError(f"{where}: the MCAP log has no summary; re-index it (mcap recover) first")
    if summary.statistics.message_count > MAX_SAMPLES * 4:
        raise FormatError(f"{where}: {summary.statistics.message_count} messages is more than accepted")
    try:
        episodes = [dict(m.metadata) for m in reader.iter_metadata() if m.name == EPISODE_RECORD]
        messages = []
        # File order, then one stable sort: the reader's own log-time merge costs more than the parsing.
        for _, channel, message in reader.iter_messages(topics=[JOINT_STATES], log_time_order=False):
            if channel.message_encoding != "json":
                raise FormatError(f"{where}: {JOINT_STATES} is {channel.message_encoding!r}-encoded, not JSON")
            messages.append((message.log_time, json.loads(message.data)))
    except FormatError:
        raise
    except (McapError, ValueError, EOFError, KeyError, RecursionError) as error:
        raise FormatError(f"{where}: unreadable MCAP messages ({error})") from None
    order = np.argsort(np.array([ns for ns, _ in messages], dtype=np.int64), kind="stable")
    messages = [messages[k] for k in order]
    times = np.array([ns for ns, _ in messages], dtype=np.int64)
    if not episodes:
        foreign = _foreign_episode(messages, where)
        segments = _event_segments(reader, summary, int(times[0]), int(times[-1]), where)
        episodes = [{**foreign, "labels": json.dumps({"segments": segments} if segments else {})}]
    out = []
    for i, episode in enumerate(sorted(episodes, key=lambda e: int(e.get("start_ns", 0)))):
        here = f"{where}: episode {i}"
        try:
            first, last = int(episode["start_ns"]), int(episode["end_ns"])
            labels = json.loads(episode.get("labels", "{}"))
            meta = validate_meta(json.loads(episode.get("meta", "{}")), here)
        except (KeyError, ValueError, RecursionError):
            raise FormatError(f"{here}: its {EPISODE_RECORD} record is malformed") from None
        arm = validate_arm(episode.get("arm"), here)
        rate = validate_rate(episode.get("rate_hz"), here)
        span = messages[np.searchsorted(times, first, "left") : np.searchsorted(times, last, "right")]
        samples = validate_samples(arm, _positions(span, arm, here), here, rate, show_values=False)
        demo = DemoRecord(
            arm, rate, samples, episode.get("task") or "grasp-cube", "upload", episode.get("notes", ""), meta
        )
        out.append((demo, labels if isinstance(labels, dict) else {}))
    return out
