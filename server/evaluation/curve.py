"""Data efficiency: how good the served model is after teaching 2, 3, 4, … targets per arm, for four
ways of choosing where to teach.

A *pool* holds every target a teacher could teach (its record and its demos, taught on the robot
the study simulates); a strategy grows, per arm, the set actually taught:

- ``teach_next``: the product's own suggestion, sequentially: train on what is taught, map the
  generator over the untaught placements (on the planner's own model: no truth), teach where the
  map is worst, retrain;
- ``variance``: where a Gaussian process over the cube's bench point is least certain given the
  taught placements (active ProMP learning chooses by predictive variance, Conkey & Hermans 2019);
- ``grid``: spread out, each next one farthest from those taught;
- ``random``: a random order, drawn ``draws`` times.

At each count the planner calibrates from the taught targets (from ``MIN_TARGETS_PER_ARM`` per arm;
the URDF before), trains each arm's generator on them, and is scored on the simulated robot's
truth: the grasp-point error over the bench (the grid's placements × 3 and placements between
them, the same for every point), the generator alone and as served (refined), and the closed loop.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import numpy as np

from server.evaluation.closed_loop import closed_loop
from server.evaluation.coverage import measure_bench_map, teach_next
from server.evaluation.evaluate import bench_errors
from server.evaluation.executor import HERE, Outcome, Where, run_all
from server.evaluation.method_study import on_one_thread
from server.evaluation.statistics import Median, Rate, median_interval, paired_error_p, success_rate
from server.learning.calibration import MIN_TARGETS_PER_ARM, ArmTargets, CalibrationError, calibrate
from server.learning.dataset import ArmData, target_marks
from server.learning.pipeline import policy_from_meta, train_arm_generator, train_selector
from server.learning.policy import ArmPolicy
from server.learning.specs import GeneratorJob
from server.learning.training import TrainConfig
from server.robot.kinematics import ARMS
from server.robot.robot_model import URDF_MODEL, RobotModel

STRATEGIES = ("teach_next", "variance", "grid", "random")
COUNTS = (2, 3, 4, 6, 8, 12)
VARIANCE_LENGTH_M = 0.06  # the Gaussian process's correlation length over the bench
TARGET_MM = 5.0
TARGET_SUCCESS = 0.95


def taught_subset(pool: ArmData, chosen: Sequence[int]) -> ArmData:
    """``pool`` as if only the targets ``chosen`` (indices) had been taught: their records, their
    observations and the demos that grasp them."""
    indices = np.asarray(chosen, int)
    renumber = np.full(len(pool.targets), -1)
    renumber[indices] = np.arange(len(indices))
    demo_of = pool.demo_target()
    kept_demos = [i for i, k in enumerate(demo_of) if renumber[k] >= 0]
    rows = np.flatnonzero(renumber[pool.observation_target] >= 0)
    return replace(
        pool,
        demos=[pool.demos[i] for i in kept_demos],
        rates_hz=tuple(pool.rates_hz[i] for i in kept_demos),
        targets=pool.targets[indices],
        observations=pool.observations[rows],
        observation_target=renumber[pool.observation_target[rows]],
    )


def spread_order(xy: np.ndarray) -> list[int]:
    """Indices of ``xy`` ``(K,2)`` in farthest-first order: the two farthest apart, then each next
    the one farthest from all before it."""
    distance = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    first, second = np.unravel_index(np.argmax(distance), distance.shape)
    order = [int(min(first, second)), int(max(first, second))]
    while len(order) < len(xy):
        nearest = distance[:, order].min(axis=1)
        nearest[order] = -1.0
        order.append(int(np.argmax(nearest)))
    return order


def least_certain(xy: np.ndarray, taught: list[int]) -> int:
    """The untaught placement (index into ``xy`` ``(K,2)``) where a Gaussian process fitted at the
    taught ones has the largest predictive standard deviation (fixed RBF kernel: the variance does
    not depend on what was measured there, only on where)."""
    from sklearn.gaussian_process import GaussianProcessRegressor  # on use: an API process has no use for it
    from sklearn.gaussian_process.kernels import RBF

    process = GaussianProcessRegressor(RBF(VARIANCE_LENGTH_M), alpha=1e-6, optimizer=None)
    process.fit(xy[taught], np.zeros(len(taught)))
    _, std = process.predict(xy, return_std=True)
    std[taught] = -1.0
    return int(np.argmax(std))


# (arm, taught data, job, config) → the trained arm's generator and metadata
Trainer = Callable[[ArmData, GeneratorJob, TrainConfig], tuple]


@dataclass(frozen=True)
class CurveSetup:
    """What every point of a curve shares: each arm's pool (taught on the simulated robot), the
    training settings, the robot the scores are measured on and the closed loop's size."""

    pools: dict[str, ArmData]
    job: GeneratorJob
    config: TrainConfig
    truth: RobotModel = URDF_MODEL
    off_grid: int = 24
    seed: int = 0

    def placements(self, arm: str) -> np.ndarray:
        """``(K,2)`` where each of the arm's pool targets is on the bench (from its observations
        through the URDF camera: what a user's data says, not the truth)."""
        return target_marks(replace(self.pools[arm], robot=URDF_MODEL))[:, :2]


