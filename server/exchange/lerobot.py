"""LeRobot datasets (codebase v3.1, or v3.0 for readers that predate v3.1's language columns),
written and read with pyarrow in the layout ``lerobot`` itself writes (``meta/info.json``,
``meta/stats.json``, ``meta/tasks.parquet``, ``meta/episodes/chunk-000/file-000.parquet``,
``data/chunk-000/file-000.parquet``).

One episode per demo: ``observation.state`` = the arm's five joint angles (float32, NAOqi's names),
``action`` = the next sample's angles (the last sample's own at the end), ``fps`` = the demos'
rate. The review reaches LeRobot's own readers too: ``next.success`` (LeRobot's per-frame feature)
is true on the last frame of an accepted demo, each episode's row carries its ``status`` and
``tags``, and the segments are subtasks. In v3.1 they are ``language_persistent`` rows of style
``subtask`` (LeRobot's ``lerobot.datasets.language`` schema: a row becomes active at its
``timestamp`` and stays so until the next; a row without content ends a segment that a gap
follows), the same list on every frame of the episode, beside an empty ``language_events``. In
v3.0 they are the per-frame ``subtask_index`` into ``meta/subtasks.parquet`` that lerobot 0.4
reads (the name ``""`` where no segment is). All of it, and what LeRobot has no field for (arm,
notes, the demo's id), also goes into ``meta/teachbench.json`` beside LeRobot's files, which its
loader ignores, so a round trip through the format loses nothing: overlapping segments, which a
subtask timeline cannot hold, included. Subtasks edited by another tool (LeRobot's visualizer
writes the language columns back) win over that file's segments. A dataset someone else wrote,
without that file, has its episodes that reach ``next.success`` read as accepted and its
subtasks as segments.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from server.core.records import FormatError, ImportBudget, validate_rate, validate_samples
from server.core.values import ValueRefused, load_json
from server.robot.kinematics import ARMS, Arm, arm_joint_names

VERSIONS = ("v3.1", "v3.0")  # what we write and read; v3.1 is the default
DATA_FILE = "data/chunk-000/file-000.parquet"
EPISODES_FILE = "meta/episodes/chunk-000/file-000.parquet"
SUBTASKS_FILE = "meta/subtasks.parquet"
OURS = "meta/teachbench.json"
SIDECAR_FORMAT = "teachbench-lerobot-extra/1"  # meta/teachbench.json's version: a new layout gets /2
QUANTILES = (0.01, 0.10, 0.50, 0.90, 0.99)
INDEX_COLUMNS = ("frame_index", "episode_index", "index", "task_index")
SUCCESS = "next.success"
PERSISTENT, EVENTS = "language_persistent", "language_events"
SUBTASK_INDEX = "subtask_index"
NO_SUBTASK = ""  # v3.0's subtask name for the frames outside every segment


def _language_types(json_type: pa.DataType) -> tuple[pa.DataType, pa.DataType]:
    """lerobot.datasets.language's column types (``language_persistent``, ``language_events``):
    a persistent row has its own timestamp, an event row sits on the frame where it fires."""
    fields = [
        pa.field("role", pa.string(), nullable=False),
        pa.field("content", pa.string()),
        pa.field("style", pa.string()),
        pa.field("camera", pa.string()),
        pa.field("tool_calls", pa.list_(json_type)),
    ]
    persistent = [*fields[:3], pa.field("timestamp", pa.float32(), nullable=False), *fields[3:]]
    return pa.list_(pa.struct(persistent)), pa.list_(pa.struct(fields))


PERSISTENT_TYPE, EVENTS_TYPE = _language_types(pa.json_())
# pyarrow builds the JSON extension type from Python values only by a cast from its text storage.
_PERSISTENT_TEXT, _EVENTS_TEXT = _language_types(pa.string())
LANGUAGE_FEATURE = {"dtype": "language", "shape": [1], "names": None}


@dataclass
class Episode:
    """One demo as LeRobot sees it, plus what only teachbench keeps."""

    arm: Arm
    samples: np.ndarray  # (T,5) rad
    task: str
    extra: dict = field(default_factory=dict)  # status, tags, notes, segments, demo_id…


def _stats(values: np.ndarray) -> dict[str, list]:
    """LeRobot's per-feature statistics of ``values`` ``(N,)`` or ``(N,D)``."""
    values = values.reshape(len(values), -1)
    integer = np.issubdtype(values.dtype, np.integer)
    as_float = values.astype(np.float64)
    out: dict[str, list] = {
        "min": (values.min(axis=0) if integer else as_float.min(axis=0)).tolist(),
        "max": (values.max(axis=0) if integer else as_float.max(axis=0)).tolist(),
        "mean": as_float.mean(axis=0).tolist(),
        "std": as_float.std(axis=0).tolist(),
        "count": [len(values)],
    }
    for q, values_at in zip(QUANTILES, np.quantile(as_float, QUANTILES, axis=0), strict=True):
        out[f"q{round(q * 100):02d}"] = values_at.tolist()
    return out


