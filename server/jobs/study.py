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

from server.learning.dataset import ArmData
from server.learning.pipeline import GeneratorJob
from server.learning.study import train_and_score
from server.learning.train import TrainConfig

RETRIES = 1


@dataclass(frozen=True)
class Configuration:
    kind: str
    arm: str
    fold: int
    seed: int

    def __str__(self) -> str:
        return f"{self.kind} {self.arm} fold {self.fold} seed {self.seed}"


def configurations(kinds: list[str], arms: tuple[str, ...], folds: int, seeds: int) -> list[Configuration]:
    """Every combination, method-major (a study's table fills method by method)."""
    grid = itertools.product(kinds, arms, range(folds), range(seeds))
    return [Configuration(kind, arm, fold, seed) for kind, arm, fold, seed in grid]


# A configuration → its (GeneratorJob, TrainConfig): the study's settings with its
# method, fold and seed.
TrainingFor = Callable[[Configuration], tuple[GeneratorJob, TrainConfig]]


def score_configuration(data: ArmData, job: GeneratorJob, config: TrainConfig, heartbeat=None) -> dict[str, float]:
    """One configuration's scores, computed on one thread (see the module's docstring): torch's and
    the BLAS libraries' (numpy, scikit-learn), whose summation order otherwise follows the thread
    count a machine or a Ray worker happens to give them."""
    import torch
    from threadpoolctl import threadpool_limits

    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        with threadpool_limits(1):
            return train_and_score(data, job, config, heartbeat)[0]
    finally:
        torch.set_num_threads(threads)


def _row(configuration: Configuration, status: str, **fields: Any) -> dict[str, Any]:
    return {**asdict(configuration), "status": status, **fields}


def run_locally(
    datas: dict[str, ArmData],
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
                    **task(datas[configuration.arm], job, config, check),
                )
                break
            except Exception as error:  # a cancel (JobCancelled) is no Exception: it goes through
                row = _row(configuration, "failed", attempts=attempt + 1, error=f"{type(error).__name__}: {error}")
        rows.append(row)
        on_row(row)
    return rows


def run_on_ray(
    address: str | None,
    datas: dict[str, ArmData],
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
    shared = {arm: ray.put(data) for arm, data in datas.items()}  # sent to the cluster once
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


def run_study(
    datas: dict[str, ArmData],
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
        rows = run_on_ray(ray_address, datas, todo, settings, on_row, check)
    else:
        rows = run_locally(datas, todo, settings, on_row, check)
    order = {c: i for i, c in enumerate(todo)}
    rows.sort(key=lambda r: order[Configuration(r["kind"], r["arm"], r["fold"], r["seed"])])
    return rows, time.perf_counter() - started
