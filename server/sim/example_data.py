"""Writing the synthetic demonstrator's data set to a directory in the documented formats."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np

from server.config import Settings
from server.core.records import DemoRecord, ObservationRecord, TargetRecord, demo_to_csv, demo_to_json, target_to_json
from server.robot.camera import CameraModel
from server.robot.robot_model import URDF_MODEL, RobotModel, robot_errors
from server.robot.vision import encode_png
from server.robot.workbench import PLACEMENTS
from server.sim.demonstrator import DEMO_RATE_HZ, generate_example_data

BUNDLED_EXAMPLE_DIR = Path(__file__).resolve().parents[2] / "storage" / "example_data"


def write_example_data(
    out: Path,
    seed: int = 0,
    demo_format: str = "csv",
    demos_per_grasp: int = 4,
    observations_per_target: int = 5,
    resolution: tuple[int, int] = (320, 240),
    robot: RobotModel = URDF_MODEL,
    robot_seed: int | None = None,
) -> dict:
    """Generate the example set, taught on the simulated robot ``robot`` (drawn with
    ``robot_seed``, when it was), and write it under ``out``; returns the manifest written."""
    if demo_format not in ("csv", "json"):
        raise ValueError(f"demo format must be csv or json, got {demo_format!r}")
    model = CameraModel(*resolution)
    data = generate_example_data(seed, demos_per_grasp, observations_per_target, model, robot)
    for sub in ("demos", "targets", "images"):
        (out / sub).mkdir(parents=True, exist_ok=True)
    for i, (arm, placement, samples) in enumerate(data.demos):
        # µrad is far below what the arm can hold; the shipped files stay small.
        rounded = np.round(samples, 6)
        demo = DemoRecord(arm, DEMO_RATE_HZ, rounded, source="sim", meta={"placement": placement, "synthetic": True})
        text = demo_to_csv(demo) if demo_format == "csv" else demo_to_json(demo)
        (out / "demos" / f"demo-{i:03d}-{arm}-p{placement:02d}.{demo_format}").write_text(text)
    for record in data.targets:
        observations = []
        for k, obs in enumerate(record.observations):
            image_name = f"images/target-p{record.placement:02d}-obs{k}.png"
            (out / image_name).write_bytes(encode_png(obs.image))
            observations.append(ObservationRecord(obs.cx, obs.cy, obs.head_pitch, obs.head_yaw, "../" + image_name))
        meta = {"placement": record.placement, "cube_xy": [round(float(v), 4) for v in record.cube_xy]}
        target = TargetRecord(record.arm, record.joints, observations, meta=meta)
        (out / "targets" / f"target-p{record.placement:02d}-{record.arm}.json").write_text(target_to_json(target))
    manifest = {
        "generator": "teachbench synthetic demonstrator",
        "seed": seed,
        "demos": len(data.demos),
        "targets": len(data.targets),
        "observations": sum(len(t.observations) for t in data.targets),
        "rate_hz": DEMO_RATE_HZ,
        "camera": {"width": model.width, "height": model.height, "vertical_fov_deg": model.vertical_fov_deg},
        "placements_xy_torso": PLACEMENTS.round(4).tolist(),
        # The simulated robot the data was taught on: the URDF exactly, or one that differs from it
        # (what calibration should recover). Placements that robot cannot reach are not taught.
        "robot_truth": {
            "errors": "none" if robot.is_urdf else robot_seed,
            "deviations": {k: round(v, 6) for k, v in robot.as_dict().items()},
        },
        "placements_taught": sorted({t.placement for t in data.targets}),
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest


def example_dir(settings: Settings) -> Path:
    """The example data set ``serve --example`` loads: the bundled one for the URDF-exact robot;
    for a robot with errors (``settings.robot_errors``), one generated on it into the data
    directory the first time (a few minutes)."""
    truth = robot_errors(settings.robot_errors)
    if truth.is_urdf:
        return BUNDLED_EXAMPLE_DIR
    out = settings.data_dir / f"example-robot-errors-{settings.robot_errors}"
    if not (out / "manifest.json").exists():
        partial = out.with_name(out.name + ".partial")
        shutil.rmtree(partial, ignore_errors=True)
        write_example_data(partial, robot=truth, robot_seed=int(settings.robot_errors))
        partial.replace(out)  # whole or not at all: a kill mid-way leaves only the partial copy
    return out
