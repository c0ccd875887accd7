"""`openai`: any server that speaks OpenAI's chat-completions wire format: OpenAI itself, vLLM,
Ollama (`/v1`), llama.cpp's server, LM Studio.

    POST {base_url}/chat/completions   Authorization: Bearer {api_key} (omitted without a key)
    {"model", "messages": [{"role": "system"|"user"|"assistant", "content"}], "temperature": 0, "seed": 0}
    -> {"choices": [{"message": {"content": "..."}}]}
"""

from __future__ import annotations

from lgr_common.errors import BackendError
from lgr_common.metrics import Counters

from lgr_ranker.backends.http import ResilientPost
from lgr_ranker.settings import RankerConfig


class OpenAIChat:
    def __init__(self, post: ResilientPost, *, base_url: str, model: str, api_key: str | None = None,
                 max_tokens: int | None = None) -> None:
        self.name = f"openai:{model}"
        self.max_tokens = max_tokens
        self.model = model
        self.url = base_url.rstrip("/") + "/chat/completions"
        self._post = post
        self._headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}

    @classmethod
    def from_config(cls, config: RankerConfig, counters: Counters) -> OpenAIChat:
        post = ResilientPost.from_config("openai", config, counters)
        return cls(post, base_url=config.base_url or "https://api.openai.com/v1", model=config.model,
                   api_key=config.api_key, max_tokens=config.max_tokens)

    async def complete(self, prompt: str, system: str = "") -> str:
        return await self.chat([{"role": "user", "content": prompt}], system)

    async def chat(self, turns: list[dict[str, str]], system: str = "") -> str:
        """One answer to a conversation of user/assistant turns (the last is the user's)."""
        messages = ([{"role": "system", "content": system}] if system else []) + [
            {"role": t["role"], "content": t["content"]} for t in turns]
        # temperature 0 and a fixed seed: as repeatable as the server allows.
        payload: dict = {"model": self.model, "messages": messages, "temperature": 0, "seed": 0}
        if self.max_tokens:
            payload["max_tokens"] = self.max_tokens
        body = await self._post(self.url, json=payload, headers=self._headers)
        try:
            content = body["choices"][0]["message"].get("content")
        except (KeyError, IndexError, TypeError, AttributeError):
            raise BackendError(f"{self.name}: unexpected answer shape: {str(body)[:200]}", backend=self.name) from None
        # A refusal or a tool call carries no content: an empty answer, which parsing reports.
        return content if isinstance(content, str) else ""

    async def close(self) -> None:
        await self._post.client.aclose()
