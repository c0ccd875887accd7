"""Language-model backends of the ranker, chosen by name (`LGR_RANKER_BACKEND`).

    RankerBackend            the protocol: rank a normalised Query -> RankOutcome
    ├── EmbeddingBackend     `embedding` (default, offline): all-MiniLM-L6-v2 sentence embeddings
    ├── LlmBackend           `llm` (offline, extra `[llm]`): Gemma 3 270M on torch (gemma.py), scored from logits
    └── ChatBackend          the paper's prompt flow over a chat model, with parsing and repair
        ├── OpenAIChat       `openai`: any OpenAI-compatible /chat/completions server
        └── GeminiChat       `gemini`: Google's generateContent REST API

Every backend follows the paper's two steps, so `rooms` and `llm_calls` mean the same thing for
all of them: classify each candidate's objects into one of the room categories, then rank the
candidates for the target.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

from lgr_common.metrics import Counters

from lgr_ranker.query import Query, RankOutcome
from lgr_ranker.settings import RankerConfig


@runtime_checkable
class RankerBackend(Protocol):
    name: str
    """`<backend>:<model>`, reported in every response (e.g. `embedding:all-MiniLM-L6-v2`)."""
    fingerprint: str
    """A digest of everything besides the query that shapes the answer (model, prompt
    templates, room texts, weights): part of the cache key, so editing a template
    invalidates the cached answers made with the old one."""

    @property
    def ready(self) -> bool: ...
    async def warm_up(self) -> None: ...
    async def rank(self, query: Query) -> RankOutcome: ...
    async def close(self) -> None: ...


def build_backend(config: RankerConfig, counters: Counters | None = None) -> RankerBackend:
    """The backend named by `config.backend` (nothing is loaded or connected yet)."""
    counters = counters or Counters()
    if config.backend == "embedding":
        from lgr_ranker.backends.embedding import EmbeddingBackend

        return EmbeddingBackend.from_config(config)
    if config.backend == "llm":
        from lgr_ranker.backends.llm import LlmBackend

        return LlmBackend.from_config(config)
    from lgr_ranker.backends.chat import ChatBackend
    from lgr_ranker.prompts import load_prompts

    if config.backend == "openai":
        from lgr_ranker.backends.openai import OpenAIChat

        client = OpenAIChat.from_config(config, counters)
    elif config.backend == "gemini":
        from lgr_ranker.backends.gemini import GeminiChat

        client = GeminiChat.from_config(config, counters)
    else:
        raise ValueError(f"unknown ranker backend {config.backend!r}; expected embedding, llm, openai or gemini")
    return ChatBackend(client, load_prompts(config.prompts_dir), counters,
                       max_parallel_calls=config.max_parallel_calls)
