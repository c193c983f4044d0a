"""Evaluating trained models together: the report behind an evaluate job, the pipeline's last
stage and ``teachbench evaluate``."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

from server.evaluation.closed_loop import closed_loop, rate_table
from server.evaluation.evaluate import evaluate_model
from server.evaluation.report import EvaluatedModel, Report
from server.learning.checkpoint import load_generator, load_hand_selector
from server.learning.dataset import ArmData
from server.learning.hand_selector import HandSelector
from server.learning.methods import TrajectoryGenerator
from server.learning.pipeline import policy_from_meta, selector_rows
from server.learning.policy import ArmPolicy
from server.learning.specs import GeneratorJob, GeneratorMeta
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
    """The generators in ``models_dir`` (``*.npz``; ``*.pt``, written before 2026-12-25; named by
    file stem) and its hand selector, if any, as ``evaluate_models`` takes them."""
    selector_path = models_dir / SELECTOR_FILE
    paths = sorted(p for p in [*models_dir.glob("*.npz"), *models_dir.glob("*.pt")] if p != selector_path)
    if not paths and not selector_path.exists():
        raise ValueError(f"{models_dir}: no model files (*.npz, {SELECTOR_FILE})")
    generators = [(path.stem, *load_generator(path)) for path in paths]
    return generators, load_hand_selector(selector_path)[0] if selector_path.exists() else None


def acting_policies(generators: list[tuple[str, TrajectoryGenerator, GeneratorMeta]]) -> dict[str, ArmPolicy]:
    """Per arm, how the generator the closed loop uses first (``_primary_rank``) acts."""
    acting: dict[str, ArmPolicy] = {}
    for _, generator, meta in sorted(generators, key=lambda g: _primary_rank(g[2].job)):
        acting.setdefault(meta.arm, policy_from_meta(generator, meta))
    return acting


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
    report = Report(evaluated, selector, selector_rows(list(datas.values()))[:2] if selector else None)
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
