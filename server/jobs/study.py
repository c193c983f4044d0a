"""Studies: many configurations (method × arm × held-out fold × seed), each trained and evaluated on
its own, one after another here or as Ray tasks on a cluster (``TEACHBENCH_RAY_ADDRESS``).

A configuration always trains on one thread, so its scores are the same wherever it runs; the
speed-up comes from running configurations side by side. A configuration that fails is retried
once (on Ray also when its worker process dies) and then reported failed, while the others' results
are kept; cancelling stops the remaining ones.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from typing import Any

from server.jobs.params import StudyParams
from server.learning.checkpoint import state_fingerprint
from server.learning.curve import CurveSetup, curve_table, run_curve
from server.learning.dataset import ArmData
from server.learning.hand_selector import HandSelector
from server.learning.pipeline import closed_loop, policy_from_meta, train_selector
from server.learning.policy import ArmPolicy
from server.learning.specs import GeneratorJob
from server.learning.study import compare_methods, method_table, results_by_method, train_and_score
from server.learning.train import TrainConfig
from server.robot.kinematics import ARMS
from server.robot.robot_model import URDF_MODEL, RobotModel

RETRIES = 1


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


# A configuration → its (GeneratorJob, TrainConfig): the study's settings with its
# method, fold and seed.
TrainingFor = Callable[[Configuration], tuple[GeneratorJob, TrainConfig]]


def score_configuration(bench: ArmBench, job: GeneratorJob, config: TrainConfig, heartbeat=None) -> dict[str, Any]:
    """One configuration's scores (``train_and_score``'s, the trained state's fingerprint and, with
    a selector, the arm's closed-loop successes and trials on and off the grid), computed on one
    thread (see the module's docstring): torch's and the BLAS libraries' (numpy, scikit-learn),
    whose summation order otherwise follows the thread count a machine or a Ray worker gives them."""
    import torch
    from threadpoolctl import threadpool_limits

    started = time.perf_counter()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(1):
            scores, generator, meta = train_and_score(bench.data, job, config, heartbeat, bench.truth)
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


def _row(configuration: Configuration, status: str, **fields: Any) -> dict[str, Any]:
    return {**asdict(configuration), "status": status, **fields}


def run_locally(
    benches: dict[str, Any],
    todo: list[Configuration],
    settings: TrainingFor,
    on_row: Callable[[dict], None],
    check: Callable[[], None],
    task: Callable[..., dict[str, float]] = score_configuration,
) -> list[dict]:
    """Each configuration in turn in this process; ``check`` (raising to cancel) runs between
    configurations and inside training."""
    rows = []
    for configuration in todo:
        check()
        job, config = settings(configuration)
        for attempt in range(RETRIES + 1):
            try:
                row = _row(
                    configuration,
                    "succeeded",
                    attempts=attempt + 1,
                    **task(benches[configuration.arm], job, config, check),
                )
                break
            except Exception as error:  # a cancel (JobCancelled) is no Exception: it goes through
                row = _row(configuration, "failed", attempts=attempt + 1, error=f"{type(error).__name__}: {error}")
        rows.append(row)
        on_row(row)
    return rows


def run_on_ray(
    address: str | None,
    benches: dict[str, Any],
    todo: list[Configuration],
    settings: TrainingFor,
    on_row: Callable[[dict], None],
    check: Callable[[], None],
    task: Callable[..., dict[str, float]] = score_configuration,
) -> list[dict]:
    """Each configuration as a Ray task (one CPU each) on the cluster at ``address`` (None: the
    Ray instance this process already joined); rows in the order they finish. ``check`` raising
    cancels the tasks still pending or running, and re-raises."""
    import ray
    from ray.exceptions import RayError

    if address is not None:
        ray.init(address=address, ignore_reinit_error=True, log_to_driver=False)
    remote = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=True)(task)
    shared = {arm: ray.put(bench) for arm, bench in benches.items()}  # sent to the cluster once
    pending = {}
    for configuration in todo:
        job, config = settings(configuration)
        pending[remote.remote(shared[configuration.arm], job, config)] = configuration
    rows = []
    try:
        while pending:
            check()
            done, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in done:
                configuration = pending.pop(ref)
                try:
                    row = _row(configuration, "succeeded", **ray.get(ref))
                except RayError as error:  # raised or died twice
                    cause = str(error).strip().splitlines()[-1][:300]
                    row = _row(configuration, "failed", error=f"{type(error).__name__}: {cause}")
                rows.append(row)
                on_row(row)
    except BaseException:
        _cancel_until_ended(list(pending))
        raise
    return rows


def _cancel_until_ended(refs: list, seconds: int = 60) -> None:
    """Cancel Ray tasks and wait until each has ended: one being handed to a worker just then can
    miss a cancel, so it is cancelled again each second until it is gone."""
    import ray

    for _ in range(seconds):
        if not refs:
            return
        for ref in refs:
            ray.cancel(ref, force=True)
        _, refs = ray.wait(refs, num_returns=len(refs), timeout=1.0)


def run_configurations(
    benches: dict[str, Any],
    todo: list[Configuration],
    settings: TrainingFor,
    ray_address: str | None,
    on_row: Callable[[dict], None],
    check: Callable[[], None],
) -> tuple[list[dict], float]:
    """The configurations' result rows (in ``todo``'s order) and the wall time: on the Ray cluster
    at ``ray_address``, or here one after another when it is None."""
    started = time.perf_counter()
    if ray_address:
        rows = run_on_ray(ray_address, benches, todo, settings, on_row, check)
    else:
        rows = run_locally(benches, todo, settings, on_row, check)
    order = {c: i for i, c in enumerate(todo)}
    rows.sort(key=lambda r: order[Configuration(r["method"], r["arm"], r["fold"], r["seed"])])
    return rows, time.perf_counter() - started


def executor_name(ray_address: str | None) -> str:
    return f"Ray at {ray_address}" if ray_address else "here, one after another"


def run_study(
    datas: dict[str, ArmData],
    params: StudyParams,
    ray_address: str | None,
    on_row: Callable[[dict], None],
    check: Callable[[], None],
    truth: RobotModel = URDF_MODEL,
) -> dict[str, Any]:
    """A study as the job and ``teachbench study`` run it: every configuration of ``params``
    (method × arm × held-out fold × seed) trained and scored on its own (with ``params.off_grid``
    ≥ 0 also in the closed loop, one hand selector trained on both arms' ``datas`` for all); the
    result rows, the table of means per arm and method, counts and the wall time."""
    arms = ARMS if params.arm == "both" else (params.arm,)
    selector = train_selector([datas[arm] for arm in ARMS], seed=params.seed)[0] if params.off_grid >= 0 else None
    benches = {arm: ArmBench(datas[arm], selector, params.off_grid, truth) for arm in arms}
    todo = configurations(params.methods, arms, params.folds, params.seeds, params.seed)
    rows, wall_seconds = run_configurations(
        benches, todo, lambda c: params.training_settings(c.method, c.fold, c.seed), ray_address, on_row, check
    )
    succeeded = [r for r in rows if r["status"] == "succeeded"]
    results = results_by_method(rows)
    return {
        "configurations": len(todo),
        "succeeded": len(succeeded),
        "failed": len(rows) - len(succeeded),
        "executor": executor_name(ray_address),
        "wall_seconds": wall_seconds,
        "table": method_table(results) if succeeded else [],
        "methods": [r.summary() for r in results],
        "comparisons": compare_methods(results) if succeeded else {},
        "rows": rows,
    }


def run_curve_study(
    datas: dict[str, ArmData],
    params: StudyParams,
    truth: RobotModel,
    processes: int,
    on_point: Callable[[dict], None],
    check: Callable[[], None],
) -> dict[str, Any]:
    """The data-efficiency curve of each of ``params.methods`` (server.learning.curve), the pool
    being every target in ``datas``, scored on the simulated robot ``truth``; in ``processes``."""
    started = time.perf_counter()
    points, summaries, table = [], {}, []
    for method in params.methods:

        def tagged(point: dict, method: str = method) -> None:
            on_point({"method": method, **point})

        job, config = params.training_settings(method, 0, params.seed)
        setup = CurveSetup(datas, job, config, truth, max(params.off_grid, -1), params.seed)
        curve = run_curve(
            setup,
            params.strategies,
            sorted(params.counts),
            params.draws,
            processes,
            tagged,
            check,
        )
        points += [{"method": method, **point} for point in curve["points"]]
        summaries[method] = curve["summary"]
        table += curve_table(method, curve["summary"])
    return {
        "curve": True,
        "points": points,
        "summaries": summaries,
        "table": table,
        "wall_seconds": time.perf_counter() - started,
    }
