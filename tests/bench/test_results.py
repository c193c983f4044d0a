"""Benchmarks record what they measured, and the docs render it from the record alone."""

import json
import re
import sys
from pathlib import Path

import pytest

from bench import results
from bench.results import Bench, as_markdown, benches, run

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture
def recorded_in(tmp_path, monkeypatch):
    monkeypatch.setattr(results, "RESULTS_DIR", tmp_path)
    return tmp_path


def test_a_run_records_its_rows_command_commit_date_and_machine(recorded_in):
    bench = Bench("tiny", "A tiny table", lambda: [("rows per second", "1,234"), ("  left arm: a text table", "")])
    result = run(bench)
    stored = json.loads((recorded_in / "tiny.json").read_text())
    assert stored == result
    assert stored["command"] == "python -m bench tiny" and stored["rows"][0] == ["rows per second", "1,234"]
    assert len(stored["commit"]) == 12 and stored["date"].endswith("UTC")
    assert stored["machine"]["cores"] >= 1 and stored["machine"]["torch"]
    page = as_markdown(stored)
    assert f"commit `{stored['commit']}`" in page and "| rows per second | 1,234 |" in page
    assert "```text\n  left arm: a text table\n```" in page  # a bench's own table kept as it printed it


def test_every_marker_on_the_results_page_names_a_benchmark_and_every_benchmark_has_one():
    page = (REPO / "docs" / "results.md").read_text()
    named = set(re.findall(r"<!-- bench: ([a-z_]+) -->", page))
    assert named == set(benches())


def test_the_docs_hook_renders_a_recorded_table_and_says_when_one_is_not(recorded_in, monkeypatch):
    monkeypatch.syspath_prepend(str(REPO / "docs"))
    sys.modules.pop("hooks", None)
    import hooks

    assert "Not recorded yet" in hooks.bench_table("fk") and "python -m bench fk" in hooks.bench_table("fk")
    run(Bench("fk", "Forward kinematics", lambda: [("ours", "3.6 M configurations/s")]))
    assert "| ours | 3.6 M configurations/s |" in hooks.bench_table("fk")
    from mkdocs.exceptions import PluginError

    with pytest.raises(PluginError, match="no benchmark named 'nope'"):
        hooks.bench_table("nope")
