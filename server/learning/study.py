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
from server.learning.statistics import (
    compare_paired_errors,
    compare_paired_successes,
    median_interval,
    significance_groups,
    success_rate,
)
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
# What each configuration's row keeps case by case, so that methods can be compared pair by pair:
# the held-out cases' errors (observations × starts), the bench placements' errors between the
# taught ones (the generator alone; one per placement) and, with the closed loop, this arm's trials.
CASES = ("held_out_cases_mm", "between_cases_mm")
CHECKPOINT_RULE = "the epoch with the lowest validation loss (early stopping)"


@dataclass
class MethodResult:
    """One method on one arm over the configurations (folds × seeds) of a comparison study: each
    succeeded configuration's row, keyed by (fold, seed)."""

    arm: str
    method: str
    rows: dict[tuple[int, int], dict]

    def cases(self, key: str, keys: list[tuple[int, int]] | None = None) -> np.ndarray:
        """``key``'s cases over ``keys`` (default: every configuration), concatenated in order."""
        chosen = sorted(self.rows) if keys is None else keys
        return np.concatenate([np.asarray(self.rows[k][key], float) for k in chosen] or [np.zeros(0)])

    def loop_outcomes(self, where: str | None = None, keys: list[tuple[int, int]] | None = None) -> np.ndarray:
        """``(N,)`` closed-loop successes of this arm's trials (``where``: on_grid, off_grid or
        both), in order over ``keys``."""
        chosen = sorted(self.rows) if keys is None else keys
        outcomes = [
            t["success"]
            for k in chosen
            for t in self.rows[k].get("loop_trials", [])
            if where is None or t["on_grid"] == (where == "on_grid")
        ]
        return np.asarray(outcomes, bool)

    @property
    def has_loop(self) -> bool:
        return any("loop_trials" in row for row in self.rows.values())

    def score(self, key: str) -> np.ndarray:
        return np.array([self.rows[k][key] for k in sorted(self.rows)], float)

    def summary(self) -> dict:
        """Every figure with its uncertainty: medians over cases with bootstrap intervals, rates
        with Wilson intervals, per-configuration scores as median [min–max] over configurations."""
        out = {
            "arm": self.arm,
            "method": self.method,
            "configurations": len(self.rows),
            "held_out_mm": median_interval(self.cases("held_out_cases_mm")).as_dict(),
            "between_mm": median_interval(self.cases("between_cases_mm")).as_dict(),
            **{key: _spread(self.score(key)) for key in ("robustness_growth_mm", "jerk_ratio", "train_seconds")},
        }
        if self.has_loop:
            out["closed_loop"] = {where: success_rate(self.loop_outcomes(where)).as_dict() for where in LOOP_PARTS}
        return out


LOOP_PARTS = ("on_grid", "off_grid")


def _spread(values: np.ndarray) -> dict:
    return {"median": float(np.median(values)), "min": float(values.min()), "max": float(values.max())}


def train_and_score(
    data: ArmData, job: GeneratorJob, config: TrainConfig, heartbeat=None, truth: RobotModel = URDF_MODEL
) -> tuple[dict, TrajectoryGenerator, GeneratorMeta]:
    """One configuration (``job``'s method, fold and seed on ``data``'s arm) trained and evaluated
    (on the simulated robot ``truth``): its scores (``SCORES``, ``CASES`` and ``train_seconds``), the
    generator and its metadata."""
    started = time.perf_counter()
    generator, meta = train_arm_generator(data, job, config, heartbeat=heartbeat)
    seconds = time.perf_counter() - started
    evaluation = evaluate_model(generator, meta, data, job.seed, truth)
    summary = evaluation.summary()
    scores = {
        "held_out_median_mm": summary["end_effector_mm"]["median"],
        "held_out_p90_mm": summary["end_effector_mm"]["p90"],
        "between_median_mm": summary["bench"]["between_mm"]["median"],
        "robustness_growth_mm": summary["robustness"]["median_growth_mm"],
        "jerk_ratio": summary["jerk_ratio"],
        "train_seconds": seconds,
        "held_out_cases_mm": np.round(evaluation.errors_mm, 3).tolist(),
        "between_cases_mm": np.round(evaluation.bench.between_mm, 3).tolist(),
    }
    return scores, generator, meta


