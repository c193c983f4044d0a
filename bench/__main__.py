"""Run every benchmark and print its figures as a table: ``python -m bench``."""

from __future__ import annotations

import os

from bench import api, calibration, cluster, formats, hardening, learning, robot, robot_link


def print_table(title: str, rows: list[tuple[str, str]]) -> None:
    width = max(len(name) for name, _ in rows)
    print(f"\n{title}")
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")


if __name__ == "__main__":
    print(f"cores: {os.cpu_count()}")
    print_table("Forward kinematics", robot.fk_throughput())
    print_table("Mouth camera: render + detect (median per observation)", robot.render_and_detect())
    print_table("Transform-model augmentation (thesis size)", learning.augmentation())
    print_table("Robot link (virtual Pepper over libqi, public API)", robot_link.link_figures())
    print_table("HTTP API (live server, this machine)", api.api_figures())
    print_table("Hostile uploads (server process, from outside)", hardening.hostile_uploads())
    print_table("Long recordings and huge demos", hardening.recording_and_listing())
    print_table("Races (server process, from outside)", hardening.races())
    print_table("Job event streams", hardening.event_streams())
    print_table("Formats: export / import of 1,000 demos", formats.export_import_speed())
    print_table("A study one configuration after another vs on a local 2-CPU Ray instance", cluster.serial_vs_ray())
    print_table("Generator training speed", learning.training_throughput())
    print_table("Learning pipeline on the example data (train, evaluate, closed loop)", learning.pipeline_study())
    print_table("Every generator method, same data and folds (teachbench study)", learning.method_study())
    print_table("Automatic segmentation (Lin et al.): SVM over sliding windows", learning.segmentation_study())
    print_table("Training under load (one seed)", learning.determinism_under_load())
    print_table("Data efficiency on a robot with errors (teachbench study --curve)", learning.data_efficiency())
    print_table("Calibration: 20 random robot truths", calibration.recovery())
    print_table("Served model on a robot with errors (seed 2, public API)", calibration.served(2))
