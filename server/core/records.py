"""The plain file formats of demonstrations and target records (see README, "Data formats").

Readers validate everything they return and raise ``FormatError`` naming the file, the field and
the problem, so that importers can turn any bad file into a clear 4xx answer.
"""

from __future__ import annotations

import csv
import io
import json
import math
import zipfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

from server.core.values import ValueRefused, load_json
from server.robot.kinematics import ARMS, Arm, arm_joint_names, arm_limits, head_limits

DEMO_FORMAT = "teachbench-demo/1"
TARGET_FORMAT = "teachbench-target/1"
LIMIT_TOLERANCE = 0.02  # rad: encoders read slightly past the nominal limits
MIN_RATE_HZ, MAX_RATE_HZ = 1.0, 500.0  # NAOqi samples joints at up to 100 Hz
MAX_DEMO_SECONDS = 30 * 60.0  # a demonstration (or recording) is at most 30 minutes long
MAX_SAMPLES = int(MAX_DEMO_SECONDS * MAX_RATE_HZ)
# Label sizes, the same for every way in (API edits, every import format) and what the database holds.
MAX_TASK_CHARS = 64
MAX_TAG_CHARS = 64
MAX_TAGS = 100
MAX_NOTES_CHARS = 20_000
MAX_SEGMENTS = 500
MAX_META_BYTES = 64 * 1024
STATUSES = ("new", "accepted", "rejected")
SOURCES = ("sim", "robot", "upload")  # where a demo came from


class FormatError(ValueError):
    """A file that does not follow the format; the message names the field and the problem."""

    code = "invalid"


# --- what one import may cost ------------------------------------------------------------------
# A file's bytes on the wire say little about what it unpacks to (a zip of zips, an HDF5 dataset of
# gzip chunks, an MCAP chunk, a parquet page), so every reader charges what it is about to inflate
# or store to one ImportBudget per request before it does so; the first charge over it refuses
# the whole request.

MAX_IMPORT_BYTES = 128 * 2**20  # unpacked, in all: ~3 M samples of CSV text, ~3 M float64 rows
MAX_IMPORT_SAMPLES = 2_000_000  # samples of every demo in one request (a lab's week is ~1 M)
MAX_IMPORT_DEMOS = 10_000
MAX_COMPRESSION_RATIO = 200  # deflate reaches ~1000 on filler; recorded joint angles stay under 20


@dataclass
class ImportBudget:
    """The bytes, samples and demos one request has left to unpack and store."""

    bytes_left: int = MAX_IMPORT_BYTES
    samples_left: int = MAX_IMPORT_SAMPLES
    demos_left: int = MAX_IMPORT_DEMOS

    def take_bytes(self, count: int, where: str) -> None:
        """Charge ``count`` unpacked bytes before they are inflated; FormatError once over budget."""
        if count > self.bytes_left:
            raise FormatError(
                f"{where}: unpacks to more than the {MAX_IMPORT_BYTES >> 20} MB one import may hold in all; "
                "import it in parts"
            )
        self.bytes_left -= count

    def take_samples(self, count: int, where: str) -> None:
        """Charge one demo of ``count`` samples; FormatError once over budget."""
        if count > self.samples_left or self.demos_left < 1:
            raise FormatError(
                f"{where}: more than {MAX_IMPORT_SAMPLES:,} samples or {MAX_IMPORT_DEMOS:,} demos in one import; "
                "import it in parts"
            )
        self.samples_left -= count
        self.demos_left -= 1

    def refuse_declared(self, samples: int, where: str) -> None:
        """Refuse, before anything is parsed, files whose headers already declare more samples
        than the request may store (each is still charged as it is read)."""
        if samples > self.samples_left:
            raise FormatError(
                f"{where}: the files declare {samples:,} samples, more than the {MAX_IMPORT_SAMPLES:,} "
                "one import may hold; import them in parts"
            )

    def take_member(self, info: zipfile.ZipInfo, where: str) -> None:
        """Charge a zip member's declared size (zipfile never inflates past it) before it is read,
        refusing one that inflates like a decompression bomb rather than like data."""
        unpacked, packed = info.file_size, max(info.compress_size, 1)
        if unpacked > 1_000_000 and unpacked > MAX_COMPRESSION_RATIO * packed:
            raise FormatError(f"{where}: inflates {unpacked / packed:.0f}-fold; refused as a decompression bomb")
        self.take_bytes(unpacked, where)


