"""Configuration of the ranker service (environment, prefix `LGR_`).

`RankerSettings` is read from the environment at the edge (CLI, API, worker); the core takes the
plain `RankerConfig` built from it by `RankerConfig.from_settings`, so a test or the in-process
evaluation can configure a `Ranker` without touching the environment.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import Field, SecretStr, field_validator

from lgr_common.bounds import Ge, Gt, Le
from lgr_common.settings import CoreFields, settings_class

BackendName = Literal["embedding", "openai", "gemini", "llm"]
PromptStyleName = Literal["paper", "compact"]

DEFAULT_MODELS: dict[str, str] = {
    "embedding": "all-MiniLM-L6-v2",
    "openai": "gpt-4o-mini",
    "gemini": "gemini-2.0-flash",
    "llm": "gemma-3-270m-q4_k_m",
}
DEFAULT_BASE_URLS: dict[str, str] = {
    "openai": "https://api.openai.com/v1",
    "gemini": "https://generativelanguage.googleapis.com",
}


@dataclass(frozen=True)
class RankerConfig:
    """What the core needs, as plain values; every field but `model`, `base_url`, `api_key` and
    `redis_url` is the setting `LGR_RANKER_<FIELD>` with this default and these bounds."""

    backend: BackendName = "embedding"
    model: str = DEFAULT_MODELS["embedding"]
    base_url: str | None = None
    api_key: str | None = None
    prompt_style: PromptStyleName = "paper"
    prompts_dir: Path | None = None
    """A folder with `paper.toml` / `compact.toml` replacing the packaged prompt templates."""
    rooms_file: Path | None = None
    """A TOML file replacing the embedding backend's packaged room descriptions."""
    model_path: Path | None = None
    """`llm` backend: the GGUF model file (written there from the package if missing); None: the
    user cache (`~/.cache/lgr/gemma-3-270m-q4_k_m.gguf`)."""
    llm_file: Path | None = None
    """A TOML file replacing the `llm` backend's packaged templates (`backends/llm.toml`)."""
    room_weight: Annotated[float, Ge(0), Le(1)] = 0.5
    """Embedding backend: weight of target-to-room affinity against target-to-object affinity."""
    room_temperature: Annotated[float, Gt(0), Le(10)] = 0.1
    """Embedding backend: temperature of the room prior that scores a view with no detection
    (the soft maximum of the target's room affinities; small = optimistic, large = their mean)."""
    room_softness: Annotated[float, Ge(0), Le(10)] = 0.05
    """Embedding backend: temperature of P(room | view) = softmax(room scores / softness), over
    which a view's room term is the expected target-to-room affinity; 0: the best room only."""
    frontier_weight: Annotated[float, Ge(0), Le(10)] = 0.5
    """Embedding backend: weight of the exploration term, min(1, frontier cells / 200) of a
    candidate that carries `frontier_cells` (0: rank by knowledge alone)."""
    knowledge_temperature: Annotated[float, Gt(0), Le(10)] = 0.05
    """Embedding backend: P(target | candidate) = softmax(knowledge score / this) over the
    candidates (`RankResponse.knowledge`); the knowledge score is the ranking's score without the
    exploration term, on the cosine scale."""
    llm_knowledge_temperature: Annotated[float, Gt(0), Le(100)] = 1.0
    """`llm` backend: the same over its target-to-room log-probabilities (1: P(room | target)
    itself)."""
    torch_threads: Annotated[int, Ge(1), Le(64)] = 1
    device: str = "cpu"
    timeout_s: Annotated[float, Gt(0)] = 60.0
    """One HTTP call to the language model."""
    retries: Annotated[int, Ge(0), Le(10)] = 3
    backoff_s: Annotated[float, Ge(0)] = 0.5
    backoff_max_s: Annotated[float, Ge(0)] = 20.0
    breaker_failures: Annotated[int, Ge(1)] = 5
    """Consecutive failed calls that open the circuit breaker."""
    breaker_reset_s: Annotated[float, Gt(0)] = 30.0
    max_parallel_calls: Annotated[int, Ge(1), Le(64)] = 8
    max_tokens: Annotated[int, Ge(1), Le(65536)] | None = None
    """Chat backends: the most tokens one answer may have (`max_tokens` / `maxOutputTokens`);
    None: the server's default (a base model may otherwise write until its context is full)."""
    cache_ttl_s: Annotated[float, Gt(0)] = 7 * 24 * 3600.0
    cache_items: Annotated[int, Ge(1)] = 100_000
    redis_url: str | None = None

    @classmethod
    def from_settings(cls, settings: RankerSettings) -> RankerConfig:
        backend = settings.ranker_backend
        return CORE.build(
            settings,
            model=settings.ranker_model or DEFAULT_MODELS[backend],
            base_url=(settings.ranker_base_url or DEFAULT_BASE_URLS.get(backend) or None),
            api_key=settings.ranker_api_key.get_secret_value() if settings.ranker_api_key else None,
            redis_url=settings.redis_url,
        )


CORE = CoreFields(RankerConfig, prefix="ranker_", exclude=("model", "base_url", "api_key", "redis_url"))


class RankerSettings(settings_class("RankerCoreSettings", CORE)):
    """Every `LGR_RANKER_*` variable (see services/ranker/README.md for the table): the core's
    (`RankerConfig`) and the service's own below."""

    ranker_model: str | None = None
    """None: the backend's default (`DEFAULT_MODELS`)."""
    ranker_base_url: str | None = None
    """The language-model server; None: the provider's public endpoint (`DEFAULT_BASE_URLS`)."""
    ranker_api_key: SecretStr | None = None
    """The provider's key (Bearer for OpenAI-compatible servers, x-goog-api-key for Gemini)."""

    ranker_auth_token: SecretStr | None = None
    """Bearer token required on POST /v1/rank when set."""
    ranker_max_body_bytes: Annotated[int, Field(ge=1024)] = 256 * 1024
    ranker_job_timeout_s: Annotated[float, Field(gt=0)] = 60.0
    """How long the API waits for a worker before answering 503."""
    ranker_visibility_timeout_s: Annotated[float, Field(gt=0)] = 10.0
    """A job whose worker stopped renewing its lease this long ago is taken over by another
    (XAUTOCLAIM); a live worker renews it every third of this while ranking. Keep it well
    below the mapper's ranker timeout (30 s), so a dead worker's job is still answered."""
    ranker_result_ttl_s: Annotated[float, Field(gt=0)] = 3600.0
    ranker_retry_after_s: Annotated[int, Field(ge=1)] = 2
    """The Retry-After (seconds) of a 503 when no better hint is known."""
    ranker_worker_concurrency: Annotated[int, Field(ge=1, le=256)] = 1
    """Jobs one worker runs at once (1 for the CPU-bound embedding backend; more for chat backends)."""
    ranker_inline_fallback: bool = True
    """With Redis unreachable, the API ranks inline (without cache) instead of answering 503."""

    @field_validator("ranker_model", "ranker_base_url", "ranker_api_key", "ranker_auth_token", mode="before")
    @classmethod
    def _empty_is_none(cls, value: Any) -> Any:
        return None if value == "" else value

    def check(self) -> None:
        if self.ranker_prompts_dir is not None and not self.ranker_prompts_dir.is_dir():
            raise ValueError(f"ranker_prompts_dir {str(self.ranker_prompts_dir)!r} is no folder")
        if self.ranker_rooms_file is not None and not self.ranker_rooms_file.is_file():
            raise ValueError(f"ranker_rooms_file {str(self.ranker_rooms_file)!r} is no file")
        RankerConfig.from_settings(self)
