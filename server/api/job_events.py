"""Live job state for Server-Sent Events: one poller for all open streams.

A stream holds no database session and no thread: it waits on a condition that the single poller
(one short query every half second, in a worker thread, for the jobs someone is watching) notifies
when a watched job's state changes. So hundreds of open streams cost one query per poll.
"""

from __future__ import annotations

import asyncio
from collections import Counter
from collections.abc import AsyncIterator

from sqlalchemy import select

from server.api.schemas import JobDetail
from server.jobs.runner import TERMINAL
from storage.models import Job

POLL_S = 0.5


class JobWatcher:
    def __init__(self, sessions) -> None:
        self.sessions = sessions
        self.states: dict[int, tuple[str, str]] = {}  # job id → (status, JobDetail JSON)
        self.watching: Counter[int] = Counter()
        self.changed = asyncio.Condition()
        self.closing = False
        self.task: asyncio.Task | None = None

    def start(self) -> None:
        self.task = asyncio.get_running_loop().create_task(self._poll())

    async def close(self) -> None:
        self.closing = True
        async with self.changed:
            self.changed.notify_all()
        if self.task is not None:
            self.task.cancel()

    def read(self, ids: list[int]) -> dict[int, tuple[str, str]]:
        with self.sessions() as session:
            jobs = session.scalars(select(Job).where(Job.id.in_(ids))).all()
            return {job.id: (job.status, JobDetail.model_validate(job).model_dump_json()) for job in jobs}

    def _state(self, job_id: int) -> str | None:
        return self.states[job_id][1] if job_id in self.states else None

    async def exists(self, job_id: int) -> bool:
        return bool(await asyncio.to_thread(self.read, [job_id]))

    async def _poll(self) -> None:
        while not self.closing:
            ids = [job_id for job_id, count in self.watching.items() if count > 0]
            if ids:
                states = await asyncio.to_thread(self.read, ids)
                async with self.changed:
                    self.states.update(states)
                    self.changed.notify_all()
            await asyncio.sleep(POLL_S)

    async def events(self, job_id: int) -> AsyncIterator[str]:
        """The job's state as SSE messages, each time it changes, until it ends or we shut down."""
        self.watching[job_id] += 1
        try:
            last = None
            while True:
                async with self.changed:

                    def moved(seen: object = last) -> bool:
                        return self.closing or self._state(job_id) != seen

                    await self.changed.wait_for(moved)
                    if self.closing:
                        return
                    status, last = self.states[job_id]
                yield f"event: job\ndata: {last}\n\n"
                if status in TERMINAL:
                    return
        finally:
            self.watching[job_id] -= 1
            if self.watching[job_id] <= 0:
                del self.watching[job_id]
                self.states.pop(job_id, None)