@dataclass
class DemoRecord:
    arm: Arm
    rate_hz: float
    samples: np.ndarray  # (T,5) radians, joint order of kinematics.ARM_JOINTS
    task: str = "grasp-cube"
    source: str = "upload"
    notes: str = ""
    meta: dict[str, Any] = field(default_factory=dict)


# A demo with what only teachbench keeps (status, tags, segments, demo_id…), as exports carry it.
LabelledDemo = tuple[DemoRecord, dict[str, Any]]


@dataclass
class ObservationRecord:
    cx: float
    cy: float
    head_pitch: float
    head_yaw: float
    image: str | None = None  # path relative to the target file
    detected: bool = True

    @property
    def row(self) -> list[float]:
        """``[cx, cy, head_pitch, head_yaw]``: the observation as the learning library reads it."""
        return [self.cx, self.cy, self.head_pitch, self.head_yaw]


@dataclass
class TargetRecord:
    arm: Arm
    joints: np.ndarray  # (5,) J_T
    observations: list[ObservationRecord]
    notes: str = ""
    meta: dict[str, Any] = field(default_factory=dict)


def validate_arm(value: Any, where: str) -> Arm:
    if value not in ARMS:
        raise FormatError(f"{where}: arm must be 'left' or 'right', got {value!r}")
    return value


def sample_name(row: int, lines: Sequence[int] | None) -> str:
    """How a message names sample ``row``: by the file's line where the file has lines."""
    return f"line {lines[row]}" if lines is not None else f"sample {row}"


def validate_joint_array(
    arm: Arm, values: Any, where: str, show_values: bool = True, lines: Sequence[int] | None = None
) -> np.ndarray:
    """Joint values → float array ``(T,5)``: finite and inside the arm's limits (small tolerance).
    ``show_values=False`` keeps the values out of the message, for binary files: an error must not
    echo bytes a crafted file made the reader fetch. ``lines``: each sample's line in a text file,
    which a message then names."""
    if isinstance(values, list | tuple) and len(values) > MAX_SAMPLES:
        raise FormatError(f"{where}: {len(values)} samples is more than the {MAX_SAMPLES} accepted")
    if isinstance(values, list | tuple):  # name the first ragged row rather than numpy's complaint
        for i, row in enumerate(values):
            if isinstance(row, list | tuple) and len(row) != 5:
                raise FormatError(
                    f"{where}: {sample_name(i, lines)} has {len(row)} joint values, "
                    f"expected 5 ({', '.join(arm_joint_names(arm))})"
                )
    try:
        array = np.atleast_2d(np.asarray(values, dtype=np.float64))
    except (TypeError, ValueError, OverflowError) as exc:
        raise FormatError(f"{where}: joint values are not numbers ({exc})") from None
    if array.ndim != 2 or array.shape[1] != 5:
        raise FormatError(f"{where}: each sample needs exactly 5 joint values, got shape {array.shape}")
    if not np.isfinite(array).all():
        row, col = np.argwhere(~np.isfinite(array))[0]
        value = f" ({array[row, col]})" if show_values else ""
        raise FormatError(f"{where}: {sample_name(row, lines)}, {arm_joint_names(arm)[col]} is not finite{value}")
    check_joint_limits(arm, array, where, show_values, lines)
    return array