@dataclass
class Taught:
    """One state of teaching: per arm, the pool indices taught so far, and what was trained on them."""

    chosen: dict[str, list[int]]
    policies: dict[str, ArmPolicy]  # as served (refined where the preset refines)
    alone: dict[str, ArmPolicy]  # the generator alone
    datas: dict[str, ArmData]  # the taught subsets, with the planner's robot
    calibrated: bool


def train_taught(setup: CurveSetup, chosen: dict[str, list[int]]) -> Taught:
    """Calibrate from the taught targets (when every arm has enough), train each arm on them (in
    pool order: what was taught, not in which order, makes the model)."""
    subsets = {arm: taught_subset(setup.pools[arm], sorted(chosen[arm])) for arm in ARMS}
    robot, calibrated = URDF_MODEL, False
    if all(len(chosen[arm]) >= MIN_TARGETS_PER_ARM for arm in ARMS):
        sets = [ArmTargets(arm, d.targets, d.observations, d.observation_target) for arm, d in subsets.items()]
        with contextlib.suppress(CalibrationError):  # too few views or head angles to fit: the URDF
            robot, calibrated = calibrate(sets, leave_one_out=False).robot, True
    policies: dict[str, ArmPolicy] = {}
    alone: dict[str, ArmPolicy] = {}
    datas: dict[str, ArmData] = {}
    for arm, subset in subsets.items():
        datas[arm] = replace(subset, robot=robot)
        generator, meta = train_arm_generator(datas[arm], setup.job, setup.config, held_out=np.array([], int))
        policies[arm] = policy_from_meta(generator, meta)
        alone[arm] = policy_from_meta(generator, meta, refine=False)
    return Taught(chosen, policies, alone, datas, calibrated)


def score(setup: CurveSetup, taught: Taught) -> dict:
    """Per arm, the errors on the truth at the same bench placements for every point (the generator
    alone and as served), and the closed loop's outcomes per trial (every arm's trials in one loop;
    the hand selector learns from the taught observations too)."""
    camera = next(iter(setup.pools.values())).camera
    out: dict = {"calibrated": taught.calibrated, "arms": {}}
    for arm in ARMS:
        found = {}
        for name, policy in (("alone_mm", taught.alone[arm]), ("served_mm", taught.policies[arm])):
            errors = bench_errors(policy, camera, np.random.default_rng(setup.seed), truth=setup.truth)
            found[name] = np.round(np.concatenate([errors.grid_mm, errors.between_mm]), 3).tolist()
        out["arms"][arm] = {"taught": list(taught.chosen[arm]), **found}
    if setup.off_grid >= 0:
        selector = train_selector(list(taught.datas.values()), folds=5, seed=setup.seed)[0]
        trials = closed_loop(selector, taught.policies, camera, setup.off_grid, setup.seed, truth=setup.truth)
        for arm in ARMS:
            out["arms"][arm]["loop"] = [bool(t.success) for t in trials if t.expected_arm == arm]
    return out


