"""Files crafted to make the reader fetch the server's own files, or to inflate it, are refused
before they do, by name (issue: no upload may read the server's files or inflate it). Every hostile
file is made here, by the test."""

import io
import json
import shutil
import tempfile
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.records import Chunk, Footer, Header
from mcap.writer import MCAP0_MAGIC as MAGIC

from server.core.records import DemoRecord, FormatError, ImportBudget
from server.exchange.files import export_file, read_demo_file
from server.exchange.lerobot import SIDECAR_FORMAT
from server.robot.kinematics import rest_posture
from tests.exchange.test_lerobot import FIXTURE
from tests.fixtures.make_lerobot_v31 import row_fields

SIDECAR = json.dumps({"format": SIDECAR_FORMAT})[:-1]  # the sidecar's first key, left open
SECRET = b"TEACHBENCH_DATABASE_URL=postgresql://lab:hunter2@db/teachbench\n"


def robomimic_with(make_positions) -> bytes:
    """A robomimic file whose ``data/demo_0/obs/joint_pos`` ``make_positions(group)`` creates."""
    buffer = io.BytesIO()
    with h5py.File(buffer, "w") as file:
        data = file.create_group("data")
        data.attrs["env_args"] = json.dumps({"env_kwargs": {"arm": "left", "rate_hz": 50}})
        make_positions(data.create_group("demo_0/obs"))
    return buffer.getvalue()


@pytest.fixture
def secret(tmp_path) -> Path:
    path = tmp_path / "environ"
    path.write_bytes(SECRET)
    return path


def refusal(name: str, data: bytes) -> str:
    with pytest.raises(FormatError) as refused:
        read_demo_file(name, data)
    return str(refused.value)


def test_external_storage_is_refused_before_the_servers_file_is_read(secret):
    def external(obs):
        obs.create_dataset("joint_pos", shape=(2, 5), dtype="<f8", external=[(str(secret), 0, 80)])

    message = refusal("evil.hdf5", robomimic_with(external))
    assert "external files" in message and "hunter2" not in message and "84" not in message


def test_a_virtual_dataset_an_external_link_and_a_filter_plugin_are_refused(secret, tmp_path):
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as file:
        file["joint_pos"] = np.zeros((2, 5))

    def virtual(obs):
        layout = h5py.VirtualLayout(shape=(2, 5), dtype="f8")
        layout[:] = h5py.VirtualSource(str(other), "joint_pos", shape=(2, 5))
        obs.create_virtual_dataset("joint_pos", layout)

    def linked(obs):
        obs["joint_pos"] = h5py.ExternalLink(str(other), "joint_pos")

    def plugin(obs):
        obs.create_dataset("joint_pos", data=np.zeros((2, 5)), compression=32004, allow_unknown_filter=True)

    assert "virtual dataset" in refusal("v.hdf5", robomimic_with(virtual))
    assert "an external link" in refusal("l.hdf5", robomimic_with(linked))
    assert "filter 32004" in refusal("p.hdf5", robomimic_with(plugin))


def test_a_binary_files_out_of_limit_value_is_not_quoted_back():
    def wild(obs):
        obs.create_dataset("joint_pos", data=np.full((3, 5), 84.123456))

    message = refusal("wild.hdf5", robomimic_with(wild))
    assert "outside its limits" in message and "84" not in message


def npz_demo(samples: np.ndarray) -> bytes:
    return export_file("npz", [(DemoRecord("left", 50.0, samples), {})])  # a zip holding one .npz


def test_a_zip_of_zips_is_read_one_level_deep_whatever_the_inner_name():
    inner = npz_demo(np.tile(rest_posture("left"), (10, 1)))
    outer = io.BytesIO()
    with zipfile.ZipFile(outer, "w") as archive:
        archive.writestr("inner.csv", inner)
    assert "an archive inside an archive" in refusal("outer.zip", outer.getvalue())