def validate_samples(
    arm: Arm, samples: Any, where: str, rate_hz: float, show_values: bool = True, lines: Sequence[int] | None = None
) -> np.ndarray:
    """A demonstration's samples → ``(T,5)`` with 2 ≤ T ≤ 30 min at ``rate_hz``, validated as
    ``validate_joint_array``."""
    check_sample_count(len(samples) if isinstance(samples, list | tuple | np.ndarray) else 0, rate_hz, where)
    array = validate_joint_array(arm, samples, where, show_values, lines)
    if len(array) < 2:
        raise FormatError(f"{where}: a demonstration needs at least 2 samples, got {len(array)}")
    check_sample_count(len(array), rate_hz, where)
    return array


def check_sample_count(count: int, rate_hz: float, where: str) -> None:
    limit = int(MAX_DEMO_SECONDS * rate_hz)
    if count > limit:
        raise FormatError(
            f"{where}: {count} samples at {rate_hz:g} Hz is longer than {MAX_DEMO_SECONDS / 60:g} minutes "
            f"(at most {limit} samples)"
        )


@cache
def tolerated_limits(arm: Arm) -> tuple[np.ndarray, np.ndarray]:
    """``(5,)`` each: the arm's limits widened by ``LIMIT_TOLERANCE`` (read-only, made once)."""
    lower, upper = arm_limits(arm)
    low, high = lower - LIMIT_TOLERANCE, upper + LIMIT_TOLERANCE
    low.flags.writeable = high.flags.writeable = False
    return low, high


def check_joint_limits(
    arm: Arm, q: np.ndarray, where: str, show_values: bool = True, lines: Sequence[int] | None = None
) -> None:
    low, high = tolerated_limits(arm)
    outside = (q < low) | (q > high)
    if outside.any():
        row, col = np.argwhere(outside)[0]
        lower, upper = arm_limits(arm)
        name = arm_joint_names(arm)[col]
        value = f" = {q[row, col]:.4f} rad" if show_values else ""
        raise FormatError(
            f"{where}: {name}{value} at {sample_name(row, lines)} is outside its limits "
            f"[{lower[col]:.4f}, {upper[col]:.4f}]"
        )


def validate_rate(value: Any, where: str) -> float:
    if isinstance(value, bool):  # float(True) is 1.0: a 1 Hz demo nobody meant
        raise FormatError(f"{where}: rate_hz must be a number, got {json.dumps(value)}")
    try:
        rate = float(value)
    except (TypeError, ValueError):
        raise FormatError(f"{where}: rate_hz must be a number, got {value!r}") from None
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:  # also refuses NaN
        raise FormatError(f"{where}: rate_hz must lie in {MIN_RATE_HZ:g}..{MAX_RATE_HZ:g} Hz, got {value!r}")
    return rate


def validate_observation(obs: dict[str, Any], where: str) -> ObservationRecord:
    values = {}
    for key in ("cx", "cy", "head_pitch", "head_yaw"):
        if isinstance(obs.get(key), bool):
            raise FormatError(f"{where}: {key} must be a number, got {json.dumps(obs[key])}")
        try:
            values[key] = float(obs[key])
        except KeyError:
            raise FormatError(f"{where}: missing {key}") from None
        except (TypeError, ValueError):
            raise FormatError(f"{where}: {key} must be a number, got {obs[key]!r}") from None
        if not math.isfinite(values[key]):
            raise FormatError(f"{where}: {key} is not finite")
    for key in ("cx", "cy"):
        if not 0.0 <= values[key] <= 1.0:
            raise FormatError(f"{where}: {key} = {values[key]} must lie in 0..1 (pixel / image size)")
    lower, upper = (bound.tolist() for bound in head_limits())
    for i, key in enumerate(("head_pitch", "head_yaw")):
        if not lower[i] - LIMIT_TOLERANCE <= values[key] <= upper[i] + LIMIT_TOLERANCE:
            raise FormatError(f"{where}: {key} = {values[key]} is outside [{lower[i]:.4f}, {upper[i]:.4f}]")
    return ObservationRecord(**values, image=obs.get("image"), detected=bool(obs.get("detected", True)))


# --- demos -------------------------------------------------------------------------------------


