"""Where many independent pieces of evaluation run: here one after another, in worker processes on
this machine, or as Ray tasks on a cluster. The study's configurations and the curve's teaching
chains both go through ``run_all``.

A task is ``task(shared, item, check) -> dict``: ``shared`` is what every item needs (sent to each
process or to the cluster once), ``item`` one piece of work and ``check`` (here only; None
elsewhere) raises to cancel from inside a long task. A task that fails is retried once (also when
its worker process dies) and then reported failed, while the others' results are kept; ``check``
raising between results stops the ones still to run (on Ray the running ones too; in processes
those finish first).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

RETRIES = 1

Task = Callable[[Any, Any, Callable[[], None] | None], dict[str, Any]]


@dataclass(frozen=True)
class Where:
    """Here (``processes`` 1), in ``processes`` worker processes, or on the Ray cluster at
    ``ray_address`` (an address as ``ray.init`` takes it; None or "": not Ray)."""

    processes: int = 1
    ray_address: str | None = None

    def __post_init__(self) -> None:
        if self.processes < 1:
            raise ValueError(f"processes: at least 1, got {self.processes}")

    def __str__(self) -> str:
        if self.ray_address:
            return f"Ray at {self.ray_address}"
        return f"{self.processes} processes here" if self.processes > 1 else "here, one after another"


HERE = Where()


@dataclass(frozen=True)
class Outcome:
    """One item's end: its result, or the error of its last attempt."""

    item: Any
    result: dict[str, Any] | None
    error: str | None = None
    attempts: int | None = None  # None on Ray, which retries on its own
    node: str | None = None  # on Ray, the id of the node that ran it (None: on this machine)

    @property
    def succeeded(self) -> bool:
        return self.result is not None


def run_all(
    task: Task,
    shared: Any,
    items: Sequence[Any],
    where: Where,
    on_outcome: Callable[[Outcome], None] = lambda outcome: None,
    check: Callable[[], None] = lambda: None,
) -> tuple[list[Outcome], float]:
    """Every item's outcome in ``items``' order (each also to ``on_outcome`` as it ends) and the
    wall time."""
    started = time.perf_counter()
    if where.ray_address:
        outcomes = _on_ray(where.ray_address, task, shared, items, on_outcome, check)
    elif where.processes > 1:
        outcomes = _in_processes(where.processes, task, shared, items, on_outcome, check)
    else:
        outcomes = _here(task, shared, items, on_outcome, check)
    order = {id(item): i for i, item in enumerate(items)}
    outcomes.sort(key=lambda o: order[id(o.item)])
    return outcomes, time.perf_counter() - started


def _error(error: BaseException) -> str:
    return f"{type(error).__name__}: {error}"


def _here(task: Task, shared: Any, items: Sequence[Any], on_outcome, check) -> list[Outcome]:
    outcomes = []
    for item in items:
        check()
        for attempt in range(RETRIES + 1):
            try:
                outcome = Outcome(item, task(shared, item, check), attempts=attempt + 1)
                break
            except Exception as error:  # a cancel (JobCancelled) is no Exception: it goes through
                outcome = Outcome(item, None, _error(error), attempt + 1)
        outcomes.append(outcome)
        on_outcome(outcome)
    return outcomes


def _in_processes(processes: int, task: Task, shared: Any, items: Sequence[Any], on_outcome, check) -> list[Outcome]:
    """A spawned pool (fork would copy torch's and the BLAS libraries' thread state). A worker
    process that dies breaks the whole pool, and which item killed it is not known: every item the
    pool held is then run again alone, in a process of its own, where only its own death counts
    against it."""
    context = get_context("spawn")
    pools = [ProcessPoolExecutor(processes, mp_context=context)]  # the shared one, then one per item alone
    running: dict[Future, tuple[Any, int, bool]] = {}  # → (item, attempts counted, alone)
    outcomes: list[Outcome] = []

    def submit(item: Any, attempt: int, alone: bool) -> None:
        if not alone:
            try:
                running[pools[0].submit(task, shared, item, None)] = (item, attempt, False)
                return
            except BrokenProcessPool:  # broken by a death not yet seen here: alone, then
                pass
        pools.append(ProcessPoolExecutor(1, mp_context=context))
        running[pools[-1].submit(task, shared, item, None)] = (item, attempt, True)

    try:
        for item in items:
            submit(item, 0, False)
        while running:
            done, _ = wait(list(running), timeout=1.0, return_when=FIRST_COMPLETED)
            check()
            for future in done:
                item, attempt, alone = running.pop(future)
                error = future.exception()
                if isinstance(error, BrokenProcessPool) and not alone:
                    submit(item, attempt, True)  # maybe another item's death: not counted
                    continue
                if error is None:
                    outcome = Outcome(item, future.result(), attempts=attempt + 1)
                elif attempt < RETRIES and isinstance(error, Exception):
                    submit(item, attempt + 1, alone)
                    continue
                else:
                    outcome = Outcome(item, None, _error(error), attempt + 1)
                outcomes.append(outcome)
                on_outcome(outcome)
    finally:  # on a cancel, the items not started are dropped and the running ones finish
        for pool in pools:
            pool.shutdown(wait=True, cancel_futures=True)
    return outcomes


def _on_ray(address: str, task: Task, shared: Any, items: Sequence[Any], on_outcome, check) -> list[Outcome]:
    """One Ray task (one CPU) per item on the cluster at ``address`` (or the Ray instance this
    process already joined)."""
    import ray
    from ray.exceptions import RayError

    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)
    # Spread over the nodes: every item is minutes of one CPU, and a cluster's machines are there
    # to share them (packed, one machine's CPUs fill first while another's stay idle).
    remote = ray.remote(num_cpus=1, max_retries=RETRIES, retry_exceptions=True, scheduling_strategy="SPREAD")(_on_node)
    shared_ref = ray.put(shared)  # sent to the cluster once
    pending = {remote.remote(task, shared_ref, item): item for item in items}
    outcomes = []
    try:
        while pending:
            check()
            done, _ = ray.wait(list(pending), num_returns=1, timeout=1.0)
            for ref in done:
                item = pending.pop(ref)
                try:
                    result, node = ray.get(ref)
                    outcome = Outcome(item, result, node=node)
                except RayError as error:  # raised or died twice
                    cause = str(error).strip().splitlines()[-1][:300]
                    outcome = Outcome(item, None, f"{type(error).__name__}: {cause}")
                outcomes.append(outcome)
                on_outcome(outcome)
    except BaseException:
        _cancel_until_ended(list(pending))
        raise
    return outcomes


def _on_node(task: Task, shared: Any, item: Any) -> tuple[dict[str, Any], str]:
    """``task``'s result on a Ray worker, and the id of the node it ran on."""
    import ray

    return task(shared, item, None), ray.get_runtime_context().get_node_id()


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
