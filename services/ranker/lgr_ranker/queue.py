"""The job queue between `lgr ranker api` and any number of `lgr ranker worker` processes:
a Redis Stream with one consumer group.

Why plain Redis Streams rather than a job library (RQ, arq, Celery): the ranker already needs
Redis and nothing else, a stream's consumer group gives exactly the at-least-once semantics
needed (pending entries per consumer, XAUTOCLAIM takeover, XACK) in a few commands that any
language can speak, and the API must wait on one job's result with a deadline, which job
libraries model awkwardly. The whole protocol:

    API     XADD    lgr:ranker:jobs  {job, request}              job = request_id or a uuid
            BLPOP   lgr:ranker:done:{job}   (1 s slices, until the job timeout; then 503)
            GET     lgr:ranker:result:{job}  between slices (a duplicate waiter's result)
    worker  XAUTOCLAIM  jobs idle > visibility timeout (a dead worker's jobs), else
            XREADGROUP  GROUP workers <consumer> BLOCK 1000 STREAMS jobs >
            GET     lgr:ranker:result:{job}: already answered -> just acknowledge (idempotent)
            XCLAIM  <own job> JUSTID every third of the visibility timeout while ranking (a lease:
                    a slow model call is not mistaken for a dead worker)
            SET     lgr:ranker:result:{job} (TTL) ; RPUSH + EXPIRE lgr:ranker:done:{job}
            XACK + XDEL

A worker killed mid-job leaves its entry pending and stops renewing it; once idle longer than
the visibility timeout another worker claims and runs it. Ranking is deterministic, so running a job twice gives the
same answer, and the result key makes a repeated `request_id` return the first answer.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
import uuid
from dataclasses import dataclass

import redis.asyncio as aioredis
from redis.exceptions import RedisError, ResponseError

from lgr_common.errors import ErrorInfo, TransportError
from lgr_common.messages.ranking import RankRequest, RankResponse

from lgr_ranker.messages import RankerResponse

log = logging.getLogger(__name__)
STREAM = "lgr:ranker:jobs"
GROUP = "workers"
STREAM_MAXLEN = 100_000
ERROR_TTL_S = 10.0
"""A failed job's error is kept only briefly, so a retry with the same request_id runs again."""


class QueueUnavailable(TransportError):
    """Redis could not be reached."""


@dataclass(frozen=True)
class Job:
    entry: str
    """The stream entry id (for XACK)."""
    job_id: str
    request: str
    """The RankRequest as JSON."""


@dataclass(frozen=True)
class JobFailed:
    """A worker could not rank the job (its backend failed, or the request was invalid)."""

    error: ErrorInfo
    retry_after_s: float | None = None


def new_job_id(request: RankRequest) -> str:
    return request.request_id or uuid.uuid4().hex


def _result_key(job_id: str) -> str:
    return f"lgr:ranker:result:{job_id}"


def _done_key(job_id: str) -> str:
    return f"lgr:ranker:done:{job_id}"


def _decode(raw: bytes) -> RankResponse | JobFailed:
    data = json.loads(raw)
    if "error" in data:
        return JobFailed(ErrorInfo.model_validate(data["error"]), data.get("retry_after_s"))
    return RankerResponse.model_validate(data)


