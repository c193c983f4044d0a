"""Learning-pipeline benchmarks: augmentation at the thesis's size, and the chapter-5 study."""

from __future__ import annotations

import json
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from server.core.records import load_data_dir
from server.evaluation.closed_loop import rate_table
from server.evaluation.evaluate import evaluate_model
from server.evaluation.executor import HERE, Where
from server.evaluation.method_study import run_study
from server.evaluation.models import SELECTOR_FILE, evaluate_models, load_directory
from server.jobs.kinds import validate_params
from server.learning.checkpoint import save_generator, save_hand_selector
from server.learning.dataset import arm_data, training_set
from server.learning.generators import default_config
from server.learning.methods import METHODS
from server.learning.networks.training import train_generator
from server.learning.pipeline import (
    held_out_folds,
    train_arm_generator,
    train_selector,
)
from server.learning.segmentation import SegmentedDemo, boundaries, fit_segmenter, teacher_segments, window_labels
from server.learning.specs import THESIS_ROWS_PER_ARM, GeneratorJob
from server.learning.template import average_template
from server.learning.training import TrainConfig
from server.learning.transform import augment
from server.robot.kinematics import arm_limits
from server.sim.example_data import BUNDLED_EXAMPLE_DIR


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


TEACHBENCH, _ = validate_params("train", {"preset": "teachbench"}).training_settings("gru")  # what a train job runs
THESIS, _ = validate_params("train", {"preset": "thesis"}).training_settings("gru")


def _trained(datas, job, config, out: Path) -> dict[str, float]:
    """Train ``job`` for both arms into ``out``; returns the training seconds per arm."""
    seconds = {}
    for arm, data in datas.items():
        start = time.perf_counter()
        generator, meta = train_arm_generator(data, job, config)
        seconds[arm] = time.perf_counter() - start
        name = f"{job.kind}-{job.source}-{job.input_mode}-synth{job.synthesise_mm:g}-fold{job.fold}"
        save_generator(out / f"{arm}-{name}.pt", generator, meta)
    return seconds


def _mm(summary: dict) -> str:
    return f"{summary['median']:.1f} / {summary['p90']:.1f}"


def _model_rows(report) -> list[tuple[str, str]]:
    rows = []
    for m in report.models:
        s = m.evaluation.summary()
        synth = m.meta.job.synthesise_mm
        name = f"{m.arm} {m.label}{f' +grasps every {synth:g} mm' if synth else ''}"
        rows.append(
            (
                name,
                f"held-out median / p90 {_mm(s['end_effector_mm'])} mm; bench: grid {_mm(s['bench']['grid_mm'])}, "
                f"between {_mm(s['bench']['between_mm'])} mm; last-step {m.evaluation.per_step_rad[-1]:.4f} rad; "
                f"robustness growth {s['robustness']['median_growth_mm']:+.1f} mm; jerk ×{s['jerk_ratio']:.2f}; "
                f"limit violations {s['limit_violations']['trajectories']}/{s['limit_violations']['of']}",
            )
        )
        if m.meta.job.refine and s["refined"]:
            r = s["refined"]
            rows.append(
                (
                    f"{name}, final posture refined",
                    f"held-out {_mm(r['end_effector_mm'])} mm; bench: grid {_mm(r['bench']['grid_mm'])}, "
                    f"between {_mm(r['bench']['between_mm'])} mm",
                )
            )
    return rows


def _loop_rows(title: str, report) -> list[tuple[str, str]]:
    rates = rate_table(report.trials)
    contacts = sum(t.hit_bench for t in report.trials)
    return [
        (
            f"closed loop, {title}, {where.replace('_', ' ')}",
            ", ".join(
                f"{arm} {rates[where][arm]['successes']}/{rates[where][arm]['trials']}"
                for arm in ("left", "right", "overall")
            ),
        )
        for where in ("on_grid", "off_grid")
    ] + [(f"closed loop, {title}: trials touching the bench", f"{contacts}/{len(report.trials)}")]


