import json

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