def demo_to_csv(demo: DemoRecord) -> str:
    out = io.StringIO()
    out.write(f"# {DEMO_FORMAT}\n# arm: {demo.arm}\n# rate_hz: {float(demo.rate_hz)!r}\n# task: {demo.task}\n")
    if demo.notes:
        out.write(f"# notes: {json.dumps(demo.notes)}\n")  # one line whatever the notes hold
    for key, value in demo.meta.items():
        out.write(f"# {key}: {json.dumps(value)}\n")
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["time_s", *arm_joint_names(demo.arm)])
    for i, row in enumerate(demo.samples):
        # repr: the shortest text that reads back as the same float, so a round trip is exact.
        writer.writerow([f"{i / demo.rate_hz:.4f}", *(repr(float(v)) for v in row)])
    return out.getvalue()


def demo_to_json(demo: DemoRecord) -> str:
    return json.dumps(
        {
            "format": DEMO_FORMAT,
            "arm": demo.arm,
            "rate_hz": demo.rate_hz,
            "task": demo.task,
            "notes": demo.notes,
            "joints": arm_joint_names(demo.arm),
            "samples": demo.samples.tolist(),  # exact: json writes each float's repr
            "meta": demo.meta,
        }
    )


def _demo_from_fields(
    fields: dict[str, Any],
    samples: Any,
    joints: Any,
    where: str,
    show_values: bool = True,
    lines: Sequence[int] | None = None,
) -> DemoRecord:
    arm = validate_arm(fields.get("arm"), where)
    if isinstance(samples, list) and any(isinstance(v, bool) for row in samples if isinstance(row, list) for v in row):
        raise FormatError(f"{where}: samples hold true or false where angles go")
    if joints is not None and (not isinstance(joints, list) or joints != arm_joint_names(arm)):
        raise FormatError(f"{where}: joints must be the list {arm_joint_names(arm)}, got {joints!r:.200}")
    rate = validate_rate(fields.get("rate_hz"), where)
    demo = DemoRecord(arm, rate, samples, fields.get("task") or "grasp-cube", notes=fields.get("notes") or "")
    demo.meta = fields.get("meta") or {}
    return validate_demo(demo, where, show_values, lines)


def validate_meta(value: Any, where: str) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise FormatError(f"{where}: meta must be an object, got {type(value).__name__}")
    try:
        size = len(json.dumps(value))
    except (TypeError, ValueError, RecursionError):
        raise FormatError(f"{where}: meta must be plain JSON") from None
    if size > MAX_META_BYTES:
        raise FormatError(f"{where}: meta is {size} bytes of JSON, more than {MAX_META_BYTES}")
    return value


def validate_text(value: Any, where: str, field: str, limit: int) -> str:
    """A text label: a string (not an object's repr) of at most ``limit`` characters."""
    if not isinstance(value, str):
        raise FormatError(f"{where}: {field} must be text, got {type(value).__name__}")
    if len(value) > limit:
        raise FormatError(f"{where}: {field} is {len(value)} characters, more than {limit}")
    return value


def validate_demo(
    demo: DemoRecord, where: str, show_values: bool = True, lines: Sequence[int] | None = None
) -> DemoRecord:
    """Every rule an uploaded demo meets, applied to a demo from any reader: arm, rate, samples
    (count for the rate, finite, in limits), task, notes, meta; ``lines``: each sample's line in a
    text file, for the messages."""
    arm = validate_arm(demo.arm, where)
    rate = validate_rate(demo.rate_hz, where)
    return DemoRecord(
        arm=arm,
        rate_hz=rate,
        samples=validate_samples(arm, demo.samples, where, rate, show_values, lines),
        task=validate_text(demo.task, where, "task", MAX_TASK_CHARS) or "grasp-cube",
        source=demo.source,
        notes=validate_text(demo.notes, where, "notes", MAX_NOTES_CHARS),
        meta=validate_meta(demo.meta, where),
    )