def pipeline_study(epochs: int = 12, comparison_rows: int = 30_000) -> list[tuple[str, str]]:
    """The thesis's method and teachbench's preset on the example data, trained and evaluated from
    scratch: held-out grasps, errors over the bench (grid and between), all rotating folds, the closed
    loop (24 grid + 48 random placements). Other generator kinds on ``comparison_rows`` rows."""
    data = load_data_dir(BUNDLED_EXAMPLE_DIR)
    datas = {arm: arm_data(data, arm) for arm in ("left", "right")}
    config = TrainConfig(max_epochs=epochs, patience=4)
    out_rows: list[tuple[str, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        selector, _ = train_selector(list(datas.values()))
        reports = {}
        for title, job in (("thesis", THESIS), ("teachbench", TEACHBENCH)):
            directory = Path(tmp) / title
            for arm, seconds in _trained(datas, job, config, directory).items():
                out_rows.append(
                    (f"train {title} preset, {arm} arm ({job.rows:,} rows, ≤ {epochs} epochs)", f"{seconds:.0f} s")
                )
            save_hand_selector(directory / SELECTOR_FILE, selector, {})
            reports[title] = evaluate_models(*load_directory(directory), datas, run_closed_loop=True, off_grid=48)
            out_rows += _model_rows(reports[title])
        others = Path(tmp) / "others"
        for job in (
            GeneratorJob(source="original", rows=comparison_rows),
            GeneratorJob(kind="gru-m2m", rows=comparison_rows),
            GeneratorJob(kind="lstm", rows=comparison_rows),
        ):
            _trained(datas, job, config, others)
        out_rows += _model_rows(evaluate_models(*load_directory(others), datas, run_closed_loop=False))
        out_rows.append(
            (
                "SVM 10-fold accuracy",
                f"{100 * selector.best_accuracy:.1f}% (C={selector.best_c:g}, γ={selector.best_gamma:g})",
            )
        )
        for title, report in reports.items():
            out_rows += _loop_rows(f"{title} preset", report)
        out_rows += _all_folds(datas, config)
    return out_rows


def _all_folds(datas, config) -> list[tuple[str, str]]:
    """Every rotating held-out fold of the teachbench preset: the mean of the per-fold medians."""
    rows = []
    for arm, data_arm in datas.items():
        alone, refined = [], []
        folds = len(held_out_folds(data_arm))
        for fold in range(folds):
            generator, meta = train_arm_generator(data_arm, replace(TEACHBENCH, fold=fold), config)
            summary = evaluate_model(generator, meta, data_arm).summary()
            alone.append(summary["end_effector_mm"]["median"])
            refined.append(summary["refined"]["end_effector_mm"]["median"])
        for title, values in (("generator", alone), ("refined", refined)):
            rows.append(
                (
                    f"{arm} teachbench preset over all {folds} held-out folds, {title}",
                    f"mean of per-fold medians {np.mean(values):.1f} mm (max {np.max(values):.1f}; "
                    f"{', '.join(f'{v:.1f}' for v in values)})",
                )
            )
    return rows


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


def data_efficiency(
    method: str = "promp", robot_seed: int = 2, draws: int = 10, processes: int = 2, off_grid: int = 24
) -> list[tuple[str, str]]:
    """``teachbench curve``: the example data taught on a robot with errors (``robot_seed``),
    ``method`` (teachbench preset) after teaching 2–12 targets per arm chosen by each strategy,
    scored on that robot; the table it prints, the wall time and where the full result went."""
    from server.config import Settings
    from server.evaluation.curve import run_curve_study
    from server.robot.robot_model import robot_errors
    from server.sim.example_data import example_dir

    out = Path(tempfile.mkdtemp(prefix="teachbench-curve-"))
    pool = load_data_dir(example_dir(Settings(data_dir=out, robot_errors=str(robot_seed))))
    datas = {arm: arm_data(pool, arm) for arm in ("left", "right")}
    params = validate_params("curve", {"methods": [method], "draws": draws, "off_grid": off_grid})
    where = Where(processes)
    result = run_curve_study(datas, params, robot_errors(robot_seed), where, lambda point: None, lambda: None)
    (out / "curve.json").write_text(json.dumps(result))
    return [
        *((line, "") for line in result["table"]),
        (f"{len(result['points'])} points in {processes} processes", f"{result['wall_seconds']:.0f} s"),
        ("full result", str(out / "curve.json")),
    ]


def _burn(stop) -> None:
    while not stop.is_set():
        sum(i * i for i in range(10_000))


def determinism_under_load(busy_processes: int = 2) -> list[tuple[str, str]]:
    """The teachbench preset's left-arm generator trained twice with one seed, on an idle machine
    and with ``busy_processes`` processes spinning on every core: are the weights identical?"""
    import multiprocessing

    data = arm_data(load_data_dir(BUNDLED_EXAMPLE_DIR), "left")
    job = replace(TEACHBENCH, rows=6_000)
    config = TrainConfig(max_epochs=4, patience=4)
    start = time.perf_counter()
    idle, _ = train_arm_generator(data, job, config)
    idle_s = time.perf_counter() - start
    stop = multiprocessing.Event()
    burners = [multiprocessing.Process(target=_burn, args=(stop,)) for _ in range(busy_processes)]
    for p in burners:
        p.start()
    try:
        start = time.perf_counter()
        busy, _ = train_arm_generator(data, job, config)
        busy_s = time.perf_counter() - start
    finally:
        stop.set()
        for p in burners:
            p.join()
    same = all(
        np.array_equal(a.detach().numpy(), b.detach().numpy())
        for a, b in zip(idle.network.state_dict().values(), busy.network.state_dict().values(), strict=True)
    )
    return [
        (
            f"same seed, idle ({idle_s:.0f} s) vs {busy_processes} busy processes ({busy_s:.0f} s)",
            "identical weights" if same else "DIFFERENT weights",
        )
    ]


def method_study(folds: int = 3, seeds: int = 3, off_grid: int = 24, ray_cpus: int = 2) -> list[tuple[str, str]]:
    """Every generator method with the teachbench preset's data on ``folds`` held-out folds and
    ``seeds`` seeds (by default the full study: 3 × 3), on a local Ray instance of ``ray_cpus``
    CPUs (0: one after another): the table ``teachbench study`` prints, the wall time, each
    method's share of the configurations' time, and what the full study would take here from the
    configurations' own times."""
    data = load_data_dir(BUNDLED_EXAMPLE_DIR)
    datas = {arm: arm_data(data, arm) for arm in ("left", "right")}
    params = validate_params("study", {"methods": list(METHODS), "folds": folds, "seeds": seeds, "off_grid": off_grid})
    where = HERE
    if ray_cpus:
        import ray

        ray.init(num_cpus=ray_cpus, _temp_dir=tempfile.mkdtemp(prefix="ray", dir="/tmp"), include_dashboard=False)
        where = Where(ray_address=ray.get_runtime_context().gcs_address)
    try:
        result = run_study(datas, params, where, lambda row: None, lambda: None)
    finally:
        if ray_cpus:
            ray.shutdown()
    configurations = result["configurations"]
    by_method: dict[str, float] = {}
    for row in result["rows"]:
        by_method[row["method"]] = by_method.get(row["method"], 0.0) + row.get("configuration_seconds", 0.0)
    cpu_seconds = sum(by_method.values())
    full = cpu_seconds / configurations * len(METHODS) * 2 * 3 * 3 / max(1, ray_cpus)
    (Path(tempfile.gettempdir()) / "method-study.json").write_text(json.dumps(result))
    shares = ", ".join(
        f"{method} {seconds / cpu_seconds:.0%}" for method, seconds in sorted(by_method.items(), key=lambda m: -m[1])
    )
    return [
        *((line, "") for line in result["table"]),
        (f"{configurations} configurations on {result['executor']}", f"{result['wall_seconds']:.0f} s"),
        (f"configurations' time, one core each: {cpu_seconds:,.0f} s, by method", shares),
        (
            "the full study (every method, 2 arms, 3 folds, 3 seeds) at these configurations' times",
            f"{full / 60:.0f} min",
        ),
    ]


def segmentation_study(labelled: int = 3) -> list[tuple[str, str]]:
    """Lin's segmenter on the example data: the teacher segments ``labelled`` demos per arm, the SVM
    proposes segments for the rest; boundary error against the teacher's own and window accuracy."""
    data = load_data_dir(BUNDLED_EXAMPLE_DIR)
    rows = []
    for arm in ("left", "right"):
        demos = [
            SegmentedDemo(d.samples, d.rate_hz, teacher_segments(arm, d.samples, d.rate_hz))
            for d in data.demos
            if d.arm == arm
        ]
        start = time.perf_counter()
        segmenter = fit_segmenter(demos[:labelled])
        errors, hits, windows = [], 0, 0
        for demo in demos[labelled:]:
            proposal = segmenter.propose(demo.samples, demo.rate_hz)
            proposed = boundaries(proposal)
            errors += [min(abs(t - p) for p in proposed) for t in boundaries(demo.segments)]
            truth = window_labels(demo)
            hits += int((window_labels(SegmentedDemo(demo.samples, demo.rate_hz, proposal)) == truth).sum())
            windows += len(truth)
        seconds = time.perf_counter() - start
        rows.append(
            (
                f"{arm}: {labelled} demos labelled, {len(demos) - labelled} proposed",
                f"boundary error median {np.median(errors):.2f} s, p90 {np.percentile(errors, 90):.2f} s; "
                f"windows right {100 * hits / windows:.0f}%; {seconds:.1f} s",
            )
        )
    return rows
