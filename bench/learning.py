"""Learning-pipeline benchmarks: augmentation at the thesis's size, and the chapter-5 study."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import numpy as np

from server.example_data import BUNDLED_EXAMPLE_DIR
from server.formats import load_data_dir
from server.learning.checkpoint import save_generator, save_hand_selector
from server.learning.dataset import arm_data, training_set
from server.learning.evaluate import rate_table
from server.learning.generators import default_config
from server.learning.pipeline import (
    THESIS_ROWS_PER_ARM,
    GeneratorJob,
    evaluate_model,
    train_arm_generator,
    train_selector,
)
from server.learning.study import SELECTOR_FILE, evaluate_directory
from server.learning.template import average_template
from server.learning.train import TrainConfig, train_generator
from server.learning.transform import augment
from server.robot.kinematics import arm_limits


def augmentation() -> list[tuple[str, str]]:
    data = load_data_dir(BUNDLED_EXAMPLE_DIR)
    rows = []
    for arm in ("left", "right"):
        demos = [d.samples for d in data.demos if d.arm == arm]
        targets = [t for t in data.targets if t.arm == arm]
        template = average_template(demos, 50.0).mean
        joints = np.stack([t.joints for t in targets])
        observations = np.array([[o.cx, o.cy, o.head_pitch, o.head_yaw] for t in targets for o in t.observations])
        owner = np.array([i for i, t in enumerate(targets) for _ in t.observations])
        per_observation = -(-THESIS_ROWS_PER_ARM // len(observations))
        lower, upper = arm_limits(arm)
        times = []
        for seed in range(5):
            start = time.perf_counter()
            built = augment(
                template, joints, observations, owner, per_observation, lower, upper, np.random.default_rng(seed)
            )
            times.append(time.perf_counter() - start)
        rows.append(
            (
                f"augment {arm}: {len(built.inputs):,} trajectory sets",
                f"{1000 * min(times):.0f} ms (best of 5), {1000 * np.median(times):.0f} ms median",
            )
        )
    return rows


def _trained(datas, job, config, out: Path) -> dict[str, float]:
    """Train ``job`` for both arms into ``out``; returns the training seconds per arm."""
    seconds = {}
    for arm, data in datas.items():
        start = time.perf_counter()
        generator, meta = train_arm_generator(data, job, config)
        seconds[arm] = time.perf_counter() - start
        name = f"{job.kind}-{job.source}-{job.input_mode}-interp{job.interpolate}-fold{job.fold}"
        save_generator(out / f"{arm}-{name}.pt", generator, meta)
    return seconds


def _model_rows(report) -> list[tuple[str, str]]:
    rows = []
    for m in report.models:
        s = m.evaluation.summary()
        e = s["end_effector_mm"]
        interp = m.meta["job"]["interpolate"]
        rows.append(
            (
                f"{m.arm} {m.label}{f' +{interp} blended' if interp else ''}",
                f"held-out median {e['median']:.1f} mm, p90 {e['p90']:.1f}, max {e['max']:.1f}; "
                f"last-step {m.evaluation.per_step_rad[-1]:.4f} rad; robustness growth "
                f"{s['robustness']['median_growth_mm']:+.1f} mm; jerk ×{s['jerk_ratio']:.2f}; "
                f"limit violations {s['limit_violations']['trajectories']}/{s['limit_violations']['of']}",
            )
        )
    return rows


def _loop_rows(title: str, report) -> list[tuple[str, str]]:
    rates = rate_table(report.trials)
    return [
        (
            f"closed loop, {title}, {where.replace('_', ' ')}",
            ", ".join(
                f"{arm} {rates[where][arm]['successes']}/{rates[where][arm]['trials']}"
                for arm in ("left", "right", "overall")
            ),
        )
        for where in ("on_grid", "off_grid")
    ]


def pipeline_study(rows: int = 30_000, epochs: int = 25, folds: int = 3) -> list[tuple[str, str]]:
    """The chapter-5 comparisons on the example data, trained and evaluated from scratch.

    The thesis's GRU on pixel inputs is trained on the full thesis-size set; the comparison models
    use ``rows`` rows per arm to keep the study to minutes on two cores.
    """
    data = load_data_dir(BUNDLED_EXAMPLE_DIR)
    datas = {arm: arm_data(data, arm) for arm in ("left", "right")}
    config = TrainConfig(max_epochs=epochs, batch_size=256, patience=6)
    out_rows: list[tuple[str, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        thesis_dir, blended_dir = Path(tmp) / "thesis", Path(tmp) / "blended"
        thesis = _trained(
            datas, GeneratorJob(rows=THESIS_ROWS_PER_ARM), TrainConfig(max_epochs=12, batch_size=256), thesis_dir
        )
        for arm, seconds in thesis.items():
            out_rows.append((f"train gru pixel {arm} ({THESIS_ROWS_PER_ARM:,} rows, 12 epochs)", f"{seconds:.0f} s"))
        for job in (
            GeneratorJob(input_mode="bench", rows=rows),
            GeneratorJob(source="original", rows=rows),
            GeneratorJob(kind="gru-m2m", rows=rows),
            GeneratorJob(kind="lstm", rows=rows),
        ):
            _trained(datas, job, config, thesis_dir)
        _trained(datas, GeneratorJob(rows=rows, interpolate=3), config, blended_dir)
        selector, _ = train_selector(list(datas.values()))
        for directory in (thesis_dir, blended_dir):
            save_hand_selector(directory / SELECTOR_FILE, selector, {})
        thesis_report = evaluate_directory(thesis_dir, datas, run_closed_loop=True, off_grid=24)
        blended_report = evaluate_directory(blended_dir, datas, run_closed_loop=True, off_grid=24)
        out_rows += _model_rows(thesis_report) + _model_rows(blended_report)
        out_rows.append(
            (
                "SVM 10-fold accuracy",
                f"{100 * selector.best_accuracy:.1f}% (C={selector.best_c:g}, γ={selector.best_gamma:g})",
            )
        )
        out_rows += _loop_rows("thesis GRU (pixel)", thesis_report) + _loop_rows("GRU + blended grasps", blended_report)
        medians: dict[str, list[float]] = {"left": [], "right": []}
        for fold in range(folds):
            for arm, data_arm in datas.items():
                generator, meta = train_arm_generator(
                    data_arm, GeneratorJob(input_mode="bench", rows=rows, fold=fold), config
                )
                medians[arm].append(float(np.median(evaluate_model(generator, meta, data_arm).errors_mm)))
        for arm, values in medians.items():
            out_rows.append(
                (
                    f"{arm} gru bench over {len(values)} held-out folds",
                    f"median error {np.mean(values):.1f} ± {np.std(values):.1f} mm "
                    f"({', '.join(f'{v:.1f}' for v in values)})",
                )
            )
    return out_rows


def training_throughput(rows: int = 20_000) -> list[tuple[str, str]]:
    """Training speed of the thesis's GRU (rows per second, one epoch) by batch size and threads."""
    data = arm_data(load_data_dir(BUNDLED_EXAMPLE_DIR), "left")
    job = GeneratorJob(rows=rows)
    template = average_template(data.demos, data.rates_hz).mean
    built = training_set(
        data, template, "pixel", "augmented", np.array([], int), -(-rows // 60), np.random.default_rng(0)
    )
    out = []
    for threads in (1, 2):
        for batch in (128, 256, 512, 1024):
            config = TrainConfig(batch_size=batch, max_epochs=1, threads=threads)
            start = time.perf_counter()
            train_generator(default_config(job.kind, 9, 25), built.inputs, built.trajectories, config)
            seconds = time.perf_counter() - start
            out.append((f"GRU 2×40, batch {batch}, {threads} thread(s)", f"{len(built.inputs) / seconds:,.0f} rows/s"))
    return out
