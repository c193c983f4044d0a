"""Evaluation of trained models (thesis chapter 5): errors, robustness, smoothness, closed loop.

Pure functions compute each measure from arrays; ``closed_loop.py`` drives the pybullet scene;
``report.py`` puts them together into the JSON report and its plots.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from server.evaluation.closed_loop import off_grid_placements
from server.evaluation.coverage import BenchMap, measure_bench_map, teach_next
from server.learning.dataset import ArmData, observation_features
from server.learning.methods import TrajectoryGenerator
from server.learning.pipeline import held_out_indices, policy_from_meta
from server.learning.policy import ArmPolicy
from server.learning.specs import GeneratorMeta
from server.learning.transform import START_SPREAD, transform_to_endpoints
from server.robot import workbench as wb
from server.robot.camera import CameraModel, project
from server.robot.kinematics import Arm, arm_fk, arm_limits
from server.robot.robot_model import URDF_MODEL, RobotModel
from server.sim.demonstrator import sample_head_angles, varied_rest


def end_effector_errors_mm(arm: Arm, final: np.ndarray, taught: np.ndarray) -> np.ndarray:
    """Distance ``(N,)`` in mm between the grasp points of postures ``final`` and ``taught`` ``(N,5)``."""
    reached, _ = arm_fk(arm, np.asarray(final, float))
    wanted, _ = arm_fk(arm, np.asarray(taught, float))
    return 1000.0 * np.linalg.norm(reached - wanted, axis=1)


def summarise(errors: np.ndarray, bins: int = 20) -> dict:
    """Mean, median, p90, max and a histogram of ``errors`` ``(N,)``."""
    errors = np.asarray(errors, float)
    low, high = (float(errors.min()), float(errors.max())) if len(errors) else (0.0, 1.0)
    # Errors that differ by less than a few floating-point steps (a lookup's, replaying a taught
    # demo) cannot be cut into ``bins`` distinct bins, and numpy refuses: such a spread is none,
    # so they get the unit-wide range numpy gives equal values.
    if high - low <= 1e-9 * max(1.0, abs(high)):
        low, high = low - 0.5, high + 0.5
    counts, edges = np.histogram(errors, bins=bins, range=(low, high))
    return {
        "count": int(len(errors)),
        "mean": float(errors.mean()),
        "median": float(np.median(errors)),
        "p90": float(np.percentile(errors, 90)),
        "max": float(errors.max()),
        "histogram": {"counts": counts.tolist(), "edges": edges.tolist()},
    }


def per_step_error(generated: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Root-mean-square joint error ``(S,)`` in rad per step, over rows and joints of ``(N,S,5)``."""
    return np.sqrt(((generated - reference) ** 2).mean(axis=(0, 2)))


def mean_squared_jerk(trajectories: np.ndarray) -> np.ndarray:
    """Mean squared third difference ``(N,)`` of ``(N,S,5)`` (per step; the same S throughout)."""
    third = np.diff(np.atleast_3d(trajectories), n=3, axis=-2)
    return (third**2).mean(axis=(-2, -1))


def limit_violations(arm: Arm, trajectories: np.ndarray) -> dict:
    """How many trajectories ``(N,S,5)`` leave the joint limits anywhere, and by how much at most."""
    lower, upper = arm_limits(arm)
    excess = np.maximum(lower - trajectories, trajectories - upper).max(axis=(1, 2))
    return {
        "trajectories": int((excess > 0).sum()),
        "of": int(len(trajectories)),
        "max_rad": float(max(0, excess.max())),
    }


def perturbed_inputs(
    features: np.ndarray, start: np.ndarray, count: int, rng: np.random.Generator, spread: float = START_SPREAD
) -> tuple[np.ndarray, np.ndarray]:
    """``count`` inputs ``(count,F)`` for one observation's features with starts ``start ± spread``."""
    starts = start + rng.uniform(-spread, spread, (count, len(start)))
    return np.concatenate([np.tile(features, (count, 1)), starts], axis=1).astype(np.float32), starts


def _cases(
    features: np.ndarray, start: np.ndarray, per_row: int, lower: np.ndarray, upper: np.ndarray, rng
) -> tuple[np.ndarray, np.ndarray]:
    """Inputs ``(R·per_row, F)`` for feature rows ``(R,F')`` with starts ``start ± 0.2`` (clipped),
    and the feature row ``(R·per_row,)`` each came from."""
    inputs = []
    for row in features:
        x, starts = perturbed_inputs(row, start, per_row, rng)
        x[:, -5:] = np.clip(starts, lower, upper)
        inputs.append(x)
    return np.concatenate(inputs), np.repeat(np.arange(len(features)), per_row)