def next_choice(setup: CurveSetup, strategy: str, taught: Taught | None, chosen: list[int], arm: str, rng) -> int:
    """The pool index ``strategy`` teaches next on ``arm`` after ``chosen``."""
    xy = setup.placements(arm)
    untaught = [k for k in range(len(xy)) if k not in chosen]
    if strategy == "random":
        return int(rng.choice(untaught))
    if strategy == "grid" or len(chosen) < 2:
        return next(k for k in spread_order(xy) if k not in chosen)
    if strategy == "variance":
        return least_certain(xy, chosen)
    assert taught is not None  # teach_next maps what was trained on ``chosen``
    found = measure_bench_map(
        taught.alone[arm],
        taught.datas[arm],
        np.arange(len(chosen)),
        np.random.default_rng(setup.seed),
        placements=xy[untaught],
    )
    suggestion = teach_next(found, 1)
    if not suggestion:  # every untaught placement is close to a taught one: the worst of them
        return untaught[int(np.argmax(found.error_mm))]
    picked = np.array([suggestion[0]["x"], suggestion[0]["y"]])
    return untaught[int(np.argmin(np.linalg.norm(xy[untaught] - picked, axis=1)))]


def run_chain(
    setup: CurveSetup,
    strategy: str,
    draw: int,
    counts: Sequence[int],
    on_point: Callable[[dict], None] = lambda point: None,
    check: Callable[[], None] = lambda: None,
    done: dict | None = None,
) -> list[dict]:
    """One strategy (one random ``draw``) taught up to ``max(counts)`` per arm; a scored point at each
    of ``counts`` (each also to ``on_point``; ``check`` runs before each training). The first two
    taught are the same spread-out pair for every strategy but random. ``done`` keeps what was
    trained and scored, by the sets taught, for the next chains run in this process."""
    import torch
    from threadpoolctl import threadpool_limits

    torch.set_num_threads(1)  # the same scores in a worker process as here
    done = {} if done is None else done
    rng = np.random.default_rng(1000 + draw)
    # A count past the pool's size is the whole pool (a robot may not reach every placement).
    limit = min(max(counts), *(len(p.targets) for p in setup.pools.values()))
    counts = sorted({min(count, limit) for count in counts})
    chosen: dict[str, list[int]] = {arm: [] for arm in ARMS}
    taught: Taught | None = None
    points = []
    with threadpool_limits(1):
        while len(chosen[ARMS[0]]) < limit:
            for arm in ARMS:
                chosen[arm].append(next_choice(setup, strategy, taught, chosen[arm], arm, rng))
            count = len(chosen[ARMS[0]])
            needs_model = count in counts or (strategy == "teach_next" and count >= 2)
            if count < 2 or not needs_model:
                continue
            check()
            started = time.perf_counter()
            taught, scored = _trained_and_scored(setup, chosen, count in counts, done)
            if scored is not None:
                point = {"strategy": strategy, "draw": draw, "count": count, **scored}
                points.append({**point, "seconds": round(time.perf_counter() - started, 1)})
                on_point(points[-1])
    return points


def _trained_and_scored(
    setup: CurveSetup, chosen: dict[str, list[int]], scoring: bool, done: dict
) -> tuple[Taught, dict | None]:
    """Every strategy starts from the same spread-out pair and ends with the whole pool, so those
    points are trained and scored once (``done``)."""
    key = tuple(tuple(sorted(chosen[a])) for a in ARMS)
    taught, scored = done.get(key, (None, None))
    if taught is None:
        taught = train_taught(setup, {arm: list(c) for arm, c in chosen.items()})
    if scoring and scored is None:
        scored = score(setup, taught)
    done[key] = (taught, scored)
    taught = replace(taught, chosen={arm: list(c) for arm, c in chosen.items()})
    return taught, None if scored is None else _in_teaching_order(scored, taught.chosen)