def test_a_deflate_bomb_is_refused_on_the_zip_directory():
    bomb = io.BytesIO()
    with zipfile.ZipFile(bomb, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("demo.csv", b"0," * (20 * 2**20))
    assert "decompression bomb" in refusal("bomb.zip", bomb.getvalue())


def test_one_budget_for_the_whole_request_across_files_and_formats():
    samples = np.tile(rest_posture("left"), (100, 1))
    budget = ImportBudget(samples_left=1_000)
    csv_file = export_file("csv", [(DemoRecord("left", 50.0, samples), {})])
    for _ in range(5):
        read_demo_file("five.zip", csv_file, budget)
        read_demo_file("one.hdf5", export_file("robomimic", [(DemoRecord("left", 50.0, samples), {})]), budget)
    assert budget.samples_left == 0
    with pytest.raises(FormatError, match="samples or 10,000 demos in one import"):
        read_demo_file("one-more.zip", csv_file, budget)


def lerobot_zip(change, source: Path = FIXTURE) -> bytes:
    """The dataset lerobot wrote (or its v3.1 annotation), after ``change(directory)``, zipped."""
    buffer = io.BytesIO()
    with tempfile.TemporaryDirectory() as tmp:
        with_changes = Path(tmp) / "pepper"
        shutil.copytree(source, with_changes)
        change(with_changes)
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            for path in sorted(with_changes.rglob("*")):
                if path.is_file():
                    archive.write(path, path.relative_to(with_changes.parent).as_posix())
    return buffer.getvalue()


def edit_info(**changes):
    def change(directory: Path) -> None:
        info = json.loads((directory / "meta/info.json").read_text())
        info.update(changes)
        (directory / "meta/info.json").write_text(json.dumps(info))

    return change


def write_file(name: str, content: bytes):
    return lambda directory: (directory / name).write_bytes(content)


def long_episode(directory: Path) -> None:
    frames = 100_000  # over 30 minutes at the dataset's 50 fps
    table = pq.read_table(directory / "data/chunk-000/file-000.parquet")
    state = pa.FixedSizeListArray.from_arrays(pa.array(np.tile(rest_posture("left"), frames).astype("f4")), 5)
    zeros = pa.array(np.zeros(frames, np.int64))
    columns = ["observation.state", "episode_index", "task_index"]
    long = pa.table(dict(zip(columns, [state, zeros, zeros], strict=True))).cast(table.select(columns).schema)
    pq.write_table(long, directory / "data/chunk-000/file-000.parquet")


def unknown_subtask(directory: Path) -> None:
    """v3.0 subtasks (a subtask_index per frame into meta/subtasks.parquet) naming one it lacks."""
    path = directory / "data/chunk-000/file-000.parquet"
    table = pq.read_table(path)
    pq.write_table(table.append_column("subtask_index", pa.array(np.full(len(table), 9, np.int64))), path)
    names = pa.table({"subtask_index": pa.array([0, 1], pa.int64()), "__index_level_0__": ["reach", "grasp"]})
    pq.write_table(names, directory / "meta/subtasks.parquet")
    info = json.loads((directory / "meta/info.json").read_text())
    info["features"]["subtask_index"] = {"dtype": "int64", "shape": [1], "names": None}
    (directory / "meta/info.json").write_text(json.dumps(info))


def unknown_task(directory: Path) -> None:
    table = pq.read_table(directory / "data/chunk-000/file-000.parquet")
    index = table.schema.get_field_index("task_index")
    pq.write_table(
        table.set_column(index, "task_index", pa.array(np.full(len(table), 7, np.int64))),
        directory / "data/chunk-000/file-000.parquet",
    )


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        (edit_info(fps=0), "fps"),
        (edit_info(fps=float("nan")), "NaN is not a JSON number"),
        (edit_info(fps=None), "fps"),
        (edit_info(fps="fifty"), "fps"),
        (edit_info(fps=-5), "fps"),
        (edit_info(fps=1e9), "fps"),
        (
            write_file("meta/info.json", b'{"codebase_version": "v3.0", "fps": 1e400, "features": {}}'),
            "fps: inf is not a finite",
        ),
        (write_file("meta/info.json", b"[1, 2]"), "must be an object"),
        (edit_info(features=[1, 2]), "not a Pepper arm"),
        (lambda d: (d / "data/chunk-000/file-000.parquet").unlink(), "not a readable parquet"),
        (write_file("data/chunk-000/file-000.parquet", b"PAR1 garbage PAR1"), "not a readable parquet"),
        (unknown_task, "task_index 7"),
        (write_file("meta/teachbench.json", b"{not json"), "unreadable labels"),
        (write_file("meta/teachbench.json", b'{"format": "x"}'), "is format 'x'; this teachbench reads"),
        (write_file("meta/teachbench.json", b'{"episodes": []}'), "is format None"),
        (write_file("meta/teachbench.json", SIDECAR.encode() + b"}"), "'episodes' is a list"),
        (
            write_file("meta/teachbench.json", SIDECAR.encode() + b', "episodes": [{"status": "maybe"}]}'),
            "status must be one of",
        ),
        (long_episode, "longer than 30 minutes"),
        (unknown_subtask, "subtask_index 9 is not in meta/subtasks.parquet"),
    ],
)
def test_a_malformed_lerobot_dataset_is_refused_by_name(change, problem):
    assert problem in refusal("pepper.zip", lerobot_zip(change))


def edit_data(name: str, values):
    """The data file with column ``name`` replaced by ``values(table)`` (an Arrow array)."""

    def change(directory: Path) -> None:
        path = directory / "data/chunk-000/file-000.parquet"
        table = pq.read_table(path)
        pq.write_table(table.set_column(table.schema.get_field_index(name), name, values(table)), path)

    return change