@dataclass
class ModelEvaluation:
    """Measures of one generator on its held-out grasps; the arrays feed the report's plots."""

    errors_mm: np.ndarray  # (N,) last step vs J_T on the held-out cases
    seen_errors_mm: np.ndarray  # (M,) the same on the training grasps from new starts (random split)
    per_step_rad: np.ndarray  # (S,) against the transform model's trajectory for the same endpoints
    jerk_ratio: float  # median jerk of generated trajectories / the template's
    limits: dict
    robust_errors_mm: np.ndarray  # (cases × starts,) with perturbed starts
    robust_baseline_mm: np.ndarray  # (cases,) the same cases from the template's own start
    example: np.ndarray  # (20,S,5) generated from perturbed starts for one held-out case (Fig. 5.3)
    example_taught: np.ndarray  # (5,)
    bench: BenchErrors  # the generator alone, over the bench
    bench_map: BenchMap  # the generator alone over the reachable bench, on a grid
    held_out_targets: np.ndarray  # (K,) indices of the held-out targets behind errors_mm
    refined_errors_mm: np.ndarray | None = None  # held-out cases with the final posture refined
    refined_bench: BenchErrors | None = None

    def summary(self) -> dict:
        robust, base = summarise(self.robust_errors_mm), summarise(self.robust_baseline_mm)
        refined = None
        if self.refined_errors_mm is not None and self.refined_bench is not None:
            refined = {"end_effector_mm": summarise(self.refined_errors_mm), "bench": self.refined_bench.summary()}
        return {
            "bench": self.bench.summary(),
            "bench_map": self.bench_map.as_dict(),
            "teach_next": teach_next(self.bench_map, 3),
            "refined": refined,
            "end_effector_mm": summarise(self.errors_mm),
            "held_out_targets": self.held_out_targets.tolist(),
            "seen_grasps_mm": summarise(self.seen_errors_mm),
            "per_step_rad": self.per_step_rad.tolist(),
            "jerk_ratio": self.jerk_ratio,
            "limit_violations": self.limits,
            "robustness": {
                "perturbed_mm": robust,
                "unperturbed_mm": base,
                "median_growth_mm": robust["median"] - base["median"],
            },
        }


def evaluate_generator(
    policy: ArmPolicy,
    data: ArmData,
    template: np.ndarray,
    held_out: np.ndarray,
    rng: np.random.Generator,
    refining: ArmPolicy | None = None,
    starts_per_observation: int = 20,
    robustness_cases: int = 5,
    robustness_starts: int = 1000,
    truth: RobotModel = URDF_MODEL,
) -> ModelEvaluation:
    """Every measure of chapter 5 for the policy's generator on the observations of the
    ``held_out`` targets, and its errors over the bench (on the simulated robot ``truth``); with
    ``refining`` (the same generator refining its final posture onto the seen mark), the held-out
    and bench errors again as it acts."""
    generator, mode = policy.generator, policy.mode
    rows = np.flatnonzero(np.isin(data.observation_target, held_out))
    if len(rows) == 0:
        raise ValueError("no observations of the held-out targets")
    features = observation_features(data.observations[rows], mode, data.camera, policy.robot)
    taught = data.targets[data.observation_target[rows]]
    lower, upper = arm_limits(data.arm)
    inputs_all, owner = _cases(features, template[0], starts_per_observation, lower, upper, rng)
    generated = generator.generate(inputs_all)
    # The thesis's random split: test rows share their grasps with training (new starts only).
    seen_rows = np.flatnonzero(~np.isin(data.observation_target, held_out))
    seen_inputs, seen_owner = _cases(
        observation_features(data.observations[seen_rows], mode, data.camera, policy.robot),
        template[0],
        5,
        lower,
        upper,
        rng,
    )
    seen_taught = data.targets[data.observation_target[seen_rows]][seen_owner]
    reference = transform_to_endpoints(template, inputs_all[:, -5:].astype(float), taught[owner])

    cases = rng.choice(len(rows), size=min(robustness_cases, len(rows)), replace=False)
    robust, baseline = [], []
    for i in cases:
        x, _ = perturbed_inputs(features[i], template[0], robustness_starts, rng)
        x[:, -5:] = np.clip(x[:, -5:], lower, upper)
        robust.append(end_effector_errors_mm(data.arm, generator.generate(x)[:, -1], np.tile(taught[i], (len(x), 1))))
        own = np.concatenate([features[i], template[0]])[None].astype(np.float32)
        baseline.append(end_effector_errors_mm(data.arm, generator.generate(own)[:, -1], taught[i][None])[0])
    example_inputs, _ = perturbed_inputs(features[cases[0]], template[0], 20, rng)
    example_inputs[:, -5:] = np.clip(example_inputs[:, -5:], lower, upper)
    refined_errors = refined_bench = None
    if refining is not None:
        final = refining.plan(data.observations[rows][owner], inputs_all[:, -5:], data.camera)[:, -1]
        refined_errors = end_effector_errors_mm(data.arm, final, taught[owner])
        refined_bench = bench_errors(refining, data.camera, np.random.default_rng(1), truth=truth)
    return ModelEvaluation(
        errors_mm=end_effector_errors_mm(data.arm, generated[:, -1], taught[owner]),
        seen_errors_mm=end_effector_errors_mm(data.arm, generator.generate(seen_inputs)[:, -1], seen_taught),
        per_step_rad=per_step_error(generated, reference),
        jerk_ratio=float(np.median(mean_squared_jerk(generated)) / mean_squared_jerk(template[None])[0]),
        limits=limit_violations(data.arm, generated),
        robust_errors_mm=np.concatenate(robust),
        robust_baseline_mm=np.array(baseline),
        example=generator.generate(example_inputs),
        example_taught=taught[cases[0]],
        bench=bench_errors(policy, data.camera, np.random.default_rng(1), truth=truth),
        bench_map=measure_bench_map(policy, data, np.setdiff1d(np.arange(len(data.targets)), held_out), rng),
        refined_errors_mm=refined_errors,
        refined_bench=refined_bench,
        held_out_targets=np.asarray(held_out, int),
    )


