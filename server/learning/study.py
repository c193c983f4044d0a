"""Evaluating a directory of trained models against a data set: the report behind ``evaluate``."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from server.learning.checkpoint import load_generator, load_hand_selector
from server.learning.dataset import ArmData
from server.learning.evaluate import ArmPolicy
from server.learning.pipeline import closed_loop, evaluate_model, policy_from_meta, selector_rows
from server.learning.report import EvaluatedModel, Report
from server.robot import workbench as wb

SELECTOR_FILE = "hand-selector.pkl"


def primary_policies(models: list[tuple[EvaluatedModel, object]]) -> dict[str, ArmPolicy]:
    """Per arm, the model the closed loop uses: the thesis's one-to-many GRU on augmented data,
    preferring its raw pixel inputs; failing that, whatever there is."""
    chosen: dict[str, ArmPolicy] = {}

    def rank(model: tuple[EvaluatedModel, object]) -> tuple[bool, bool, bool]:
        job = model[0].meta["job"]
        return job["kind"] != "gru", job["source"] != "augmented", job["input_mode"] != "pixel"

    ranked = sorted(models, key=rank)
    for evaluated, generator in ranked:
        chosen.setdefault(evaluated.arm, policy_from_meta(generator, evaluated.meta))  # type: ignore[arg-type]
    return chosen


def evaluate_directory(
    models_dir: Path,
    datas: dict[str, ArmData],
    run_closed_loop: bool = True,
    off_grid: int = 24,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
) -> Report:
    """Every ``*.pt`` generator in ``models_dir`` on its arm's held-out grasps, the hand selector's
    CV table, and (with the selector) the closed loop in simulation."""
    paths = sorted(models_dir.glob("*.pt"))
    selector_path = models_dir / SELECTOR_FILE
    if not paths and not selector_path.exists():
        raise ValueError(f"{models_dir}: no model files (*.pt, {SELECTOR_FILE})")
    loop_steps = len(wb.PLACEMENTS) + off_grid if run_closed_loop and selector_path.exists() else 0
    total = len(paths) + loop_steps
    evaluated: list[tuple[EvaluatedModel, object]] = []
    for i, path in enumerate(paths):
        generator, meta = load_generator(path)
        if meta["arm"] not in datas:
            raise ValueError(f"{path.name}: no {meta['arm']}-arm data to evaluate it on")
        model = EvaluatedModel(path.stem, meta, evaluate_model(generator, meta, datas[meta["arm"]], seed))
        evaluated.append((model, generator))
        if progress is not None:
            progress(i + 1, total)
    selector = load_hand_selector(selector_path)[0] if selector_path.exists() else None
    report = Report([m for m, _ in evaluated], selector, selector_rows(list(datas.values())) if selector else None)
    if loop_steps and selector is not None:
        camera = next(iter(datas.values())).camera

        def step(done: int, _: int) -> None:
            if progress is not None:
                progress(len(paths) + done, total)

        report.trials = closed_loop(selector, primary_policies(evaluated), camera, off_grid, seed, step)
    return report