def first_subtask_at(stamp: float):
    def values(table: pa.Table) -> pa.Array:
        rows = [
            [{**r, "timestamp": stamp} if r["style"] == "subtask" else r for r in frame]
            for frame in table["language_persistent"].to_pylist()
        ]
        text = pa.list_(pa.struct(row_fields(pa.string(), persistent=True)))
        return pa.array(rows, text).cast(table.schema.field("language_persistent").type)

    return values


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        (edit_info(codebase_version="v4.0"), "expected one of v3.1, v3.0"),
        (edit_data("language_persistent", lambda t: pa.array([["a"]] * len(t))), "must be a list of rows a frame"),
        (edit_data("language_persistent", first_subtask_at(float("nan"))), "a finite timestamp"),
        (edit_data("language_persistent", first_subtask_at(float("inf"))), "a finite timestamp"),
    ],
)
def test_a_malformed_v31_dataset_is_refused_by_name(change, problem):
    assert problem in refusal("pepper.zip", lerobot_zip(change, FIXTURE.with_name("lerobot_v31_pepper")))


def mcap_with_chunk(declared: int, payload: bytes) -> bytes:
    """An MCAP log of one zstd chunk that says it inflates to ``declared`` bytes, and no index."""
    builder = RecordBuilder()
    builder.write(MAGIC)
    Header(profile="", library="test").write(builder)
    compressed = zstandard.ZstdCompressor().compress(payload)
    Chunk(
        compression="zstd",
        data=compressed,
        message_end_time=0,
        message_start_time=0,
        uncompressed_crc=0,
        uncompressed_size=declared,
    ).write(builder)
    Footer(summary_start=0, summary_offset_start=0, summary_crc=0).write(builder)
    builder.write(MAGIC)
    return builder.end()


def test_an_mcap_chunk_is_charged_before_it_inflates_with_or_without_indexes():
    assert "unpacks to more than the 128 MB" in refusal("huge.mcap", mcap_with_chunk(2**40, b"x"))
    assert "inflates past the 1024 bytes it declares" in refusal("liar.mcap", mcap_with_chunk(1024, bytes(10**7)))


def with_entry(data: bytes, name: str, mode: int, content: bytes = b"") -> bytes:
    """``data`` (a zip) with one more entry ``name`` whose Unix mode is ``mode``."""
    buffer = io.BytesIO(data)
    with zipfile.ZipFile(buffer, "a") as archive:
        entry = zipfile.ZipInfo(name)
        entry.external_attr = mode << 16
        archive.writestr(entry, content)
    return buffer.getvalue()


@pytest.mark.filterwarnings("ignore:Duplicate name")
@pytest.mark.parametrize(
    ("name", "mode", "problem"),
    [
        ("pepper/meta", 0o120777, "'pepper/meta' is a symbolic link"),  # beside pepper/meta/info.json
        ("pepper/data/link.parquet", 0o120777, "is a symbolic link"),
        ("pepper/dev", 0o020666, "not a plain file"),  # a character device
        ("pepper/meta/info.json", 0o100644, "is in the archive twice"),
        ("pepper/meta/info.json/x", 0o100644, "needs it to be a folder"),
        ("pepper/bad\u202ename", 0o100644, "bidirectional control"),
    ],
)
def test_archive_entries_that_are_links_devices_or_collide_are_refused_by_name_before_any_is_written(
    name, mode, problem, tmp_path, monkeypatch
):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # where an unpack would write
    message = refusal("pepper.zip", with_entry(lerobot_zip(lambda _: None), name, mode, b"/etc/passwd"))
    assert problem in message and str(tmp_path) not in message
    assert not list(tmp_path.iterdir())


@pytest.mark.parametrize(
    ("change", "problem"),
    [
        (edit_info(fps=True), "rate_hz must be a number, got true"),
        (edit_info(robot_type="pepper\x00"), "holds U+0000"),
    ],
)
def test_a_datasets_json_is_held_to_the_apis_rules_for_values(change, problem):
    assert problem in refusal("pepper.zip", lerobot_zip(change))


@pytest.mark.parametrize(
    ("fields", "problem"),
    [
        ({"notes": "a\ud800b"}, "notes: holds U+D800"),
        ({"task": "\u202egrasp"}, "task: holds U+202E"),
        ({"rate_hz": True}, "got true"),
        ({"samples": [[True, 0, 0, 0, 0]] * 3}, "true or false where angles go"),
    ],
)
def test_a_json_demo_file_is_held_to_the_apis_rules_for_values(fields, problem):
    demo = {"arm": "left", "rate_hz": 50, "samples": np.tile(rest_posture("left"), (5, 1)).tolist(), **fields}
    assert problem in refusal("demo.json", json.dumps(demo).encode())