def results_by_method(rows: list[dict]) -> list[MethodResult]:
    """Per-configuration result rows ({arm, method, fold, seed, status, scores…}) grouped per arm and
    method, in the order first seen; failed configurations are left out."""
    grouped: dict[tuple[str, str], MethodResult] = {}
    for row in rows:
        if row["status"] == "succeeded":
            key = (row["arm"], row["method"])
            grouped.setdefault(key, MethodResult(*key, {})).rows[(row["fold"], row["seed"])] = row
    return list(grouped.values())


def compare_methods(results: list[MethodResult]) -> dict[str, dict]:
    """Per arm, every pair of methods on what they share (the configurations both ran, so the
    same held-out fold, seed, placements, views and starts): Wilcoxon on the paired bench errors
    between the taught placements and McNemar on the paired closed-loop trials, Holm-adjusted
    within the arm; and the significance groups of each measure."""
    out: dict[str, dict] = {}
    for arm in dict.fromkeys(r.arm for r in results):
        mine = {r.method: r for r in results if r.arm == arm}
        shared = sorted(set.intersection(*(set(r.rows) for r in mine.values())))
        errors = {name: r.cases("between_cases_mm", shared) for name, r in mine.items()}
        ranked = sorted(errors, key=lambda name: float(np.median(errors[name])) if len(errors[name]) else np.inf)
        error_pairs = compare_paired_errors(errors) if len(mine) > 1 else []
        block: dict = {
            "configurations": [list(k) for k in shared],
            "between_mm": {
                "test": "Wilcoxon signed-rank, Holm-adjusted",
                "pairs": [c.as_dict() for c in error_pairs],
                "groups": significance_groups(ranked, error_pairs),
            },
        }
        if all(r.has_loop for r in mine.values()):
            outcomes = {name: r.loop_outcomes(None, shared) for name, r in mine.items()}
            by_rate = sorted(outcomes, key=lambda name: -float(np.mean(outcomes[name])) if len(outcomes[name]) else 0)
            loop_pairs = compare_paired_successes(outcomes) if len(mine) > 1 else []
            block["closed_loop"] = {
                "test": "exact McNemar (binomial on discordant trials), Holm-adjusted",
                "pairs": [c.as_dict() for c in loop_pairs],
                "groups": significance_groups(by_rate, loop_pairs),
            }
        out[arm] = block
    return out


def method_table(results: list[MethodResult]) -> list[str]:
    """The study as text lines: one block per arm, one row per method; medians with bootstrap 95 %
    intervals over the cases, closed-loop successes with Wilson 95 % intervals, and each measure's
    significance group (methods sharing a letter are not separated by the paired tests)."""
    comparisons = compare_methods(results)
    lines = []
    for arm, block in comparisons.items():
        mine = [r for r in results if r.arm == arm]
        configurations = {len(r.rows) for r in mine}
        folds = sorted({f for r in mine for f, _ in r.rows})
        seeds = sorted({s for r in mine for _, s in r.rows})
        lines.append(
            f"{arm} arm: {'/'.join(map(str, sorted(configurations)))} configurations per method "
            f"({len(folds)} held-out folds × {len(seeds)} seeds; the seed sets the weights, the starts and "
            f"the placements); checkpoint: {CHECKPOINT_RULE}; the generator alone, mm, median [95 % CI]"
        )
        lines.append(
            f"  {'method':<8} {'held-out (cases)':>26} {'between taught (placements)':>30} {'g':>3} "
            f"{'loop grid':>16} {'loop off grid':>16} {'g':>3} {'robust +':>8} {'jerk ×':>7} {'train s':>8}"
        )
        loop_groups = block.get("closed_loop", {}).get("groups", {})
        for r in mine:
            held, between = median_interval(r.cases("held_out_cases_mm")), median_interval(r.cases("between_cases_mm"))
            grid, off = (success_rate(r.loop_outcomes(where)) for where in LOOP_PARTS)
            lines.append(
                f"  {r.method:<8} {f'{held} ({held.cases})':>26} {f'{between} ({between.cases})':>30} "
                f"{block['between_mm']['groups'][r.method]:>3} {str(grid):>16} {str(off):>16} "
                f"{loop_groups.get(r.method, '–'):>3} {np.median(r.score('robustness_growth_mm')):>+8.1f} "
                f"{np.median(r.score('jerk_ratio')):>7.2f} {np.median(r.score('train_seconds')):>8.0f}"
            )
        lines.append(
            "  g: significance group (paired tests, Holm-adjusted, α = 0.05; sharing a letter = not separated); "
            "robust +, jerk ×, train s: median over configurations"
        )
    return lines
