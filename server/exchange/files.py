"""Demos out as one file of a chosen format, and any supported file in, told by its content.

from server.core.records import DemoRecord
Out: a LeRobot v3.0 dataset (zipped), one robomimic HDF5 file, one MCAP log, or a zip of one
teachbench CSV/JSON/NPZ file per demo. In: those, or a single teachbench file; zips are unpacked with
limits and never trusted."""

from __future__ import annotations

import io
import stat
import tempfile
import zipfile
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path, PurePosixPath
from typing import NamedTuple

from server.core.records import (
    DemoRecord,
    FormatError,
    ImportBudget,
    LabelledDemo,
    demo_to_csv,
    demo_to_json,
    demo_to_npz,
    parse_demo,
    validate_demo,
    validate_labels,
)
from server.core.values import text_problem, value_problem


class ExportFormat(NamedTuple):
    label: str  # as a user knows it
    suffix: str  # of the exported file


EXPORT_FORMATS = {
    "lerobot": ExportFormat("LeRobot v3.1", "zip"),
    "lerobot-v3.0": ExportFormat("LeRobot v3.0 (for readers before v3.1)", "zip"),
    "robomimic": ExportFormat("robomimic HDF5", "hdf5"),
    "mcap": ExportFormat("MCAP (Foxglove)", "mcap"),
    "csv": ExportFormat("CSV", "zip"),  # one file per demo, zipped
    "json": ExportFormat("JSON", "zip"),
    "npz": ExportFormat("NPZ", "zip"),
}
LEROBOT_VERSIONS = {"lerobot": "v3.1", "lerobot-v3.0": "v3.0"}  # export format → codebase version
# What an upload may be (the import tells the format by the content; these are for a file chooser).
IMPORT_SUFFIXES = (".csv", ".json", ".npz", ".zip", ".hdf5", ".h5", ".mcap")
PER_DEMO_WRITERS: dict[str, Callable[[DemoRecord], str | bytes]] = {
    "csv": demo_to_csv,
    "json": demo_to_json,
    "npz": demo_to_npz,
}
LABELS_KEY = "labels"  # where a teachbench CSV/JSON/NPZ file keeps status, tags and segments: in its meta
MAX_MEMBERS = 10_000
HDF5_MAGIC = b"\x89HDF\r\n\x1a\n"
MCAP_MAGIC = b"\x89MCAP"
ZIP_MAGIC = b"PK\x03\x04"


def export_file(format: str, demos: list[LabelledDemo]) -> bytes:
    """``demos`` (each with its labels: status, tags, segments, demo_id…) as one file in ``format``
    (see ``EXPORT_FORMATS`` for its suffix). ValueError when they cannot go together."""
    # Each format's library (pyarrow, h5py, mcap) loads where a file of its format is made or read.
    from server.exchange.lerobot import Episode, write_lerobot
    from server.exchange.mcap_log import write_mcap  # their libraries: where a file is read
    from server.exchange.robomimic import write_robomimic

    if not demos:
        raise ValueError("nothing to export: no demos match")
    if format == "robomimic":
        return write_robomimic(demos)
    if format == "mcap":
        return write_mcap(demos)
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        if format in LEROBOT_VERSIONS:
            rates = sorted({d.rate_hz for d, _ in demos})
            if len(rates) > 1:
                raise ValueError(
                    f"a LeRobot dataset has one fps; these demos are at {rates} Hz: export each rate apart"
                )
            with tempfile.TemporaryDirectory() as tmp:
                episodes = [Episode(d.arm, d.samples, d.task, {**labels, "notes": d.notes}) for d, labels in demos]
                write_lerobot(Path(tmp), episodes, rates[0], LEROBOT_VERSIONS[format])
                for path in sorted(Path(tmp).rglob("*")):
                    if path.is_file():
                        archive.write(path, path.relative_to(tmp).as_posix())
        else:
            write = PER_DEMO_WRITERS[format]
            for i, (demo, labels) in enumerate(demos):
                kept = {k: v for k, v in labels.items() if k != "notes"}  # notes are the file's own field
                labelled = replace(demo, meta={**demo.meta, LABELS_KEY: kept})
                archive.writestr(f"demo-{labels.get('demo_id', i):06d}.{format}", write(labelled))
    return buffer.getvalue()


def read_demo_file(name: str, data: bytes, budget: ImportBudget | None = None) -> list[LabelledDemo]:
    """The demos in one file (teachbench CSV/JSON/NPZ, robomimic HDF5, MCAP, or a zip holding a
    LeRobot dataset or such files), the format told by its first bytes, each demo and its labels
    checked by the same rules whatever the format; FormatError naming the file and the problem.
    ``budget`` is what the whole request may still unpack and store (one per request)."""
    from server.exchange.mcap_log import read_mcap  # their libraries: where a file is read
    from server.exchange.robomimic import read_robomimic

    budget = ImportBudget() if budget is None else budget
    if name.lower().endswith(".npz"):  # an NPZ is a zip too: its suffix decides
        return _checked([_with_labels(parse_demo(name, data, budget))], name, budget, binary=True)
    if data.startswith(HDF5_MAGIC):
        return _checked(read_robomimic(data, name, budget), name, budget, binary=True)
    if data.startswith(MCAP_MAGIC):
        return _checked(read_mcap(data, name, budget), name, budget, binary=True)
    if data.startswith(ZIP_MAGIC) or name.lower().endswith(".zip"):
        return _read_zip(data, name, budget)
    return _checked([_with_labels(parse_demo(name, data))], name, budget, binary=False)