def subtask_rows(segments: list[dict]) -> list[dict]:
    """One episode's segments as v3.1 ``language_persistent`` subtask rows, by time: a row with
    the name at each start, and one without content at an end that no segment starts at."""
    ordered = sorted(segments, key=lambda segment: (segment["start_s"], segment["end_s"]))
    rows = []
    for k, segment in enumerate(ordered):
        rows.append(_subtask_row(segment["start_s"], segment["name"]))
        following = ordered[k + 1]["start_s"] if k + 1 < len(ordered) else None
        if following is None or following > segment["end_s"]:
            rows.append(_subtask_row(segment["end_s"], None))
    return rows


def _subtask_row(timestamp: float, content: str | None) -> dict:
    return {"role": "assistant", "content": content, "style": "subtask", "timestamp": float(np.float32(timestamp))}


def active_subtasks(rows: list[dict], frames: int, fps: float) -> list[str | None]:
    """The subtask active at each of ``frames`` frames (LeRobot's ``active_at``: the last row at
    or before the frame's timestamp), None where none is; ``rows`` are subtask rows by time."""
    stamps = np.array([row["timestamp"] for row in rows], np.float32)
    at = np.searchsorted(stamps, _frame_times(frames, fps), side="right") - 1
    return [rows[k]["content"] if k >= 0 else None for k in at]


def _frame_times(frames: int, fps: float) -> np.ndarray:
    """``(T,)`` float32, as the data file's ``timestamp`` column holds them."""
    return (np.arange(frames) / fps).astype(np.float32)


def _columns(episodes: list[Episode], task_index: dict[str, int], fps: float) -> dict[str, np.ndarray]:
    state = np.concatenate([e.samples for e in episodes]).astype(np.float32)
    action = np.concatenate([np.vstack([e.samples[1:], e.samples[-1:]]) for e in episodes]).astype(np.float32)
    frame = np.concatenate([np.arange(len(e.samples)) for e in episodes]).astype(np.int64)
    return {
        "observation.state": state,
        "action": action,
        "timestamp": (frame / fps).astype(np.float32),
        "frame_index": frame,
        "episode_index": np.concatenate([np.full(len(e.samples), i) for i, e in enumerate(episodes)]).astype(np.int64),
        "index": np.arange(len(state), dtype=np.int64),
        "task_index": np.concatenate([np.full(len(e.samples), task_index[e.task]) for e in episodes]).astype(np.int64),
        SUCCESS: np.concatenate([_success(e) for e in episodes]),
    }


def _subtask_columns(
    episodes: list[Episode], fps: float, version: str
) -> tuple[dict[str, np.ndarray], dict[str, pa.Array], list[str]]:
    """The segments as subtasks: (numeric columns, language columns, v3.0's subtask names)."""
    rows = [subtask_rows(e.extra.get("segments") or []) for e in episodes]
    if version == "v3.1":
        persistent = [episode_rows for e, episode_rows in zip(episodes, rows, strict=True) for _ in e.samples]
        events: list[list] = [[] for e in episodes for _ in e.samples]
        language = {
            PERSISTENT: pa.array(persistent, _PERSISTENT_TEXT).cast(PERSISTENT_TYPE),
            EVENTS: pa.array(events, _EVENTS_TEXT).cast(EVENTS_TYPE),
        }
        return {}, language, []
    if not any(rows):
        return {}, {}, []
    active = [
        name or NO_SUBTASK
        for e, episode_rows in zip(episodes, rows, strict=True)
        for name in active_subtasks(episode_rows, len(e.samples), fps)
    ]
    names = list(dict.fromkeys(active))
    index = {name: i for i, name in enumerate(names)}
    return {SUBTASK_INDEX: np.array([index[name] for name in active], np.int64)}, {}, names


