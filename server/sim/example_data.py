"""Writing the synthetic demonstrator's data set to a directory in the documented formats."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from server.core.records import DemoRecord, ObservationRecord, TargetRecord, demo_to_csv, demo_to_json, target_to_json
from server.robot.camera import CameraModel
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
) -> dict:
    """Generate the example set and write it under ``out``; returns the manifest written."""
    if demo_format not in ("csv", "json"):
        raise ValueError(f"demo format must be csv or json, got {demo_format!r}")
    model = CameraModel(*resolution)
    data = generate_example_data(seed, demos_per_grasp, observations_per_target, model)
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
    }
    (out / "manifest.json").write_text(json.dumps(manifest, indent=1))
    return manifest