def validate_labels(labels: Any, duration_s: float, where: str) -> dict[str, Any]:
    """The labels an import restores (status, tags, segments), checked as the API checks an edit;
    the other keys an export carries (demo_id, target, model_id…) pass as they are: an import
    stores none of them."""
    if not isinstance(labels, dict):
        raise FormatError(f"{where}: labels must be an object, got {type(labels).__name__}")
    out: dict[str, Any] = dict(labels)
    if "status" in labels:
        if labels["status"] not in STATUSES:
            raise FormatError(f"{where}: status must be one of {', '.join(STATUSES)}")
        out["status"] = labels["status"]
    if "tags" in labels:
        tags = labels["tags"]
        if not isinstance(tags, list) or len(tags) > MAX_TAGS:
            raise FormatError(f"{where}: tags must be a list of at most {MAX_TAGS}")
        out["tags"] = [validate_text(t, where, "a tag", MAX_TAG_CHARS) for t in tags]
    if "recorded_by" in labels:  # who recorded it where it was exported: kept in the new demo's meta
        out["recorded_by"] = validate_text(labels["recorded_by"], where, "recorded_by", 64)
    if "segments" in labels:
        segments = labels["segments"]
        if not isinstance(segments, list) or len(segments) > MAX_SEGMENTS:
            raise FormatError(f"{where}: segments must be a list of at most {MAX_SEGMENTS}")
        out["segments"] = [_segment(s, duration_s, f"{where}: segment {i}") for i, s in enumerate(segments)]
    return out


def _segment(value: Any, duration_s: float, where: str) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise FormatError(f"{where}: must be an object with name, start_s and end_s")
    name = validate_text(value.get("name"), where, "name", MAX_TAG_CHARS)
    try:
        start, end = float(value["start_s"]), float(value["end_s"])
    except (KeyError, TypeError, ValueError):
        raise FormatError(f"{where}: start_s and end_s must be numbers") from None
    # A little slack past the end: a segment's end is often rounded up to the last sample's time.
    if not (name and 0 <= start < end <= duration_s + 1.0):
        raise FormatError(f"{where}: needs a name and 0 ≤ start_s < end_s ≤ the demo's {duration_s:.2f} s")
    return {"name": name, "start_s": start, "end_s": end}


def _load_json(text: str, where: str) -> Any:
    """A file's JSON, held to the API's rules for values (``server.core.values``)."""
    try:
        return load_json(text, ())
    except ValueRefused as refused:
        place = ".".join(map(str, refused.loc))
        raise FormatError(f"{where}: {place + ': ' if place else ''}{refused.problem}") from None


def _json_or_text(value: str) -> Any:
    try:
        return json.loads(value)
    except (json.JSONDecodeError, RecursionError):
        return value


def parse_demo_csv(text: str, where: str) -> DemoRecord:
    header: dict[str, Any] = {}
    meta: dict[str, Any] = {}
    body, numbers = [], []  # the lines with CSV rows, and where each is in the file (from 1)
    for number, line in enumerate(text.splitlines(), start=1):
        if line.startswith("#"):
            key, sep, value = line[1:].partition(":")
            if sep:
                key, value = key.strip(), value.strip()
                if key in ("arm", "rate_hz", "task"):
                    header[key] = value
                elif key == "notes":
                    header[key] = _json_or_text(value)
                else:
                    meta[key] = _json_or_text(value)
        elif line.strip():
            body.append(line)
            numbers.append(number)
    if len(body) > MAX_SAMPLES + 1:
        raise FormatError(f"{where}: {len(body) - 1} samples is more than the {MAX_SAMPLES} accepted")
    try:
        rows = list(csv.reader(body))
    except csv.Error as exc:  # e.g. a field longer than the csv module's limit
        raise FormatError(f"{where}: not readable CSV ({exc})") from None
    if not rows:
        raise FormatError(f"{where}: no column header and no samples")
    columns, data = rows[0], rows[1:]
    joints = columns[1:] if columns and columns[0] == "time_s" else columns
    samples = []
    for row, number in zip(data, numbers[1:], strict=True):
        try:
            samples.append([float(v) for v in (row[1:] if columns[0] == "time_s" else row)])
        except ValueError as exc:
            raise FormatError(f"{where}: line {number}: a value is not a number ({exc})") from None
    header["meta"] = meta
    return _demo_from_fields(header, samples, joints, where, lines=numbers[1:])


