"""A data directory as ``example-data`` writes it, imported all or nothing (issue: a user's clone)."""

import json
import shutil

import numpy as np
import pytest
from sqlalchemy import func, select

from server.config import Settings
from server.core.records import FormatError
from server.domain.data_dirs import import_data_dir
from server.domain.errors import Conflict
from server.sim.example_data import BUNDLED_EXAMPLE_DIR
from storage.artifacts import open_artifacts
from storage.db import make_engine, session_factory, upgrade
from storage.models import Demo, Observation, Target


@pytest.fixture
def store(tmp_path):
    settings = Settings(data_dir=tmp_path / "server")
    settings.data_dir.mkdir()
    engine = make_engine(settings.db_url)
    upgrade(engine)
    sessions = session_factory(engine)
    yield sessions, open_artifacts("directory", settings.db_url, settings.artifacts_dir, sessions)
    engine.dispose()


@pytest.fixture
def folder(tmp_path):
    """A copy of the bundled example folder cut to two targets and their images, to tamper with."""
    root = tmp_path / "example"
    shutil.copytree(BUNDLED_EXAMPLE_DIR, root)
    for target in sorted((root / "targets").glob("*.json"))[2:]:
        target.unlink()
    for demo in sorted((root / "demos").glob("*"))[3:]:
        demo.unlink()
    return root


def counts(sessions) -> tuple[int, int, int]:
    with sessions() as session:
        return tuple(session.scalar(select(func.count()).select_from(t)) for t in (Demo, Target, Observation))


def test_the_folder_comes_in_with_its_targets_images_and_labels(store, folder):
    sessions, artifacts = store
    with sessions() as session:
        demos, targets = import_data_dir(session, artifacts, folder, "local")
        first = json.loads(sorted((folder / "targets").glob("*.json"))[0].read_text())
        stored = targets[0]
        assert np.array_equal(stored.array, np.float32(first["joint_values"])) and stored.meta == first["meta"]
        assert [o.cx for o in stored.observations] == [o["cx"] for o in first["observations"]]
        image = (folder / "targets" / first["observations"][0]["image"]).read_bytes()
        assert artifacts.path(stored.observations[0].image).read_bytes() == image
        assert {d.source for d in demos} == {"upload"}
    assert counts(sessions) == (3, 2, 10)


def test_the_same_folder_twice_is_refused_and_stores_nothing_more(store, folder):
    sessions, artifacts = store
    with sessions() as session:
        import_data_dir(session, artifacts, folder, "local")
    for demo in (folder / "demos").glob("*"):
        demo.unlink()  # only the targets are repeated now
    with sessions() as session, pytest.raises(Conflict, match="same grasp posture as target 1"):
        import_data_dir(session, artifacts, folder, "local")
    assert counts(sessions) == (3, 2, 10)
    with sessions() as session:
        import_data_dir(session, artifacts, folder, "local", allow_duplicates=True)
    assert counts(sessions) == (3, 4, 20)


@pytest.mark.parametrize(
    ("image", "problem"),
    [
        ("../../../../../../etc/hostname", "lies outside the data directory"),
        ("../images/missing.png", "does not exist"),
        ("../manifest.json", "is not a PNG or JPEG"),
    ],
)
def test_an_observation_image_that_is_not_one_of_the_folders_pictures_refuses_everything(store, folder, image, problem):
    sessions, artifacts = store
    last = sorted((folder / "targets").glob("*.json"))[-1]
    doc = json.loads(last.read_text())
    doc["observations"][-1]["image"] = image
    last.write_text(json.dumps(doc))
    with sessions() as session, pytest.raises(FormatError, match=problem):
        import_data_dir(session, artifacts, folder, "local")
    assert counts(sessions) == (0, 0, 0)
    assert not list(artifacts.root.rglob("*.png"))  # no image of the refused import was kept


def test_a_bad_demo_file_refuses_the_targets_too(store, folder):
    sessions, artifacts = store
    (folder / "demos" / "broken.csv").write_text("LShoulderPitch\nnot a number\n")
    with sessions() as session, pytest.raises(FormatError, match="broken.csv"):
        import_data_dir(session, artifacts, folder, "local")
    assert counts(sessions) == (0, 0, 0)
