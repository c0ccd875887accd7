"""`lgr ranker worker`: executes ranking jobs from the Redis Stream (see `lgr_ranker.queue`).

Each worker is one process with its own `Ranker` (the embedding model loads once per
process, pinned to `LGR_RANKER_TORCH_THREADS`, 1 by default, so N workers use N cores).
It heartbeats as `ranker-worker` and runs `LGR_RANKER_WORKER_CONCURRENCY` consumer loops
(1 suits the CPU-bound embedding backend; chat backends wait on the network and gain from more).
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import socket
import uuid

from pydantic import ValidationError

from lgr_common.errors import BackendError, ContractError
from lgr_common.logs import log_context
from lgr_common.messages.ranking import RankResponse
from lgr_common.metrics import Counters
from lgr_common.store import redis_client

from lgr_ranker.core import Ranker
from lgr_ranker.messages import RankerRequest
from lgr_ranker.queue import Job, JobFailed, JobQueue, QueueUnavailable, sleep_or_stop

log = logging.getLogger(__name__)


class Worker:
    def __init__(self, ranker: Ranker, queue: JobQueue, counters: Counters, *, consumer: str | None = None,
                 concurrency: int = 1) -> None:
        self.ranker, self.queue, self.counters = ranker, queue, counters
        self.consumer = consumer or f"{socket.gethostname()}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.concurrency = concurrency
        for name, text in {"jobs_done": "Jobs ranked by this worker",
                           "jobs_claimed": "Jobs taken over from a worker that stopped answering",
                           "jobs_duplicate": "Jobs already answered (acknowledged without ranking)",
                           "jobs_failed": "Jobs whose ranking failed",
                           "queue_errors": "Failed calls to the Redis queue"}.items():
            counters.describe(name, text)

    async def run(self, stop: asyncio.Event) -> None:
        await self.ranker.warm_up()
        while not stop.is_set():
            try:
                await self.queue.ensure_group()
                await self.queue.join(self.consumer)
                break
            except QueueUnavailable as exc:
                self.counters.inc("queue_errors")
                log.warning("queue unavailable, retrying: %s", exc)
                await sleep_or_stop(stop, 1.0)
        await asyncio.gather(*(self._loop(stop) for _ in range(self.concurrency)))
        with contextlib.suppress(QueueUnavailable):
            await self.queue.leave(self.consumer)

    async def _loop(self, stop: asyncio.Event) -> None:
        while not stop.is_set():
            try:
                jobs = await self.queue.claim_stale(self.consumer)
                if jobs:
                    self.counters.inc("jobs_claimed", len(jobs))
                    log.info("took over %d job(s) idle longer than %.1f s", len(jobs), self.queue.visibility_timeout_s)
                else:
                    jobs = await self.queue.read(self.consumer, block_ms=500)
                for job in jobs:
                    await self.execute(job)
            except QueueUnavailable as exc:
                self.counters.inc("queue_errors")
                log.warning("queue unavailable: %s", exc)
                await sleep_or_stop(stop, 1.0)
                # A Redis that restarted empty has lost the consumer group: make it again.
                with contextlib.suppress(QueueUnavailable):
                    await self.queue.ensure_group()
                    await self.queue.join(self.consumer)

    async def execute(self, job: Job) -> None:
        with log_context(job=job.job_id):
            if isinstance(await self.queue.result(job.job_id), RankResponse):
                self.counters.inc("jobs_duplicate")
                await self.queue.acknowledge(job)
                return
            try:
                request = RankerRequest.model_validate_json(job.request)
            except ValidationError as exc:
                self.counters.inc("jobs_failed", reason="invalid")
                log.error("job %s carries an invalid request: %s", job.job_id, exc)
                await self.queue.finish(job, JobFailed(ContractError(f"invalid job: {exc}").info()))
                return
            lease = asyncio.create_task(self._renew(job))
            try:
                response = await self.ranker.rank(request)
            except BackendError as exc:
                self.counters.inc("jobs_failed", reason="backend")
                log.warning("job %s failed: %s", job.job_id, exc)
                await self.queue.finish(job, JobFailed(exc.info(), exc.detail.get("retry_after_s")))
                return
            finally:
                lease.cancel()
            await self.queue.finish(job, response)
            self.counters.inc("jobs_done")

    async def _renew(self, job: Job) -> None:
        """Hold the job's lease while ranking it (a slow model call is not a dead worker)."""
        while True:
            await asyncio.sleep(self.queue.visibility_timeout_s / 3)
            try:
                await self.queue.renew(job, self.consumer)
            except QueueUnavailable as exc:
                self.counters.inc("queue_errors")
                log.warning("could not renew the lease of job %s: %s", job.job_id, exc)


def open_queue(redis_url: str, result_ttl_s: float, visibility_timeout_s: float) -> JobQueue:
    return JobQueue(redis_client(redis_url), result_ttl_s=result_ttl_s, visibility_timeout_s=visibility_timeout_s)
