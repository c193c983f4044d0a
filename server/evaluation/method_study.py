"""A method study: many configurations (method × arm × held-out fold × seed), each trained and
evaluated on its own (``server.evaluation.executor`` runs them here, in processes or on Ray), and
the methods compared on what they share.

A configuration always trains on one thread, so its scores are the same wherever it runs; the
speed-up comes from running configurations side by side.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, replace
from typing import Any, Protocol

import numpy as np

from server.evaluation.closed_loop import closed_loop
from server.evaluation.evaluate import evaluate_model
from server.evaluation.executor import Outcome, Task, Where, run_all
from server.evaluation.statistics import (
    compare_paired_errors,
    compare_paired_successes,
    median_interval,
    significance_groups,
    success_rate,
)
from server.learning.checkpoint import state_fingerprint
from server.learning.dataset import ArmData
from server.learning.hand_selector import HandSelector
from server.learning.methods import TrajectoryGenerator
from server.learning.pipeline import policy_from_meta, train_arm_generator, train_selector
from server.learning.policy import ArmPolicy
from server.learning.specs import GeneratorJob, GeneratorMeta
from server.learning.training import TrainConfig
from server.robot.kinematics import ARMS
from server.robot.robot_model import URDF_MODEL, RobotModel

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


@dataclass(frozen=True)
class Configuration:
    method: str
    arm: str
    fold: int
    seed: int

    def __str__(self) -> str:
        return f"{self.method} {self.arm} fold {self.fold} seed {self.seed}"


def configurations(
    methods: list[str], arms: tuple[str, ...], folds: int, seeds: int, first_seed: int = 0
) -> list[Configuration]:
    """Every combination, method-major (a study's table fills method by method); seeds
    ``first_seed``, ``first_seed + 1``, …"""
    grid = itertools.product(methods, arms, range(folds), range(first_seed, first_seed + seeds))
    return [Configuration(method, arm, fold, seed) for method, arm, fold, seed in grid]


@dataclass(frozen=True)
class ArmBench:
    """What each configuration of one arm is scored on: the arm's data and, for the closed loop,
    the study's hand selector and how many placements off the grid (no selector: no loop)."""

    data: ArmData
    selector: HandSelector | None = None
    off_grid: int = 24
    truth: RobotModel = URDF_MODEL  # the simulated robot scores are measured on


@dataclass(frozen=True)
class ConfigurationTask:
    """What one configuration trains with: its job (method, fold, seed) and optimiser settings."""

    configuration: Configuration
    job: GeneratorJob
    config: TrainConfig


class StudyDesign(Protocol):
    """What a study is asked to run (a study job's params are one)."""

    @property
    def methods(self) -> list[str]: ...

    @property
    def arm(self) -> str:
        """left, right or both."""

    @property
    def folds(self) -> int: ...

    @property
    def seeds(self) -> int: ...

    @property
    def seed(self) -> int:
        """the first seed; also the hand selector's."""

    @property
    def off_grid(self) -> int:
        """closed-loop trials off the grid per configuration (-1: no loop)."""

    def training_settings(
        self, model: str, fold: int = 0, seed: int | None = None
    ) -> tuple[GeneratorJob, TrainConfig]: ...


def on_one_thread(settings: tuple[GeneratorJob, TrainConfig]) -> tuple[GeneratorJob, TrainConfig]:
    """A configuration's training settings, on one thread (see the module's docstring)."""
    job, config = settings
    return job, replace(config, threads=1)


def score_configuration(
    benches: dict[str, ArmBench], task: ConfigurationTask, check: Callable[[], None] | None = None
) -> dict[str, Any]:
    """One configuration's scores (``train_and_score``'s, the trained state's fingerprint and, with
    a selector, the arm's closed-loop successes and trials on and off the grid), computed on one
    thread (see the module's docstring): torch's and the BLAS libraries' (numpy, scikit-learn),
    whose summation order otherwise follows the thread count a machine or a Ray worker gives them."""
    import torch
    from threadpoolctl import threadpool_limits

    bench, job = benches[task.configuration.arm], task.job
    started = time.perf_counter()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(1):
            scores, generator, meta = train_and_score(bench.data, job, task.config, check, bench.truth)
            scores["state_sha256"] = state_fingerprint(generator)
            if bench.selector is not None:
                arm = bench.data.arm
                policies: dict[str, ArmPolicy] = {arm: policy_from_meta(generator, meta)}
                trials = closed_loop(
                    bench.selector, policies, bench.data.camera, bench.off_grid, job.seed, truth=bench.truth
                )
                scores["loop_trials"] = [
                    {"on_grid": t.on_grid, "success": t.success, "distance_mm": t.distance_mm}
                    for t in trials
                    if t.expected_arm == arm
                ]
            scores["configuration_seconds"] = time.perf_counter() - started  # training, evaluation and loop
            return scores
    finally:
        torch.set_num_threads(threads)


def study_row(outcome: Outcome) -> dict[str, Any]:
    """A configuration's result row: what it is, succeeded or failed, its scores or its error."""
    row: dict[str, Any] = {**asdict(outcome.item.configuration)}
    row["status"] = "succeeded" if outcome.succeeded else "failed"
    if outcome.attempts is not None:
        row["attempts"] = outcome.attempts
    if outcome.node is not None:
        row["node"] = outcome.node
    return {**row, **(outcome.result or {"error": outcome.error})}


def run_configurations(
    benches: dict[str, ArmBench],
    todo: list[ConfigurationTask],
    where: Where,
    on_row: Callable[[dict], None] = lambda row: None,
    check: Callable[[], None] = lambda: None,
    task: Task = score_configuration,
) -> tuple[list[dict], float]:
    """The configurations' result rows (in ``todo``'s order) and the wall time."""
    outcomes, seconds = run_all(task, benches, todo, where, lambda outcome: on_row(study_row(outcome)), check)
    return [study_row(outcome) for outcome in outcomes], seconds


def run_study(
    datas: dict[str, ArmData],
    design: StudyDesign,
    where: Where,
    on_row: Callable[[dict], None],
    check: Callable[[], None],
    truth: RobotModel = URDF_MODEL,
) -> dict[str, Any]:
    """Every configuration of ``design`` (method × arm × held-out fold × seed) trained and scored on
    its own (with ``design.off_grid`` ≥ 0 also in the closed loop, one hand selector trained on
    both arms' ``datas`` for all); the result rows, the table per arm and method, counts and the
    wall time."""
    arms = ARMS if design.arm == "both" else (design.arm,)
    selector = train_selector([datas[arm] for arm in ARMS], seed=design.seed)[0] if design.off_grid >= 0 else None
    benches = {arm: ArmBench(datas[arm], selector, design.off_grid, truth) for arm in arms}
    todo = [
        ConfigurationTask(c, *on_one_thread(design.training_settings(c.method, c.fold, c.seed)))
        for c in configurations(design.methods, arms, design.folds, design.seeds, design.seed)
    ]
    rows, wall_seconds = run_configurations(benches, todo, where, on_row, check)
    succeeded = [r for r in rows if r["status"] == "succeeded"]
    results = results_by_method(rows)
    return {
        "configurations": len(todo),
        "succeeded": len(succeeded),
        "failed": len(rows) - len(succeeded),
        "executor": str(where),
        "nodes": len({r["node"] for r in rows if "node" in r}) or 1,  # the cluster's machines it used
        "wall_seconds": wall_seconds,
        "table": method_table(results) if succeeded else [],
        "methods": [r.summary() for r in results],
        "comparisons": compare_methods(results) if succeeded else {},
        "rows": rows,
    }