def _checked(demos: list[LabelledDemo], where: str, budget: ImportBudget, binary: bool) -> list[LabelledDemo]:
    """Each demo charged to the budget and validated as an uploaded one is; a binary file's values
    stay out of the messages."""
    out = []
    for i, (demo, labels) in enumerate(demos):
        here = f"{where}#{i}" if len(demos) > 1 else where
        budget.take_samples(len(demo.samples), here)
        demo = validate_demo(demo, here, show_values=not binary)
        duration = (len(demo.samples) - 1) / demo.rate_hz
        labels = validate_labels(labels, duration, here)
        # Whatever the format carried the text in (a parquet's strings, HDF5 attributes), the
        # API's text rule holds for it as for a typed field.
        refused = value_problem({"task": demo.task, "notes": demo.notes, "meta": demo.meta, **labels})
        if refused is not None:
            raise FormatError(f"{here}: {refused}")
        out.append((demo, labels))
    return out


def _with_labels(demo: DemoRecord) -> LabelledDemo:
    labels = demo.meta.pop(LABELS_KEY, {})
    return demo, labels


def _read_zip(data: bytes, where: str, budget: ImportBudget) -> list[LabelledDemo]:
    """A zipped LeRobot dataset (at the top or in one folder), or a zip of demo files (one level: an
    archive inside is refused); every member's size charged to the budget before anything is
    inflated."""
    from server.exchange.lerobot import read_lerobot

    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise FormatError(f"{where}: not a zip archive") from None
    with archive:
        members = plain_members(archive, where)
        for member in members:
            budget.take_member(member, f"{where}/{member.filename}")
        roots = {str(PurePosixPath(m.filename).parent.parent) for m in members if m.filename.endswith("meta/info.json")}
        if len(roots) > 1:
            raise FormatError(f"{where}: expected one LeRobot dataset (meta/info.json), found {len(roots)}")
        if roots:
            with tempfile.TemporaryDirectory() as tmp:
                _unpack(archive, members, Path(tmp), where)
                root = roots.pop()
                fps, episodes = read_lerobot(Path(tmp) / root, budget, f"{where}/{root}".removesuffix("/."))
            demos = [
                (DemoRecord(e.arm, fps, e.samples, e.task, "upload", e.extra.pop("notes", "")), e.extra)
                for e in episodes
            ]
            return _checked(demos, where, budget, binary=True)
        out = []
        for member in sorted(members, key=lambda m: m.filename):
            inner = f"{where}/{member.filename}"
            content = _member_bytes(archive, member, inner)
            named = member.filename.lower()
            if named.endswith(".zip") or (content.startswith(ZIP_MAGIC) and not named.endswith(".npz")):
                raise FormatError(
                    f"{inner}: a zip inside a zip (an archive inside an archive) is not read; unpack it first"
                )
            out.extend(read_demo_file(inner, content, budget))
        if not out:
            raise FormatError(f"{where}: the zip holds no demo files")
        return out


def plain_members(archive: zipfile.ZipFile, where: str) -> list[zipfile.ZipInfo]:
    """The archive's files, each a plain file with a name of its own, checked before anything is
    written: refused by name are a link, a device or any other special entry (its Unix mode says
    so), a name with a character the text rule refuses, one that lands outside (absolute, ``..``),
    and names that collide once unpacked (the same path twice, or a file where another entry
    needs a folder: ``meta`` beside ``meta/info.json``)."""
    infos = archive.infolist()
    if len(infos) > MAX_MEMBERS:
        raise FormatError(f"{where}: more than {MAX_MEMBERS} files")
    files: dict[PurePosixPath, str] = {}
    folders: dict[PurePosixPath, str] = {}
    for member in infos:
        name = member.filename
        if (problem := text_problem(name)) is not None:
            raise FormatError(f"{where}: an entry's name {problem}")
        path = PurePosixPath(name)
        if path.is_absolute() or ".." in path.parts or not path.parts:
            raise FormatError(f"{where}: {name!r} would land outside the dataset")
        kind = stat.S_IFMT(member.external_attr >> 16)
        if member.is_dir() and kind in (0, stat.S_IFDIR):
            folders.setdefault(path, name)
            continue
        if kind not in (0, stat.S_IFREG):  # 0: made where entries have no Unix mode (Windows)
            what = "a symbolic link" if kind == stat.S_IFLNK else "not a plain file (a device, a pipe or a folder)"
            raise FormatError(f"{where}: {name!r} is {what}; only plain files are read")
        if path in files:
            raise FormatError(f"{where}: {name!r} is in the archive twice (as {files[path]!r})")
        files[path] = name
        for parent in path.parents:
            folders.setdefault(parent, name)
    for path, name in files.items():
        if path in folders:
            raise FormatError(f"{where}: {name!r} is a file, but {folders[path]!r} needs it to be a folder")
    return [m for m in infos if not m.is_dir()]


def _member_bytes(archive: zipfile.ZipFile, member: zipfile.ZipInfo, where: str) -> bytes:
    try:
        return archive.read(member)
    # NotImplementedError is zipfile's answer to a compression method it cannot inflate.
    except (zipfile.BadZipFile, OSError, ValueError, NotImplementedError) as error:
        raise FormatError(f"{where}: unreadable ({error})") from None


def _unpack(archive: zipfile.ZipFile, members: list[zipfile.ZipInfo], into: Path, where: str) -> None:
    for member in members:
        target = into / member.filename
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(_member_bytes(archive, member, f"{where}/{member.filename}"))