class JobQueue:
    def __init__(self, client: aioredis.Redis, *, result_ttl_s: float = 3600.0,
                 visibility_timeout_s: float = 10.0) -> None:
        self.client = client
        self.result_ttl_s = result_ttl_s
        self.visibility_timeout_s = visibility_timeout_s

    async def _do(self, coroutine):  # type: ignore[no-untyped-def]
        try:
            return await coroutine
        except (RedisError, OSError) as exc:
            raise QueueUnavailable(f"redis: {exc}") from exc

    async def ensure_group(self) -> None:
        try:
            await self._do(self.client.xgroup_create(STREAM, GROUP, id="0", mkstream=True))
        except QueueUnavailable as exc:
            if isinstance(exc.__cause__, ResponseError) and "BUSYGROUP" in str(exc.__cause__):
                return
            raise

    # The API's side.

    async def submit(self, job_id: str, request: RankRequest) -> None:
        fields = {"job": job_id, "request": request.model_dump_json()}
        await self._do(self.client.xadd(STREAM, fields, maxlen=STREAM_MAXLEN, approximate=True))

    async def result(self, job_id: str) -> RankResponse | JobFailed | None:
        raw = await self._do(self.client.get(_result_key(job_id)))
        return None if raw is None else _decode(raw)

    async def wait(self, job_id: str, timeout_s: float) -> RankResponse | JobFailed | None:
        """The job's result, or None when no worker answered within `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            # Short slices stay below the client's socket timeout and let a second waiter on the
            # same job id (which loses the BLPOP race) find the stored result.
            popped = await self._do(self.client.blpop([_done_key(job_id)], timeout=max(0.01, min(1.0, remaining))))
            if popped is not None:
                return _decode(popped[1])
            stored = await self.result(job_id)
            if stored is not None:
                return stored

    async def depth(self) -> int:
        """Jobs not yet acknowledged: waiting in the stream plus pending on workers."""
        try:
            groups = await self._do(self.client.xinfo_groups(STREAM))
        except QueueUnavailable as exc:
            if isinstance(exc.__cause__, ResponseError):  # no stream yet
                return 0
            raise
        for group in groups:
            name = group.get("name")
            if name in (GROUP, GROUP.encode()):
                if "lag" not in group and b"lag" not in group:
                    # Redis 6.2 reports no lag (7.0 does): a finished job is acknowledged and
                    # deleted, so the stream holds exactly the waiting and the running ones.
                    return int(await self._do(self.client.xlen(STREAM)))
                return int(group.get("lag") or 0) + int(group.get("pending") or 0)
        return 0

    # The worker's side.

    async def join(self, consumer: str) -> None:
        """Register the consumer now (XREADGROUP would only create it with its first job), so
        the group lists every live worker."""
        await self._do(self.client.xgroup_createconsumer(STREAM, GROUP, consumer))

    async def leave(self, consumer: str) -> None:
        """Remove the consumer on a clean stop, unless it still holds jobs (others claim those)."""
        for info in await self._do(self.client.xinfo_consumers(STREAM, GROUP)):
            if _text(info["name"]) == consumer and not info["pending"]:
                await self._do(self.client.xgroup_delconsumer(STREAM, GROUP, consumer))

    async def claim_stale(self, consumer: str, count: int = 1) -> list[Job]:
        """Jobs another consumer took but did not acknowledge within the visibility timeout."""
        reply = await self._do(self.client.xautoclaim(STREAM, GROUP, consumer,
                                                      min_idle_time=int(self.visibility_timeout_s * 1000),
                                                      start_id="0-0", count=count))
        return self._jobs(reply[1])

    async def renew(self, job: Job, consumer: str) -> None:
        """Reset the job's idle time: the worker holding it is alive and still ranking."""
        await self._do(self.client.xclaim(STREAM, GROUP, consumer, min_idle_time=0, message_ids=[job.entry],
                                          justid=True))

    async def read(self, consumer: str, block_ms: int = 1000, count: int = 1) -> list[Job]:
        reply = await self._do(self.client.xreadgroup(GROUP, consumer, {STREAM: ">"}, count=count, block=block_ms))
        return [job for _, entries in reply or [] for job in self._jobs(entries)]

    @staticmethod
    def _jobs(entries: list) -> list[Job]:
        jobs = []
        for entry, fields in entries:
            if not fields:  # deleted while pending
                continue
            jobs.append(Job(entry=_text(entry), job_id=_text(fields.get(b"job", b"")),
                            request=_text(fields.get(b"request", b"{}"))))
        return jobs

    async def finish(self, job: Job, outcome: RankResponse | JobFailed) -> None:
        if isinstance(outcome, JobFailed):
            payload = json.dumps({"error": outcome.error.model_dump(mode="json"), "retry_after_s": outcome.retry_after_s})
            ttl = ERROR_TTL_S
        else:
            payload, ttl = outcome.model_dump_json(), self.result_ttl_s
        async with self.client.pipeline(transaction=True) as pipe:
            pipe.set(_result_key(job.job_id), payload, px=int(ttl * 1000))
            pipe.rpush(_done_key(job.job_id), payload)
            pipe.pexpire(_done_key(job.job_id), int(ttl * 1000))
            pipe.xack(STREAM, GROUP, job.entry)
            pipe.xdel(STREAM, job.entry)
            await self._do(pipe.execute())

    async def acknowledge(self, job: Job) -> None:
        async with self.client.pipeline(transaction=True) as pipe:
            pipe.xack(STREAM, GROUP, job.entry)
            pipe.xdel(STREAM, job.entry)
            await self._do(pipe.execute())

    async def close(self) -> None:
        await self.client.aclose()


def _text(value: bytes | str) -> str:
    return value.decode() if isinstance(value, bytes) else value


async def sleep_or_stop(stop: asyncio.Event, seconds: float) -> None:
    try:
        await asyncio.wait_for(stop.wait(), seconds)
    except asyncio.TimeoutError:
        pass
