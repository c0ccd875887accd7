"""Calling a language-model server well: timeouts, retries with exponential backoff and
jitter on 429/5xx and transport errors (honouring `Retry-After`), and a circuit breaker.

    post = ResilientPost(httpx.AsyncClient(...), name="openai", retries=3, ...)
    body = await post("https://…/chat/completions", json=payload, headers=headers)

A call that still fails after its retries raises `BackendError` (with `retry_after_s` in its
detail when known) and counts against the breaker; `breaker_failures` consecutive failed calls
open it for `breaker_reset_s`, during which calls fail at once without touching the network;
then one trial call is let through (half-open) and its outcome closes or reopens it.
"""

from __future__ import annotations

import asyncio
import email.utils
import logging
import random
import time
from collections.abc import Awaitable, Callable
from typing import TYPE_CHECKING, Any, Literal

import httpx

from lgr_common.errors import BackendError
from lgr_common.metrics import Counters

if TYPE_CHECKING:
    from lgr_ranker.settings import RankerConfig

log = logging.getLogger(__name__)
RETRYABLE_STATUS = frozenset({408, 409, 425, 429, 500, 502, 503, 504})


class CircuitBreaker:
    def __init__(self, failures: int = 5, reset_s: float = 30.0, clock: Callable[[], float] = time.monotonic) -> None:
        self.failures, self.reset_s, self.clock = failures, reset_s, clock
        self._consecutive = 0
        self._opened_at: float | None = None
        self._trial = False

    @property
    def state(self) -> Literal["closed", "open", "half-open"]:
        if self._opened_at is None:
            return "closed"
        return "half-open" if self.clock() - self._opened_at >= self.reset_s else "open"

    def retry_after_s(self) -> float:
        if self._opened_at is None:
            return 0.0
        return max(0.0, self.reset_s - (self.clock() - self._opened_at))

    def allow(self) -> bool:
        state = self.state
        if state == "closed":
            return True
        if state == "half-open" and not self._trial:
            self._trial = True
            return True
        return False

    def success(self) -> None:
        self._consecutive, self._opened_at, self._trial = 0, None, False

    def failure(self) -> None:
        self._consecutive += 1
        if self._trial or self._consecutive >= self.failures:
            self._opened_at, self._trial = self.clock(), False


def retry_after(response: httpx.Response, now: float | None = None) -> float | None:
    """Seconds from a `Retry-After` header (delta-seconds or an HTTP date), if any."""
    value = response.headers.get("retry-after")
    if not value:
        return None
    try:
        return max(0.0, float(value))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(value)
    except (TypeError, ValueError):
        return None
    return max(0.0, when.timestamp() - (time.time() if now is None else now))


class ResilientPost:
    def __init__(self, client: httpx.AsyncClient, *, name: str, counters: Counters, retries: int = 3,
                 backoff_s: float = 0.5, backoff_max_s: float = 20.0, breaker: CircuitBreaker | None = None,
                 sleep: Callable[[float], Awaitable[None]] = asyncio.sleep, rng: random.Random | None = None) -> None:
        self.client, self.name, self.counters = client, name, counters
        self.retries, self.backoff_s, self.backoff_max_s = retries, backoff_s, backoff_max_s
        self.breaker = breaker or CircuitBreaker()
        self._sleep = sleep
        # Jitter only spreads retries in time; it never touches an answer, so its seed is free.
        self._rng = rng or random.Random()

    @classmethod
    def from_config(cls, name: str, config: RankerConfig, counters: Counters) -> ResilientPost:
        """The timeouts, retries and breaker of the ranker's settings, on a pooled client."""
        return cls(http_client(config.timeout_s), name=name, counters=counters, retries=config.retries,
                   backoff_s=config.backoff_s, backoff_max_s=config.backoff_max_s,
                   breaker=CircuitBreaker(config.breaker_failures, config.breaker_reset_s))

    def delay(self, attempt: int, hint: float | None) -> float:
        """Retry-After when the server gave one (capped), else exponential backoff with equal jitter."""
        if hint is not None:
            return min(hint, self.backoff_max_s)
        ceiling = min(self.backoff_max_s, self.backoff_s * 2 ** attempt)
        return ceiling / 2 + self._rng.uniform(0, ceiling / 2)

    async def __call__(self, url: str, *, json: dict[str, Any], headers: dict[str, str] | None = None) -> Any:
        if not self.breaker.allow():
            self.counters.inc("backend_errors", backend=self.name, reason="circuit_open")
            raise BackendError(f"{self.name}: circuit open after repeated failures", backend=self.name,
                               retry_after_s=round(self.breaker.retry_after_s(), 1))
        try:
            body = await self._attempts(url, json, headers or {})
        except BackendError:
            self.breaker.failure()
            raise
        self.breaker.success()
        return body

    async def _attempts(self, url: str, payload: dict[str, Any], headers: dict[str, str]) -> Any:
        last = ""
        hint: float | None = None
        for attempt in range(self.retries + 1):
            if attempt:
                wait = self.delay(attempt - 1, hint)
                self.counters.inc("backend_retries", backend=self.name)
                log.warning("%s: retry %d/%d in %.2f s after %s", self.name, attempt, self.retries, wait, last)
                await self._sleep(wait)
            hint = None
            try:
                response = await self.client.post(url, json=payload, headers=headers)
            except httpx.TimeoutException as exc:
                last = f"timeout ({type(exc).__name__})"
                self.counters.inc("backend_errors", backend=self.name, reason="timeout")
                continue
            except httpx.TransportError as exc:
                last = f"transport error ({exc!r})"
                self.counters.inc("backend_errors", backend=self.name, reason="transport")
                continue
            if response.status_code in RETRYABLE_STATUS:
                last, hint = f"HTTP {response.status_code}", retry_after(response)
                self.counters.inc("backend_errors", backend=self.name, reason=str(response.status_code))
                continue
            if response.status_code >= 400:
                self.counters.inc("backend_errors", backend=self.name, reason=str(response.status_code))
                raise BackendError(f"{self.name}: HTTP {response.status_code}: {response.text[:300]}",
                                   backend=self.name, status=response.status_code)
            try:
                return response.json()
            except ValueError:
                self.counters.inc("backend_errors", backend=self.name, reason="invalid_json")
                raise BackendError(f"{self.name}: the answer is not JSON: {response.text[:200]!r}",
                                   backend=self.name) from None
        raise BackendError(f"{self.name}: failed after {self.retries + 1} attempts; last: {last}",
                           backend=self.name, retry_after_s=hint)


def http_client(timeout_s: float) -> httpx.AsyncClient:
    """One pooled client per backend; the whole call (connect, send, read) is bounded."""
    return httpx.AsyncClient(timeout=httpx.Timeout(timeout_s, connect=min(10.0, timeout_s)),
                             limits=httpx.Limits(max_connections=32, max_keepalive_connections=16))
