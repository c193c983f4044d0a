import json

import numpy as np
import pytest
from typer.testing import CliRunner

from server.cli import app


def test_help_lists_the_commands():
    result = CliRunner().invoke(app, ["--help"])
    assert result.exit_code == 0 and "example-data" in result.output


@pytest.mark.slow
def test_example_data_is_deterministic(tmp_path):
    runner = CliRunner()
    for name in ("a", "b"):
        result = runner.invoke(
            app,
            [
                "example-data",
                "--out",
                str(tmp_path / name),
                "--seed",
                "5",
                "--demos-per-grasp",
                "1",
                "--observations",
                "2",
            ],
        )
        assert result.exit_code == 0, result.output
    manifest = json.loads((tmp_path / "a" / "manifest.json").read_text())
    assert manifest["demos"] == 24 and manifest["targets"] == 24 and manifest["observations"] == 48
    for path in sorted((tmp_path / "a").rglob("*.*")):
        assert path.read_bytes() == (tmp_path / "b" / path.relative_to(tmp_path / "a")).read_bytes(), path.name


def test_example_data_on_a_robot_with_errors_says_which_robot_taught_it(tmp_path):
    from server.core.records import load_data_dir
    from server.robot.kinematics import arm_fk
    from server.robot.robot_model import RobotModel

    out = tmp_path / "errors"
    args = ["example-data", "--out", str(out), "--demos-per-grasp", "1", "--observations", "2", "--robot-errors", "4"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0 and "a robot with errors (seed 4)" in result.output, result.output
    manifest = json.loads((out / "manifest.json").read_text())
    truth = RobotModel.random(4)
    assert manifest["robot_truth"]["errors"] == 4
    assert RobotModel.from_dict(manifest["robot_truth"]["deviations"]).vector == pytest.approx(truth.vector, abs=1e-6)
    # The taught J_T put that robot's hand on the mark, not the URDF's.
    target = next(t for t in load_data_dir(out).targets if t.arm == "left")
    mark = np.array([*target.meta["cube_xy"], 0.045])
    assert np.linalg.norm(arm_fk("left", target.joints[None], truth)[0][0] - mark) < 0.002
    assert np.linalg.norm(arm_fk("left", target.joints[None])[0][0] - mark) > 0.003
    refused = CliRunner().invoke(app, ["example-data", "--out", str(tmp_path / "x"), "--robot-errors", "big"])
    assert refused.exit_code != 0 and "seed" in refused.output


@pytest.mark.trains
def test_augment_train_evaluate_from_the_command_line(tmp_path):
    runner = CliRunner()
    result = runner.invoke(app, ["augment", "--out", str(tmp_path / "set"), "--rows", "600", "--arm", "left"])
    assert result.exit_code == 0, result.output
    with np.load(tmp_path / "set" / "left.npz") as arrays:  # as an augment job writes it
        assert arrays["inputs"].shape == (600, 9) and arrays["trajectories"].shape == (600, 25, 5)
        assert arrays["template"].shape == (25, 5) and arrays["target_index"].shape == (600,)
    models = tmp_path / "models"
    result = runner.invoke(
        app, ["train", "--out", str(models), "--rows", "500", "--epochs", "1", "--input-mode", "bench"]
    )
    assert result.exit_code == 0, result.output
    assert sorted(p.name for p in models.iterdir()) == ["left-gru-augmented-bench.npz", "right-gru-augmented-bench.npz"]
    result = runner.invoke(
        app, ["evaluate", "--models", str(models), "--out", str(tmp_path / "report"), "--no-closed-loop"]
    )
    assert result.exit_code == 0, result.output
    assert (tmp_path / "report" / "report.json").exists()
    # The same models against themselves: the same trials, never separated, the whole budget run.
    result = runner.invoke(app, ["compare", str(models), str(models), "--batch", "2", "--budget", "4"])
    assert result.exit_code == 0, result.output
    assert "4 trials:" in result.output and result.output.strip().endswith("not separated within 4 trials")


def test_bad_options_are_named(tmp_path):
    runner = CliRunner(env={"COLUMNS": "400"})  # keep the error box from wrapping the message
    result = runner.invoke(app, ["train", "--out", str(tmp_path), "--model", "transformer"])
    assert result.exit_code == 2 and "--model: 'transformer' is not one of" in result.output  # as a train job says
    result = runner.invoke(app, ["evaluate", "--models", str(tmp_path), "--out", str(tmp_path / "r")])
    assert result.exit_code == 2 and "no model files" in result.output


def test_import_a_lerobot_dataset_and_export_it_again(tmp_path):
    from tests.exchange.test_lerobot import FIXTURE

    runner = CliRunner()
    data = tmp_path / "server"
    imported = runner.invoke(app, ["import", str(FIXTURE), "--data-dir", str(data)])
    assert imported.exit_code == 0 and "imported 3 demos" in imported.output
    again = runner.invoke(app, ["import", str(FIXTURE), "--data-dir", str(data)])
    assert again.exit_code != 0 and "same motion" in again.output
    out = tmp_path / "left.zip"
    exported = runner.invoke(app, ["export", "--format", "lerobot", "--out", str(out), "--data-dir", str(data)])
    assert exported.exit_code == 0 and out.exists()
    import io
    import json
    import zipfile

    info = json.loads(zipfile.ZipFile(io.BytesIO(out.read_bytes())).read("meta/info.json"))
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (3, 501, 2)
    bad = runner.invoke(app, ["export", "--format", "bag", "--out", str(out), "--data-dir", str(data)])
    assert bad.exit_code != 0 and "--format" in bad.output
    log = tmp_path / "left.mcap"
    exported = runner.invoke(app, ["export", "--format", "mcap", "--out", str(log), "--data-dir", str(data)])
    assert exported.exit_code == 0
    fresh = tmp_path / "fresh"
    back = runner.invoke(app, ["import", str(log), "--data-dir", str(fresh)])
    assert back.exit_code == 0 and "imported 3 demos" in back.output


def test_import_the_projects_own_example_folder_with_its_targets(tmp_path):
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.config import Settings
    from server.sim.example_data import BUNDLED_EXAMPLE_DIR

    runner = CliRunner()
    data = tmp_path / "server"
    imported = runner.invoke(app, ["import", str(BUNDLED_EXAMPLE_DIR), "--data-dir", str(data)])
    assert imported.exit_code == 0, imported.output
    assert "imported 96 demos and 24 targets (120 observations)" in imported.output
    again = runner.invoke(app, ["import", str(BUNDLED_EXAMPLE_DIR), "--data-dir", str(data)])
    assert again.exit_code != 0 and "same motion" in again.output
    with TestClient(create_app(Settings(data_dir=data, view=False, workers=0)), base_url="http://127.0.0.1") as c:
        targets = c.get("/api/targets").json()
        assert targets["count"] == 24 and c.get("/api/demos").json()["count"] == 96
        target = targets["data"][0]
        picture = c.get(f"/api/targets/{target['id']}/observations/{target['observations'][0]['id']}/image")
        assert picture.status_code == 200 and picture.content.startswith(b"\x89PNG")
