"""The same study one configuration after another and as tasks on a local 2-CPU Ray instance: the
wall-time ratio, and whether the results tables are identical (each configuration trains on one
thread, so they must be)."""

from __future__ import annotations

import tempfile

from server.core.records import load_data_dir
from server.evaluation.executor import HERE, Where
from server.evaluation.method_study import (
    CASES,
    SCORES,
    ArmBench,
    ConfigurationTask,
    configurations,
    method_table,
    on_one_thread,
    results_by_method,
    run_configurations,
)
from server.jobs.kinds import validate_params
from server.learning.dataset import arm_data
from server.robot.kinematics import ARMS
from server.sim.example_data import BUNDLED_EXAMPLE_DIR

KINDS = ["gru", "mdc", "promp"]
FOLDS = 2
SIZE = {"rows": 6000, "epochs": 4}


def serial_vs_ray() -> list[tuple[str, str]]:
    import ray

    loaded = load_data_dir(BUNDLED_EXAMPLE_DIR)
    datas = {arm: ArmBench(arm_data(loaded, arm)) for arm in ARMS}  # the generator alone: no loop
    params = validate_params("study", SIZE)
    todo = [
        ConfigurationTask(c, *on_one_thread(params.training_settings(c.method, c.fold, c.seed)))
        for c in configurations(KINDS, ARMS, FOLDS, 1)
    ]
    serial, serial_s = run_configurations(datas, todo, HERE)
    ray.init(num_cpus=2, _temp_dir=tempfile.mkdtemp(prefix="ray", dir="/tmp"), include_dashboard=False)
    try:
        parallel, ray_s = run_configurations(datas, todo, Where(ray_address=ray.get_runtime_context().gcs_address))
    finally:
        ray.shutdown()
    compared = (*SCORES, *CASES, "state_sha256")  # every score, every case and the weights themselves
    differing = sorted({k for a, b in zip(serial, parallel, strict=True) for k in compared if a[k] != b[k]})
    return [
        (f"{len(todo)} configurations ({', '.join(KINDS)} × both arms × {FOLDS} folds, {SIZE})", ""),
        ("one after another (1 thread each)", f"{serial_s:.0f} s"),
        ("local Ray, 2 CPUs", f"{ray_s:.0f} s ({serial_s / ray_s:.2f}× faster)"),
        (
            "every configuration's scores, cases and weights identical",
            "yes" if not differing else f"NO: {', '.join(differing)} differ",
        ),
        *((f"  {line}", "") for line in method_table(results_by_method(serial))),
    ]
