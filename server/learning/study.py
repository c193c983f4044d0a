"""Evaluating trained models together (the report behind ``evaluate``), and scoring and tabulating
the configurations of a method study (``server.jobs.study`` runs them)."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from server.learning.checkpoint import load_generator, load_hand_selector
from server.learning.dataset import ArmData
from server.learning.evaluate import rate_table
from server.learning.hand_selector import HandSelector
from server.learning.methods import TrajectoryGenerator
from server.learning.pipeline import closed_loop, evaluate_model, policy_from_meta, selector_rows, train_arm_generator
from server.learning.policy import ArmPolicy
from server.learning.report import EvaluatedModel, Report
from server.learning.specs import GeneratorJob, GeneratorMeta
from server.learning.train import TrainConfig
from server.robot import workbench as wb
from server.robot.robot_model import URDF_MODEL, RobotModel

SELECTOR_FILE = "hand-selector.npz"


def _primary_rank(job: GeneratorJob) -> tuple[bool, bool, bool]:
    """Which generator of an arm the report's closed loop uses first: the thesis's one-to-many GRU
    on augmented data, preferring its raw pixel inputs; failing that, whatever there is."""
    return job.kind != "gru", job.source != "augmented", job.input_mode != "pixel"


def load_directory(
    models_dir: Path,
) -> tuple[list[tuple[str, TrajectoryGenerator, GeneratorMeta]], HandSelector | None]:
    """The ``*.pt`` generators in ``models_dir`` (named by file stem) and its hand selector, if any,
    as ``evaluate_models`` takes them."""
    paths = sorted(models_dir.glob("*.pt"))
    selector_path = models_dir / SELECTOR_FILE
    if not paths and not selector_path.exists():
        raise ValueError(f"{models_dir}: no model files (*.pt, {SELECTOR_FILE})")
    generators = [(path.stem, *load_generator(path)) for path in paths]
    return generators, load_hand_selector(selector_path)[0] if selector_path.exists() else None


def evaluate_models(
    generators: list[tuple[str, TrajectoryGenerator, GeneratorMeta]],
    selector: HandSelector | None,
    datas: dict[str, ArmData],
    run_closed_loop: bool = True,
    off_grid: int = 24,
    seed: int = 0,
    progress: Callable[[int, int], None] | None = None,
    truth: RobotModel = URDF_MODEL,
) -> Report:
    """Every generator, each ``(name, generator, meta)`` (the name is its entry's in the report),
    on its arm's held-out grasps, the hand selector's CV table, and (with the selector) the closed
    loop in simulation: of each generator as it acts and, where it refines its final posture onto
    the seen mark, of the generator alone (which refinement would hide). Each arm's primary
    generators share loops (the selector picks the arm); every other generator gets its own, with
    the primary one on the other arm. ``truth``: the simulated robot the bench errors and the loop
    run on (the generators plan with their own model of it)."""
    loaded = []
    for name, generator, meta in generators:
        if meta.arm not in datas:
            raise ValueError(f"{name}: no {meta.arm}-arm data to evaluate it on")
        loaded.append((name, generator, meta, policy_from_meta(generator, meta)))
    primary: dict[str, str] = {}
    for name, _, meta, _ in sorted(loaded, key=lambda m: _primary_rank(m[2].job)):
        primary.setdefault(meta.arm, name)
    acting = {meta.arm: policy for name, _, meta, policy in loaded if primary[meta.arm] == name}
    loops = 0
    if run_closed_loop and selector is not None:
        others = [policy for name, _, meta, policy in loaded if primary[meta.arm] != name]
        refining = any(p.grasp_offset is not None for p in acting.values())
        loops = 1 + refining + sum(1 + (p.grasp_offset is not None) for p in others)
    per_loop = len(wb.PLACEMENTS) + off_grid
    total = len(loaded) + per_loop * loops

    evaluated = []
    for i, (name, generator, meta, _) in enumerate(loaded):
        evaluated.append(EvaluatedModel(name, meta, evaluate_model(generator, meta, datas[meta.arm], seed, truth)))
        if progress is not None:
            progress(i + 1, total)
    report = Report(evaluated, selector, selector_rows(list(datas.values())) if selector else None)
    if not loops or selector is None:
        return report
    camera = next(iter(datas.values())).camera
    finished = [0]

    def run(policies: dict[str, ArmPolicy]) -> list:
        before = len(loaded) + finished[0] * per_loop
        step = None if progress is None else (lambda done, _: progress(before + done, total))
        trials = closed_loop(selector, policies, camera, off_grid, seed, step, truth)
        finished[0] += 1
        return trials

    report.trials = run(acting)
    alone = None
    if any(p.grasp_offset is not None for p in acting.values()):
        alone = run({arm: replace(p, grasp_offset=None) for arm, p in acting.items()})
    for (name, _, meta, policy), model in zip(loaded, evaluated, strict=True):
        arm = meta.arm
        if primary[arm] == name:
            mine, mine_alone = report.trials, alone if policy.grasp_offset is not None else None
        else:
            mine = run({**acting, arm: policy})
            mine_alone = None
            if policy.grasp_offset is not None:
                mine_alone = run({**acting, arm: replace(policy, grasp_offset=None)})
        report.loops[model.name] = {
            "as_trained": rate_table(mine),
            "generator_alone": None if mine_alone is None else rate_table(mine_alone),
        }
    return report


SCORES = ("held_out_median_mm", "held_out_p90_mm", "between_median_mm", "robustness_growth_mm", "jerk_ratio")


@dataclass
class MethodResult:
    """One method on one arm over the folds (and seeds) of a comparison study."""

    arm: str
    method: str
    held_out_median_mm: list[float]  # per fold, the generator alone
    held_out_p90_mm: list[float]
    between_median_mm: list[float]  # placements between the taught ones, the generator alone
    robustness_growth_mm: list[float]
    jerk_ratio: list[float]
    train_seconds: list[float]
    # This arm's closed-loop successes and trials on and off the grid, summed over the folds and
    # seeds that ran the loop: {"on_grid": {"successes", "trials"}, "off_grid": …}.
    closed_loop: dict | None = None

    def add(self, scores: dict) -> None:
        for key in (*SCORES, "train_seconds"):
            getattr(self, key).append(scores[key])
        for where in ("on_grid", "off_grid"):
            if f"loop_{where}" in scores:
                successes, trials = scores[f"loop_{where}"]
                total = (self.closed_loop or {}).get(where, {"successes": 0, "trials": 0})
                self.closed_loop = {
                    **(self.closed_loop or {}),
                    where: {"successes": total["successes"] + successes, "trials": total["trials"] + trials},
                }


def train_and_score(
    data: ArmData, job: GeneratorJob, config: TrainConfig, heartbeat=None, truth: RobotModel = URDF_MODEL
) -> tuple[dict, TrajectoryGenerator, GeneratorMeta]:
    """One configuration (``job``'s method, fold and seed on ``data``'s arm) trained and evaluated
    (on the simulated robot ``truth``): its scores (``SCORES`` and ``train_seconds``), the generator
    and its metadata."""
    started = time.perf_counter()
    generator, meta = train_arm_generator(data, job, config, heartbeat=heartbeat)
    seconds = time.perf_counter() - started
    summary = evaluate_model(generator, meta, data, job.seed, truth).summary()
    scores = {
        "held_out_median_mm": summary["end_effector_mm"]["median"],
        "held_out_p90_mm": summary["end_effector_mm"]["p90"],
        "between_median_mm": summary["bench"]["between_mm"]["median"],
        "robustness_growth_mm": summary["robustness"]["median_growth_mm"],
        "jerk_ratio": summary["jerk_ratio"],
        "train_seconds": seconds,
    }
    return scores, generator, meta


def results_by_method(rows: list[dict]) -> list[MethodResult]:
    """Per-configuration result rows ({arm, method, status, scores…}) grouped per arm and method, in
    the order first seen; failed configurations are left out of the means."""
    grouped: dict[tuple[str, str], MethodResult] = {}
    for row in rows:
        if row["status"] == "succeeded":
            key = (row["arm"], row["method"])
            grouped.setdefault(key, MethodResult(*key, [], [], [], [], [], [])).add(row)
    return list(grouped.values())


def method_table(results: list[MethodResult]) -> list[str]:
    """The study as text lines: one block per arm, one row per method (means over the folds)."""
    lines = []
    for arm in dict.fromkeys(r.arm for r in results):
        lines.append(f"{arm} arm ({len(results[0].held_out_median_mm)} folds × seeds; generator alone, mm)")
        lines.append(
            f"  {'method':<8} {'held-out med':>12} {'p90':>6} {'between':>8} {'robust +':>9} {'jerk ×':>7} "
            f"{'loop grid':>10} {'loop off':>9} {'train s':>8}"
        )
        for r in (r for r in results if r.arm == arm):
            loop = r.closed_loop or {}

            def rate(where: str, loop=loop) -> str:
                row = loop.get(where)
                return f"{row['successes']}/{row['trials']}" if row else "–"

            lines.append(
                f"  {r.method:<8} {np.mean(r.held_out_median_mm):>12.1f} {np.mean(r.held_out_p90_mm):>6.1f} "
                f"{np.mean(r.between_median_mm):>8.1f} {np.mean(r.robustness_growth_mm):>+9.1f} "
                f"{np.mean(r.jerk_ratio):>7.2f} {rate('on_grid'):>10} {rate('off_grid'):>9} "
                f"{np.mean(r.train_seconds):>8.0f}"
            )
    return lines