def parse_demo_json(text: str, where: str) -> DemoRecord:
    doc = _load_json(text, where)
    if not isinstance(doc, dict) or "samples" not in doc:
        raise FormatError(f"{where}: expected an object with 'arm', 'rate_hz' and 'samples'")
    return _demo_from_fields(doc, doc["samples"], doc.get("joints"), where)


NPZ_SCALARS = ("arm", "rate_hz", "task")
NPZ_TEXTS = ("notes", "meta")  # JSON text, longer than a scalar
MAX_NPZ_TEXT_BYTES = 256 * 1024


def demo_to_npz(demo: DemoRecord) -> bytes:
    buffer = io.BytesIO()
    np.savez_compressed(
        buffer,
        samples=np.asarray(demo.samples, np.float64),
        arm=np.array(demo.arm),
        rate_hz=np.array(float(demo.rate_hz)),
        task=np.array(demo.task),
        # JSON text: numpy's unicode arrays would drop trailing NUL characters.
        notes=np.array(json.dumps(demo.notes)),
        meta=np.array(json.dumps(demo.meta)),
    )
    return buffer.getvalue()


# What reading a broken NPZ raises; NotImplementedError is zipfile's answer to a compression
# method it cannot inflate.
UNREADABLE_NPZ = (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, NotImplementedError)


def _npy_header(member, where: str) -> tuple[tuple[int, ...], np.dtype]:
    """The shape and dtype an .npy stream declares, read before any of its data."""
    version = np.lib.format.read_magic(member)
    if version == (1, 0):
        shape, _, dtype = np.lib.format.read_array_header_1_0(member)
    elif version == (2, 0):
        shape, _, dtype = np.lib.format.read_array_header_2_0(member)
    else:
        raise FormatError(f"{where}: .npy format version {version} is not supported")
    return shape, dtype


def declared_npz_samples(data: bytes) -> int:
    """How many samples an NPZ demo's ``samples`` header declares, read without inflating the
    array (0 when it declares none readable: its reader then refuses it, or charges what it reads)."""
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive, archive.open("samples.npy") as member:
            shape, _ = _npy_header(member, "samples")
    except (KeyError, FormatError, *UNREADABLE_NPZ):
        return 0
    return int(shape[0]) if len(shape) == 2 and shape[0] > 0 else 0