def _in_teaching_order(scored: dict, chosen: dict[str, list[int]]) -> dict:
    return {**scored, "arms": {arm: {**a, "taught": list(chosen[arm])} for arm, a in scored["arms"].items()}}


@dataclass(frozen=True)
class Chain:
    """One teaching order: a strategy, and which random draw."""

    strategy: str
    draw: int


@dataclass
class CurveWork:
    """What every chain of one curve shares. ``done`` is the chains' cache of trained sets: each
    process (each Ray task) holds its own copy. ``on_point`` hears each point as it is scored
    (here only: elsewhere points arrive with their chain)."""

    setup: CurveSetup
    counts: tuple[int, ...]
    done: dict = field(default_factory=dict)
    on_point: Callable[[dict], None] | None = None

    def __getstate__(self) -> dict:
        return {**self.__dict__, "on_point": None, "done": {}}


def chain_points(work: CurveWork, chain: Chain, check: Callable[[], None] | None) -> dict:
    """A chain as the executor runs it."""
    on_point = work.on_point or (lambda point: None)
    return {
        "points": run_chain(
            work.setup, chain.strategy, chain.draw, work.counts, on_point, check or (lambda: None), work.done
        )
    }


def run_curve(
    setup: CurveSetup,
    strategies: Sequence[str] = STRATEGIES,
    counts: Sequence[int] = COUNTS,
    draws: int = 10,
    where: Where = HERE,
    on_point: Callable[[dict], None] = lambda point: None,
    check: Callable[[], None] = lambda: None,
) -> dict:
    """Every strategy's chain (``draws`` of random) run ``where`` (here: ``check`` raising cancels
    between points; elsewhere between chains); the points and their summary. A chain that fails
    twice fails the curve: a curve with a hole would compare strategies on different points."""
    chains = [Chain(s, d) for s in strategies for d in (range(draws) if s == "random" else (0,))]
    here = not where.ray_address and where.processes == 1
    work = CurveWork(setup, tuple(counts), on_point=on_point if here else None)
    points: list[dict] = []

    def keep(outcome: Outcome) -> None:
        if outcome.succeeded and not here:
            for point in outcome.result["points"]:  # type: ignore[index]
                on_point(point)

    outcomes, seconds = run_all(chain_points, work, chains, where, keep, check)
    failed = [f"{o.item.strategy} draw {o.item.draw}: {o.error}" for o in outcomes if not o.succeeded]
    if failed:
        raise RuntimeError("curve chains failed: " + "; ".join(failed))
    for outcome in outcomes:
        points += outcome.result["points"]  # type: ignore[index]
    return {"points": points, "summary": summarise_curve(points), "wall_seconds": seconds}


class CurveDesign(Protocol):
    """What a curve is asked to run (a curve job's params are one)."""

    @property
    def methods(self) -> list[str]: ...

    @property
    def strategies(self) -> list[str]: ...

    @property
    def counts(self) -> list[int]: ...

    @property
    def draws(self) -> int: ...

    @property
    def off_grid(self) -> int:
        """-1: no closed loop."""

    @property
    def seed(self) -> int: ...

    def training_settings(
        self, model: str, fold: int = 0, seed: int | None = None
    ) -> tuple[GeneratorJob, TrainConfig]: ...


def run_curve_study(
    datas: dict[str, ArmData],
    design: CurveDesign,
    truth: RobotModel,
    where: Where,
    on_point: Callable[[dict], None],
    check: Callable[[], None],
) -> dict[str, Any]:
    """The data-efficiency curve of each of ``design.methods``, the pool being every target in
    ``datas``, scored on the simulated robot ``truth``."""
    started = time.perf_counter()
    points, summaries, table = [], {}, []
    for method in design.methods:

        def tagged(point: dict, method: str = method) -> None:
            on_point({"method": method, **point})

        job, config = on_one_thread(design.training_settings(method, 0, design.seed))
        setup = CurveSetup(datas, job, config, truth, max(design.off_grid, -1), design.seed)
        curve = run_curve(setup, design.strategies, sorted(design.counts), design.draws, where, tagged, check)
        points += [{"method": method, **point} for point in curve["points"]]
        summaries[method] = curve["summary"]
        table += curve_table(method, curve["summary"])
    return {
        "curve": True,
        "points": points,
        "summaries": summaries,
        "table": table,
        "executor": str(where),
        "wall_seconds": time.perf_counter() - started,
    }


