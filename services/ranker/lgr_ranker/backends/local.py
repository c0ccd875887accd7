"""What the offline backends (`embedding`, `llm`) share: a model loaded lazily, once, and every
call to it on one thread of their own, so model work never runs on the event loop and never two
calls at once. A subclass gives the loader and implements `rank_sync`."""

from __future__ import annotations

import asyncio
import logging
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from typing import Generic, TypeVar

from lgr_ranker.query import Query, RankOutcome

log = logging.getLogger(__name__)
M = TypeVar("M")


class LocalModelBackend(Generic[M]):
    name: str

    def __init__(self, load: Callable[[], M], thread_name: str) -> None:
        self._load = load
        self._model: M | None = None
        self._load_lock = threading.Lock()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix=thread_name)

    @property
    def ready(self) -> bool:
        return self._model is not None

    async def warm_up(self) -> None:
        await asyncio.get_running_loop().run_in_executor(self._executor, self._ensure_loaded)

    async def rank(self, query: Query) -> RankOutcome:
        return await asyncio.get_running_loop().run_in_executor(self._executor, self.rank_sync, query)

    async def close(self) -> None:
        self._executor.shutdown(wait=False, cancel_futures=True)

    def rank_sync(self, query: Query) -> RankOutcome:
        raise NotImplementedError

    def _ensure_loaded(self) -> M:
        with self._load_lock:
            if self._model is None:
                log.info("loading %s", self.name)
                self._model = self._load()
            return self._model
