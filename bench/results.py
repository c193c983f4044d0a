"""Every benchmark table by name, run and recorded: each run writes ``bench/results/<name>.json``
(the rows, the command that made them, the commit, the date and the machine), and the docs site
renders its results pages from those files (``docs/hooks.py``), so no figure is typed by hand.
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

Rows = list[tuple[str, str]]
RESULTS_DIR = Path(__file__).resolve().parent / "results"
REPO = RESULTS_DIR.parents[1]


@dataclass(frozen=True)
class Bench:
    name: str
    title: str
    measure: Callable[[], Rows]
    long: bool = False  # minutes to hours: `python -m bench` runs it only when named


def _benches() -> list[Bench]:
    from bench import api, calibration, cluster, formats, hardening, learning, memory, robot, robot_link

    return [
        Bench("fk", "Forward kinematics", robot.fk_throughput),
        Bench("camera", "Mouth camera: render + detect (median per observation)", robot.render_and_detect),
        Bench("augmentation", "Transform-model augmentation (thesis size)", learning.augmentation),
        Bench("robot_link", "Robot link (virtual Pepper over libqi, public API)", robot_link.link_figures),
        Bench("port_scan", "The robot link as a port scanner (public API, default deadline)", robot_link.port_scan),
        Bench("api", "HTTP API (live server, this machine)", api.api_figures),
        Bench("memory", "Server memory at rest and over a soak (PSS, from outside)", memory.memory_figures),
        Bench("hostile_uploads", "Hostile uploads (server process, from outside)", hardening.hostile_uploads),
        Bench("recordings", "Long recordings and huge demos", hardening.recording_and_listing),
        Bench("races", "Races (server process, from outside)", hardening.races),
        Bench("event_streams", "Job event streams", hardening.event_streams),
        Bench("formats", "Formats: export / import of 1,000 demos", formats.export_import_speed),
        Bench(
            "cluster", "A study one configuration after another vs on a local 2-CPU Ray instance", cluster.serial_vs_ray
        ),
        Bench("training_speed", "Generator training speed", learning.training_throughput),
        Bench(
            "segmentation", "Automatic segmentation (Lin et al.): SVM over sliding windows", learning.segmentation_study
        ),
        Bench(
            "execution_learning",
            "Runs teach the arm's execution errors (virtual Pepper, sag and backlash, public API)",
            robot_link.execution_learning,
        ),
        Bench("calibration", "Calibration: 20 random robot truths", calibration.recovery),
        Bench("served_on_robot", "Served model on robots with errors (seeds 2 and 5, public API)", calibration.served),
        Bench(
            "pipeline",
            "Learning pipeline on the example data (train, evaluate, closed loop)",
            learning.pipeline_study,
            long=True,
        ),
        Bench(
            "method_study",
            "Every generator method, same data and folds (`teachbench study`)",
            learning.method_study,
            long=True,
        ),
        Bench("under_load", "Training under load (one seed)", learning.determinism_under_load, long=True),
        Bench(
            "data_efficiency",
            "Data efficiency on a robot with errors (`teachbench curve`)",
            learning.data_efficiency,
            long=True,
        ),
    ]


def benches() -> dict[str, Bench]:
    return {bench.name: bench for bench in _benches()}


def _git(*args: str) -> str:
    found = subprocess.run(["git", *args], cwd=REPO, capture_output=True, text=True, check=False)
    return found.stdout.strip()


def machine() -> dict:
    """What the figures were measured on."""
    cpu = next(
        (
            line.split(":", 1)[1].strip()
            for line in Path("/proc/cpuinfo").read_text().splitlines()
            if "model name" in line
        ),
        platform.processor(),
    )
    memory_kb = next(
        int(line.split()[1]) for line in Path("/proc/meminfo").read_text().splitlines() if line.startswith("MemTotal")
    )
    import torch

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "memory_gib": round(memory_kb / 2**20, 1),
        "python": platform.python_version(),
        "torch": torch.__version__,
    }


def run(bench: Bench) -> dict:
    """Measure ``bench`` and record it in ``bench/results/<name>.json``, with the code it measured
    (the commit and whether the work tree differed from it, read before it starts)."""
    commit = _git("rev-parse", "--short=12", "HEAD")
    changed = bool(
        _git(
            "status",
            "--porcelain",
            "--untracked-files=no",
            "--",
            "server",
            "storage",
            "bench",
            ":(exclude)bench/results",
        )
    )
    began = datetime.now(UTC)
    started = time.perf_counter()
    rows = bench.measure()
    result = {
        "name": bench.name,
        "title": bench.title,
        "command": f"python -m bench {bench.name}",
        "commit": commit,
        "uncommitted_changes": changed,
        "date": began.strftime("%Y-%m-%d %H:%M UTC"),
        "machine": machine(),
        "seconds": round(time.perf_counter() - started, 1),
        "rows": [list(row) for row in rows],
    }
    RESULTS_DIR.mkdir(exist_ok=True)
    (RESULTS_DIR / f"{bench.name}.json").write_text(json.dumps(result, indent=1, ensure_ascii=False) + "\n")
    return result


def as_text(result: dict) -> str:
    rows = result["rows"]
    width = max((len(name) for name, _ in rows), default=0)
    lines = [f"\n{result['title']}"] + [f"  {name:<{width}}  {value}" for name, value in rows]
    return "\n".join(lines)


def as_markdown(result: dict) -> str:
    """A recorded result as the docs show it: its provenance, its figures as a table, and any
    preformatted table a bench printed (rows with a name and no value) as a block."""
    made = result["machine"]
    changes = " plus uncommitted changes" if result["uncommitted_changes"] else ""
    lines = [
        f"*`{result['command']}` · commit `{result['commit']}`{changes} · {result['date']} · "
        f"{made['cores']} cores ({made['cpu']}), {made['memory_gib']} GiB · took {result['seconds']:.0f} s*",
        "",
    ]
    text = [name for name, value in result["rows"] if not value]
    figures = [(name, value) for name, value in result["rows"] if value]
    if figures:
        lines += ["| measured | figure |", "|---|---|"]
        lines += [f"| {_cell(name)} | {_cell(value)} |" for name, value in figures]
    if text:
        lines += ["", "```text", *text, "```"]
    return "\n".join(lines)


def _cell(text: str) -> str:
    return text.replace("|", "\\|")