def summarise_curve(points: list[dict]) -> dict:
    """Per arm, strategy and count: the median error over the bench with its bootstrap interval
    (pooled over random's draws, with the draws' own medians), the closed loop's rate with its
    Wilson interval; teach-next against random at each count (Wilcoxon on each placement's
    error against random's median there; trials likewise); and the fewest targets with which
    each strategy reaches 5 mm and 95 %, and the 12-target accuracy."""
    out: dict = {}
    arms = sorted({arm for p in points for arm in p["arms"]})
    for arm in arms:
        table: dict = {}
        for strategy in dict.fromkeys(p["strategy"] for p in points):
            rows = {}
            for count in sorted({p["count"] for p in points if p["strategy"] == strategy}):
                mine = [p["arms"][arm] for p in points if p["strategy"] == strategy and p["count"] == count]
                row: dict = {"draws": len(mine)}
                for measure in ("alone_mm", "served_mm"):
                    row[measure] = median_interval(np.concatenate([m[measure] for m in mine])).as_dict()
                    row[measure]["per_draw"] = [float(np.median(m[measure])) for m in mine]
                if all("loop" in m for m in mine):
                    row["loop"] = success_rate(np.concatenate([m["loop"] for m in mine])).as_dict()
                    row["loop"]["per_draw"] = [float(np.mean(m["loop"])) for m in mine]
                rows[count] = row
            table[strategy] = rows
        out[arm] = {"table": table, "teach_next_vs_random": _against_random(points, arm), "reached": _reached(table)}
    return out


def _against_random(points: list[dict], arm: str) -> dict:
    """At each count both have: teach-next's error at each bench placement against random's
    median over the draws at that placement (Wilcoxon; p, and the median difference), and its
    loop trials against random's success fraction at each trial."""
    out = {}
    for count in sorted({p["count"] for p in points}):
        ours = [p["arms"][arm] for p in points if p["strategy"] == "teach_next" and p["count"] == count]
        theirs = [p["arms"][arm] for p in points if p["strategy"] == "random" and p["count"] == count]
        if not ours or not theirs:
            continue
        row = {}
        for measure in ("alone_mm", "served_mm"):
            mine, typical = np.asarray(ours[0][measure]), np.median([t[measure] for t in theirs], axis=0)
            row[measure] = {
                "p": paired_error_p(mine, typical),
                "median_difference_mm": float(np.median(mine - typical)),
                "better_than_draws": int(sum(np.median(mine) < np.median(t[measure]) for t in theirs)),
                "draws": len(theirs),
            }
        if "loop" in ours[0]:
            mine_loop, typical_loop = np.asarray(ours[0]["loop"], float), np.mean([t["loop"] for t in theirs], axis=0)
            row["loop"] = {
                "p": paired_error_p(-mine_loop, -typical_loop),
                "rate_difference": float(mine_loop.mean() - typical_loop.mean()),
            }
        out[count] = row
    return out