def _success(episode: Episode) -> np.ndarray:
    """``(T,)`` LeRobot's ``next.success``: the task is done at the last frame of a demo the
    reviewer accepted (its grasp), and nowhere else, nor in a demo not (yet) accepted."""
    success = np.zeros(len(episode.samples), bool)
    success[-1] = episode.extra.get("status") == "accepted"
    return success


def _table(columns: dict[str, np.ndarray], language: dict[str, pa.Array]) -> pa.Table:
    arrays = {}
    for name, values in columns.items():
        if values.ndim == 2:
            arrays[name] = pa.FixedSizeListArray.from_arrays(pa.array(values.ravel()), values.shape[1])
        else:
            arrays[name] = pa.array(values)
    return pa.table({**arrays, **language})


def _write_names(path: Path, index_column: str, names: list[str]) -> None:
    """``meta/tasks.parquet`` or ``meta/subtasks.parquet`` as LeRobot reads them with pandas: the
    name is the frame's index."""
    table = pa.table(
        {index_column: pa.array(range(len(names)), pa.int64()), "__index_level_0__": pa.array(names, pa.large_string())}
    )
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [],
        "columns": [
            {"name": index_column, "field_name": index_column, "pandas_type": "int64", "numpy_type": "int64"},
            {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object"},
        ],
    }
    pq.write_table(table.replace_schema_metadata({"pandas": json.dumps(pandas_meta)}), path)


def write_lerobot(out_dir: Path, episodes: list[Episode], fps: float, version: str = "v3.1") -> None:
    """A LeRobot dataset (``version`` v3.1 or v3.0) of ``episodes`` (one arm, one rate) in
    ``out_dir``; ValueError when they mix arms (the state's joint names differ) or are empty."""
    if version not in VERSIONS:
        raise ValueError(f"LeRobot codebase version {version!r}: one of {', '.join(VERSIONS)}")
    if not episodes:
        raise ValueError("nothing to export: no demos match")
    arms = sorted({e.arm for e in episodes})
    if len(arms) > 1:
        raise ValueError("a LeRobot dataset has one joint list: export the left and right arms separately")
    names = arm_joint_names(arms[0])
    tasks = list(dict.fromkeys(e.task for e in episodes))
    task_index = {task: i for i, task in enumerate(tasks)}
    subtask_index, language, subtasks = _subtask_columns(episodes, fps, version)
    columns = _columns(episodes, task_index, fps) | subtask_index
    (out_dir / "data/chunk-000").mkdir(parents=True, exist_ok=True)
    (out_dir / "meta/episodes/chunk-000").mkdir(parents=True, exist_ok=True)
    pq.write_table(_table(columns, language), out_dir / DATA_FILE)

    vector = {"dtype": "float32", "shape": [5], "names": names}
    scalar = {"shape": [1], "names": None}
    info = {
        "codebase_version": version,
        "robot_type": "pepper",
        "total_episodes": len(episodes),
        "total_frames": len(columns["index"]),
        "total_tasks": len(tasks),
        "chunks_size": 1000,
        "data_files_size_in_mb": 100,
        "video_files_size_in_mb": 200,
        "fps": int(fps) if float(fps).is_integer() else fps,
        "splits": {"train": f"0:{len(episodes)}"},
        "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
        "video_path": None,
        "features": {
            "observation.state": vector,
            "action": dict(vector),
            "timestamp": {"dtype": "float32", **scalar},
            **{name: {"dtype": "int64", **scalar} for name in (*INDEX_COLUMNS, *subtask_index)},
            SUCCESS: {"dtype": "bool", **scalar},
            **{name: dict(LANGUAGE_FEATURE) for name in language},
        },
    }
    (out_dir / "meta/info.json").write_text(json.dumps(info, indent=4))
    # Statistics of every numeric feature; LeRobot keeps none of text (tasks, language rows).
    (out_dir / "meta/stats.json").write_text(json.dumps({k: _stats(v) for k, v in columns.items()}, indent=4))
    _write_names(out_dir / "meta/tasks.parquet", "task_index", tasks)
    if subtasks:
        _write_names(out_dir / SUBTASKS_FILE, SUBTASK_INDEX, subtasks)

    rows: dict[str, list] = {
        "episode_index": [],
        "tasks": [],
        "length": [],
        "data/chunk_index": [],
        "data/file_index": [],
        "dataset_from_index": [],
        "dataset_to_index": [],
        "status": [],
        "tags": [],
    }
    start = 0
    for i, episode in enumerate(episodes):
        end = start + len(episode.samples)
        for key, value in (
            ("episode_index", i),
            ("tasks", [episode.task]),
            ("length", len(episode.samples)),
            ("data/chunk_index", 0),
            ("data/file_index", 0),
            ("dataset_from_index", start),
            ("dataset_to_index", end),
            ("status", episode.extra.get("status")),
            ("tags", list(episode.extra.get("tags") or [])),
        ):
            rows[key].append(value)
        for feature, values in columns.items():
            for stat, value in _stats(values[start:end]).items():
                rows.setdefault(f"stats/{feature}/{stat}", []).append(value)
        start = end
    rows["meta/episodes/chunk_index"] = [0] * len(episodes)
    rows["meta/episodes/file_index"] = [0] * len(episodes)
    table = pa.table(rows)
    tags = pa.array(rows["tags"], pa.list_(pa.string()))  # a list column even when every list is empty
    pq.write_table(table.set_column(table.schema.get_field_index("tags"), "tags", tags), out_dir / EPISODES_FILE)
    ours = {"format": SIDECAR_FORMAT, "episodes": [{"arm": e.arm, **e.extra} for e in episodes]}
    (out_dir / OURS).write_text(json.dumps(ours, indent=1))