@dataclass
class BenchErrors:
    """Grasp-point error against the mark's centre over the bench (simulated workbench): on the grid
    placements of the arm's side and between them, fresh head angles, starts within ±0.15 rad."""

    grid_xy: np.ndarray  # (G,2)
    grid_mm: np.ndarray  # (G,)
    between_xy: np.ndarray  # (B,2)
    between_mm: np.ndarray  # (B,)

    def summary(self) -> dict:
        return {
            "grid_mm": summarise(self.grid_mm),
            "between_mm": summarise(self.between_mm),
            "between": {"xy": self.between_xy.tolist(), "mm": self.between_mm.tolist()},
        }


def bench_errors(
    policy: ArmPolicy,
    camera: CameraModel,
    rng: np.random.Generator,
    between: int = 60,
    repeats: int = 3,
    truth: RobotModel = URDF_MODEL,
) -> BenchErrors:
    """What the policy reaches for cubes it may never have seen: each of its side's grid placements
    ``repeats`` times, and ``between`` random placements inside their hull at least 1 cm from any of
    them; the mark seen through ``truth``'s camera from head angles that keep it in view, the
    reached grasp point by ``truth``'s arm (the simulated robot; the policy plans with its own
    model of it)."""
    grid = wb.PLACEMENTS[wb.on_arm_side(wb.PLACEMENTS, policy.arm)]
    inside = off_grid_placements(len(wb.PLACEMENTS) * 20, rng)
    inside = inside[wb.on_arm_side(inside, policy.arm)]
    lo, hi = grid.min(axis=0), grid.max(axis=0)
    inside = inside[np.all((inside >= lo) & (inside <= hi), axis=1)][:between]

    def errors(placements: np.ndarray) -> np.ndarray:
        marks = np.column_stack([placements, np.full(len(placements), wb.CUBE_TOP_Z)])
        heads = np.array([sample_head_angles(rng, xy, camera, truth) for xy in placements])
        uv, _ = project(camera, marks, heads[:, 0], heads[:, 1], truth)
        starts = np.stack([varied_rest(rng, policy.arm) for _ in placements])
        final = policy.plan(np.column_stack([uv, heads]), starts, camera)[:, -1]
        return 1000.0 * np.linalg.norm(arm_fk(policy.arm, final, truth)[0] - marks, axis=1)

    repeated = np.repeat(grid, repeats, axis=0)
    return BenchErrors(repeated, errors(repeated), inside, errors(inside))


def evaluate_model(
    generator: TrajectoryGenerator,
    meta: GeneratorMeta,
    data: ArmData,
    seed: int = 0,
    truth: RobotModel = URDF_MODEL,
) -> ModelEvaluation:
    """``evaluate_generator`` for a checkpoint, on the simulated robot ``truth``; refined rows for a
    model that refines."""
    refines = meta.job.refine and meta.grasp_offset is not None
    data = replace(data, robot=RobotModel.from_dict(meta.robot))  # the bench map in the model's robot
    return evaluate_generator(
        policy_from_meta(generator, meta, refine=False),
        data,
        np.asarray(meta.template.mean),
        held_out_indices(data, meta),
        np.random.default_rng(seed),
        policy_from_meta(generator, meta, refine=True) if refines else None,
        truth=truth,
    )