def _reached(table: dict) -> dict:
    """Per strategy, the fewest taught targets per arm (of the counts run) at which the served
    model's median error is ≤ 5 mm and its closed loop ≥ 95 %, and at which its median is within
    the 12-target (largest count's) interval and its loop rate within that one's Wilson interval;
    for random, per draw."""
    out = {}
    largest = max(max(rows) for rows in table.values())
    reference = next(rows[largest] for rows in table.values() if largest in rows)
    ceiling_mm = reference["served_mm"]["ci"][1] or reference["served_mm"]["median"]
    floor_rate = reference.get("loop", {}).get("ci", [0.0])[0] or 0.0

    def meets(row: dict, draw: int, most_mm: float, least_rate: float) -> bool:
        rate = row["loop"]["per_draw"][draw] if "loop" in row else 1.0
        return row["served_mm"]["per_draw"][draw] <= most_mm and rate >= least_rate

    for strategy, rows in table.items():
        found: dict[str, list[int | None]] = {"target": [], "largest": []}
        for draw in range(max(row["draws"] for row in rows.values())):
            for name, most_mm, least_rate in (
                ("target", TARGET_MM, TARGET_SUCCESS),
                ("largest", ceiling_mm, floor_rate),
            ):
                found[name].append(
                    next(
                        (
                            count
                            for count, row in sorted(rows.items())
                            if draw < row["draws"] and meets(row, draw, most_mm, least_rate)
                        ),
                        None,
                    )
                )
        out[strategy] = found
    return {"per_strategy": out, "largest": largest, "ceiling_mm": ceiling_mm, "floor_rate": floor_rate}


def curve_table(method: str, summary: dict) -> list[str]:
    """One method's curve as text: per arm, each strategy's served error (median [95 % CI] over the
    bench placements, mm) and closed loop (successes/trials [Wilson 95 %]) at each count, the
    generator alone's median, teach-next against random, and the targets each strategy needed."""
    lines = []
    for arm, block in summary.items():
        lines.append(
            f"{method}, {arm} arm: targets taught per arm → served error mm [95 % CI] · closed loop [95 % CI] · "
            "generator alone mm"
        )
        for strategy, rows in block["table"].items():
            draws = max(row["draws"] for row in rows.values())
            lines.append(f"  {strategy}{f' ({draws} draws, pooled)' if draws > 1 else ''}")
            for count, row in rows.items():
                served, alone = Median(**_median_fields(row["served_mm"])), Median(**_median_fields(row["alone_mm"]))
                loop = success_rate_from(row.get("loop"))
                lines.append(f"    {count:>3}: {str(served):>18} · {loop:>18} · {alone.value:.1f}")
        for count, row in block["teach_next_vs_random"].items():
            served, alone = row["served_mm"], row["alone_mm"]
            loop = row.get("loop")
            difference = f"{100 * loop['rate_difference']:+.0f} points (p {loop['p']:.3f})" if loop else "–"
            lines.append(
                f"  teach-next vs random at {count}: served {served['median_difference_mm']:+.2f} mm "
                f"(p {served['p']:.3f}, better than {served['better_than_draws']}/{served['draws']} draws), "
                f"alone {alone['median_difference_mm']:+.1f} mm (p {alone['p']:.3f}), loop {difference}"
            )
        reached = block["reached"]
        for strategy, found in reached["per_strategy"].items():
            lines.append(
                f"  {strategy}: ≤ {TARGET_MM:.0f} mm and ≥ {100 * TARGET_SUCCESS:.0f} % at {_counts(found['target'])}; "
                f"the {reached['largest']}-target accuracy (≤ {reached['ceiling_mm']:.2f} mm, loop ≥ "
                f"{100 * reached['floor_rate']:.0f} %) at {_counts(found['largest'])}"
            )
    return lines


def _median_fields(raw: dict) -> dict:
    return {"value": raw["median"], "low": raw["ci"][0], "high": raw["ci"][1], "cases": raw["cases"]}


def success_rate_from(raw: dict | None) -> str:
    if raw is None:
        return "–"
    return str(Rate(raw["successes"], raw["trials"], *raw["ci"]))


def _counts(found: list[int | None]) -> str:
    """Targets needed per draw: one number, or the draws' median [min–max] and how many never did."""
    if len(found) == 1:
        return "never" if found[0] is None else str(found[0])
    reached = [f for f in found if f is not None]
    if not reached:
        return f"never (0/{len(found)} draws)"
    return f"median {np.median(reached):g} [{min(reached)}–{max(reached)}] of {len(reached)}/{len(found)} draws"