def read_lerobot(
    directory: Path, budget: ImportBudget | None = None, where: str | None = None
) -> tuple[float, list[Episode]]:
    """The fps and the episodes of a LeRobot v3.1 or v3.0 dataset (ours or anyone's with a Pepper
    arm's five joints as ``observation.state``); FormatError naming what does not fit (the dataset
    as ``where``, default its directory: an unpacked upload's temporary folder is nobody's
    business). Each parquet file's declared size and rows are charged to ``budget`` before it is
    read."""
    budget = ImportBudget() if budget is None else budget
    where = where or str(directory)
    info = _json_file(directory, where, "meta/info.json", "not a LeRobot dataset")
    if not isinstance(info, dict):
        raise FormatError(f"{where}: meta/info.json must be an object")
    if info.get("codebase_version") not in VERSIONS:
        raise FormatError(
            f"{where}: LeRobot codebase_version {info.get('codebase_version')!r:.40}, "
            f"expected one of {', '.join(VERSIONS)}"
        )
    features = info.get("features")
    features = features if isinstance(features, dict) else {}
    state = features.get("observation.state")
    names = state.get("names") if isinstance(state, dict) else None
    arm = next((a for a in ARMS if isinstance(names, list) and names == arm_joint_names(a)), None)
    if arm is None:
        raise FormatError(f"{where}: observation.state is {names!r:.200}, not a Pepper arm's five joints")
    fps = validate_rate(info.get("fps"), f"{where}: meta/info.json fps")
    task_of = _names_by_index(directory, where, "meta/tasks.parquet", "task_index", budget)
    extras = _extras(directory, where)
    optional = [name for name in (SUCCESS, PERSISTENT, SUBTASK_INDEX) if name in features]
    data = _parquet(
        directory, where, DATA_FILE, ["observation.state", "episode_index", "task_index", *optional], budget
    )
    success = _success_column(data, where) if SUCCESS in features else None
    subtasks = _subtasks(directory, where, data, features, budget)
    try:
        flat = data.column("observation.state").combine_chunks().flatten()
        state_values = np.asarray(flat, np.float64).reshape(-1, 5)
        episode = np.asarray(data.column("episode_index"), np.int64)
        task = np.asarray(data.column("task_index"), np.int64)
    except (pa.ArrowException, ValueError, TypeError) as error:
        raise FormatError(f"{where}: {DATA_FILE}: observation.state must be 5 numbers a frame ({error})") from None
    if len(state_values) != len(episode):
        raise FormatError(f"{where}: {DATA_FILE}: observation.state must be 5 numbers a frame")
    out = []
    for i in np.unique(episode):
        rows = np.flatnonzero(episode == i)
        here = f"{where}: episode {i}"
        samples = validate_samples(arm, state_values[rows], here, fps, show_values=False)
        if int(task[rows[0]]) not in task_of:
            raise FormatError(f"{here}: task_index {int(task[rows[0]])} is not in meta/tasks.parquet")
        extra = dict(extras[i]) if 0 <= i < len(extras) else {}
        extra.pop("arm", None)
        if not extras and success is not None and success[rows].any():
            extra["status"] = "accepted"  # the task done in this episode (no labels of ours to say more)
        segments = subtasks.segments(rows, extra.get("segments") or [], fps, here) if subtasks else []
        if segments or "segments" in extra:
            extra["segments"] = segments
        out.append(Episode(arm, samples, str(task_of[int(task[rows[0]])]), extra))
    return fps, out


