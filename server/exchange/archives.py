"""Exports as one zip, and LeRobot datasets arriving as a zip: unpacked with limits, never trusted."""

from __future__ import annotations

import io
import tempfile
import zipfile
from collections.abc import Iterable
from pathlib import Path, PurePosixPath

from server.exchange.lerobot import Episode, read_lerobot, write_lerobot
from server.formats import Demo as DemoFile
from server.formats import FormatError, demo_to_csv, demo_to_json

EXPORT_FORMATS = ("lerobot", "csv", "json")
MAX_UNPACKED_BYTES = 500 * 2**20  # a LeRobot zip may inflate to this, in all
MAX_MEMBERS = 10_000


def export_zip(format: str, demos: list[tuple[DemoFile, dict]]) -> bytes:
    """``demos`` (the demo and its labels: status, tags, segments, id…) as one zip: a LeRobot v3.0
    dataset, or one teachbench CSV/JSON file per demo. ValueError when they cannot go together."""
    if not demos:
        raise ValueError("nothing to export: no demos match")
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        if format == "lerobot":
            rates = sorted({d.rate_hz for d, _ in demos})
            if len(rates) > 1:
                raise ValueError(
                    f"a LeRobot dataset has one fps; these demos are at {rates} Hz: export each rate apart"
                )
            with tempfile.TemporaryDirectory() as tmp:
                episodes = [Episode(d.arm, d.samples, d.task, labels) for d, labels in demos]
                write_lerobot(Path(tmp), episodes, rates[0])
                for path in sorted(Path(tmp).rglob("*")):
                    if path.is_file():
                        archive.write(path, path.relative_to(tmp).as_posix())
        else:
            write = demo_to_csv if format == "csv" else demo_to_json
            for demo, labels in demos:
                archive.writestr(f"demo-{labels.get('demo_id', 0):06d}.{format}", write(demo))
    return buffer.getvalue()


def is_lerobot_zip(data: bytes) -> bool:
    try:
        with zipfile.ZipFile(io.BytesIO(data)) as archive:
            return any(PurePosixPath(n).as_posix().endswith("meta/info.json") for n in archive.namelist())
    except zipfile.BadZipFile:
        return False


def read_lerobot_zip(data: bytes, where: str) -> tuple[float, list[Episode]]:
    """A zipped LeRobot dataset (at the top or in one folder); FormatError for a bad or oversized
    archive, checked on its directory before anything is inflated."""
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise FormatError(f"{where}: not a zip archive") from None
    with archive, tempfile.TemporaryDirectory() as tmp:
        members = archive.infolist()
        if len(members) > MAX_MEMBERS or sum(m.file_size for m in members) > MAX_UNPACKED_BYTES:
            raise FormatError(f"{where}: more than {MAX_MEMBERS} files or {MAX_UNPACKED_BYTES >> 20} MB unpacked")
        for member in members:
            name = PurePosixPath(member.filename)
            if name.is_absolute() or ".." in name.parts:
                raise FormatError(f"{where}: {member.filename!r} would land outside the dataset")
        roots = {str(PurePosixPath(m.filename).parent.parent) for m in members if m.filename.endswith("meta/info.json")}
        if len(roots) != 1:
            raise FormatError(f"{where}: expected one LeRobot dataset (meta/info.json), found {len(roots)}")
        archive.extractall(tmp, members)
        return read_lerobot(Path(tmp) / roots.pop())


def lerobot_demos(episodes: Iterable[Episode], fps: float, where: str) -> list[tuple[DemoFile, dict]]:
    """Episodes as teachbench demos with the labels they carried."""
    return [
        (DemoFile(e.arm, fps, e.samples, e.task, "upload", e.extra.get("notes", ""), {"file": f"{where}#{i}"}), e.extra)
        for i, e in enumerate(episodes)
    ]