def _npz_members(data: bytes, where: str, budget: ImportBudget) -> dict[str, np.ndarray]:
    """The demo's arrays from NPZ bytes, each member's declared dtype and shape checked before it
    is inflated: a small archive cannot make us allocate gigabytes, and pickles are refused."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise FormatError(f"{where}: not an NPZ archive (an .npz file is a zip of .npy arrays)") from None
    arrays = {}
    with archive:
        for info in archive.infolist():
            name = info.filename.removesuffix(".npy")
            if name not in (*NPZ_SCALARS, *NPZ_TEXTS, "samples"):
                continue
            budget.take_member(info, f"{where}: {name}")
            try:
                with archive.open(info) as member:
                    shape, dtype = _npy_header(member, f"{where}: {name}")
                    if dtype.hasobject:
                        raise FormatError(f"{where}: {name}: object arrays (pickles) are refused")
                    size = int(np.prod(shape, dtype=np.int64)) if shape else 1
                    if name == "samples":
                        if dtype.kind not in "fiu" or len(shape) != 2 or shape[1] != 5:
                            raise FormatError(f"{where}: samples must be numbers of shape (T, 5), got {dtype} {shape}")
                        if shape[0] > MAX_SAMPLES:
                            raise FormatError(f"{where}: {shape[0]} samples is more than the {MAX_SAMPLES} accepted")
                    elif size != 1 or dtype.itemsize > (MAX_NPZ_TEXT_BYTES if name in NPZ_TEXTS else 1024):
                        raise FormatError(f"{where}: {name} must be a single short value, got {dtype} {shape}")
                with archive.open(info) as member:
                    arrays[name] = np.lib.format.read_array(member, allow_pickle=False)
            except FormatError:
                raise
            except UNREADABLE_NPZ as exc:
                raise FormatError(f"{where}: {name}: unreadable ({exc})") from None
    return arrays


def parse_demo_npz(data: bytes, where: str, budget: ImportBudget | None = None) -> DemoRecord:
    arrays = _npz_members(data, where, budget or ImportBudget())
    if "samples" not in arrays:
        raise FormatError(f"{where}: the NPZ archive has no 'samples' array")
    fields = {k: arrays[k].item() for k in NPZ_SCALARS if k in arrays}
    for key in NPZ_TEXTS:
        if key in arrays:
            fields[key] = _load_json(str(arrays[key].item()), f"{where}: {key}")
    return _demo_from_fields(fields, arrays["samples"], None, where, show_values=False)


def parse_demo(name: str, data: bytes, budget: ImportBudget | None = None) -> DemoRecord:
    """A demo file's bytes → DemoRecord, by its extension (.csv, .json, .npz)."""
    suffix = Path(name).suffix.lower()
    if suffix == ".npz":
        return parse_demo_npz(data, name, budget)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise FormatError(f"{name}: not UTF-8 text") from None
    if suffix == ".csv":
        return parse_demo_csv(text, name)
    if suffix == ".json":
        return parse_demo_json(text, name)
    raise FormatError(f"{name}: unknown demo format {suffix!r} (expected .csv, .json or .npz)")


# --- targets -----------------------------------------------------------------------------------


def target_to_json(target: TargetRecord) -> str:
    return json.dumps(
        {
            "format": TARGET_FORMAT,
            "arm": target.arm,
            "joints": arm_joint_names(target.arm),
            "joint_values": np.round(target.joints, 6).tolist(),
            "notes": target.notes,
            "observations": [
                {
                    "cx": round(o.cx, 6),
                    "cy": round(o.cy, 6),
                    "head_pitch": round(o.head_pitch, 6),
                    "head_yaw": round(o.head_yaw, 6),
                    "image": o.image,
                    "detected": o.detected,
                }
                for o in target.observations
            ],
            "meta": target.meta,
        },
        indent=1,
    )


def parse_target(text: str, where: str) -> TargetRecord:
    doc = _load_json(text, where)
    if not isinstance(doc, dict):
        raise FormatError(f"{where}: expected a JSON object")
    arm = validate_arm(doc.get("arm"), where)
    joints = validate_joint_array(arm, doc.get("joint_values"), f"{where}: joint_values")
    if joints.shape[0] != 1:
        raise FormatError(f"{where}: joint_values must be one posture of 5 values")
    joints = joints[0]
    observations = doc.get("observations") or []
    if not isinstance(observations, list):
        raise FormatError(f"{where}: observations must be a list")
    return TargetRecord(
        arm=arm,
        joints=joints,
        observations=[validate_observation(o, f"{where}: observation {i}") for i, o in enumerate(observations)],
        notes=str(doc.get("notes") or ""),
        meta=validate_meta(doc.get("meta"), where),
    )


@dataclass
class DataDir:
    demos: list[DemoRecord]
    targets: list[TargetRecord]


def load_data_dir(root: Path) -> DataDir:
    """Every demo (``demos/*.csv|json|npz``) and target (``targets/*.json``) under ``root``."""
    demo_files = sorted(p for p in (root / "demos").glob("*") if p.suffix.lower() in (".csv", ".json", ".npz"))
    target_files = sorted((root / "targets").glob("*.json"))
    if not demo_files and not target_files:
        raise FormatError(f"{root}: no demos/ or targets/ files found")
    return DataDir(
        demos=[parse_demo(p.name, p.read_bytes()) for p in demo_files],
        targets=[parse_target(p.read_text(), p.name) for p in target_files],
    )