@dataclass(frozen=True)
class _Subtasks:
    """A dataset's subtasks: v3.1's subtask rows (an episode's list, on its first frame) or
    v3.0's per-frame names."""

    rows: pa.ChunkedArray | None  # per frame: its language_persistent rows
    names: list[str | None] | None  # per frame: its subtask's name (None: no subtask)

    def segments(self, frames: np.ndarray, ours: list[dict], fps: float, where: str) -> list[dict]:
        """The segments of the episode on ``frames``: ``ours`` (meta/teachbench.json's, exact)
        while the subtasks are still what they encode to, else those the subtasks say."""
        if self.rows is not None:
            first = self.rows[int(frames[0])].as_py()  # the episode's list, on each of its frames
            rows = sorted(_subtask_rows_of(first, where), key=lambda row: row["timestamp"])
            if rows == subtask_rows(ours):
                return ours
            ends = [row["timestamp"] for row in rows[1:]] + [(len(frames) - 1) / fps]
            found = [(row["timestamp"], end, row["content"]) for row, end in zip(rows, ends, strict=True)]
        else:
            assert self.names is not None
            names = [self.names[k] for k in frames]
            if names == active_subtasks(subtask_rows(ours), len(frames), fps):
                return ours
            times = np.arange(len(frames)) / fps
            starts = [k for k in range(len(names)) if k == 0 or names[k] != names[k - 1]]
            ends = [float(times[k]) for k in starts[1:]] + [float(times[-1])]
            found = [(float(times[k]), end, names[k]) for k, end in zip(starts, ends, strict=True)]
        # A subtask row at the episode's last instant, or two at one time, covers no time. Times to
        # the microsecond: what float32 holds of a few seconds.
        return [
            {"name": name, "start_s": round(float(a), 6), "end_s": round(float(b), 6)}
            for a, b, name in found
            if name and b > a
        ]


def _subtasks(directory: Path, where: str, data: pa.Table, features: dict, budget: ImportBudget) -> _Subtasks | None:
    if PERSISTENT in features:
        column = data.column(PERSISTENT)
        if not pa.types.is_list(column.type) or not pa.types.is_struct(column.type.value_type):
            raise FormatError(f"{where}: {DATA_FILE}: {PERSISTENT} must be a list of rows a frame, not {column.type}")
        return _Subtasks(column, None)
    if SUBTASK_INDEX in features and (directory / SUBTASKS_FILE).exists():
        name_of = _names_by_index(directory, where, SUBTASKS_FILE, SUBTASK_INDEX, budget)
        try:
            index = np.asarray(data.column(SUBTASK_INDEX), np.int64)
        except (pa.ArrowException, ValueError, TypeError):
            raise FormatError(f"{where}: {DATA_FILE}: {SUBTASK_INDEX} must be a whole number a frame") from None
        unknown = set(np.unique(index).tolist()) - set(name_of)
        if unknown:
            raise FormatError(f"{where}: {DATA_FILE}: subtask_index {min(unknown)} is not in {SUBTASKS_FILE}")
        return _Subtasks(None, [str(name_of[k]) or None for k in index.tolist()])
    return None


def _subtask_rows_of(rows: Any, where: str) -> list[dict]:
    """The subtask rows among a frame's ``language_persistent`` (plans, memory… are not segments)."""
    out = []
    for row in rows or []:
        if not isinstance(row, dict) or row.get("style") != "subtask":
            continue
        content, stamp = row.get("content"), row.get("timestamp")
        if not (content is None or isinstance(content, str)) or not isinstance(stamp, float) or not np.isfinite(stamp):
            raise FormatError(f"{where}: a subtask row needs a text content (or none) and a finite timestamp")
        out.append(_subtask_row(stamp, content))
    return out


def _names_by_index(directory: Path, where: str, name: str, index_column: str, budget: ImportBudget) -> dict:
    """``meta/tasks.parquet`` or ``meta/subtasks.parquet``: index → name. The name is the pandas
    index lerobot writes (``__index_level_0__``, or the index's own name), or a plain column."""
    try:
        schema = pq.read_schema(directory / name)
    except (OSError, pa.ArrowException) as error:
        raise FormatError(f"{where}: {name}: not a readable parquet file ({error})") from None
    try:
        pandas_index = json.loads((schema.metadata or {}).get(b"pandas", b"{}")).get("index_columns") or []
    except (ValueError, AttributeError):
        pandas_index = []
    candidates = [c for c in pandas_index if isinstance(c, str)] + [
        "__index_level_0__",
        index_column.removesuffix("_index"),
    ]
    text = next((c for c in candidates if c in schema.names and c != index_column), "__index_level_0__")
    table = _parquet(directory, where, name, [index_column, text], budget)
    return dict(zip(table[index_column].to_pylist(), table[text].to_pylist(), strict=True))


def _success_column(data: pa.Table, where: str) -> np.ndarray:
    """``(N,)`` the data file's ``next.success``; FormatError unless it is true or false a frame."""
    column = data.column(SUCCESS)
    if not pa.types.is_boolean(column.type) or column.null_count:
        raise FormatError(f"{where}: {DATA_FILE}: {SUCCESS} must be true or false each frame, not {column.type}")
    return np.asarray(column, bool)


def _json_file(directory: Path, where: str, name: str, problem: str):
    """A dataset's JSON file, held to the API's rules for values (``server.core.values``)."""
    try:
        return load_json((directory / name).read_bytes(), (name,))
    except OSError as error:
        raise FormatError(f"{where}: {problem} ({name}: {error.strerror})") from None
    except ValueRefused as refused:
        raise FormatError(f"{where}: {problem} ({refused})") from None


def _extras(directory: Path, where: str) -> list[dict]:
    """What ``meta/teachbench.json`` keeps per episode (none when the dataset is someone else's)."""
    if not (directory / OURS).exists():
        return []
    ours = _json_file(directory, where, OURS, "unreadable labels")
    if not isinstance(ours, dict) or ours.get("format") != SIDECAR_FORMAT:
        found = ours.get("format") if isinstance(ours, dict) else None
        raise FormatError(f"{where}: {OURS} is format {found!r:.60}; this teachbench reads {SIDECAR_FORMAT}")
    episodes = ours.get("episodes")
    if not isinstance(episodes, list) or not all(isinstance(e, dict) for e in episodes):
        raise FormatError(f"{where}: {OURS} must be an object whose 'episodes' is a list of objects")
    return episodes


def _parquet(directory: Path, dataset: str, name: str, columns: list[str], budget: ImportBudget) -> pa.Table:
    """One parquet file's ``columns``, its declared uncompressed size charged to ``budget`` first."""
    where = f"{dataset}: {name}"
    try:
        metadata = pq.read_metadata(directory / name)
        declared = sum(
            metadata.row_group(g).column(c).total_uncompressed_size
            for g in range(metadata.num_row_groups)
            for c in range(metadata.num_columns)
        )
        budget.take_bytes(declared, where)
        if metadata.num_rows > budget.samples_left:
            raise FormatError(f"{where}: {metadata.num_rows:,} frames is more than one import may hold")
        return pq.read_table(directory / name, columns=columns)
    except FormatError:
        raise
    except (OSError, pa.ArrowException, ValueError, KeyError) as error:
        raise FormatError(f"{where}: not a readable parquet file with columns {columns} ({error})") from None
