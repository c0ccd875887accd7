"""`gemini`: Google's Gemini `generateContent` REST API (the paper used Gemini).

    POST {base_url}/v1beta/models/{model}:generateContent      x-goog-api-key: {api_key}
    {"contents": [{"role": "user"|"model", "parts": [{"text": prompt}]}, ...],
     "systemInstruction": {"parts": [{"text": system}]}, "generationConfig": {"temperature": 0}}
    -> {"candidates": [{"content": {"parts": [{"text": "..."}]}}]}

The key travels in the `x-goog-api-key` header (Google accepts it there or as `?key=`), so it
never appears in a URL that a proxy or a log might keep.
"""

from __future__ import annotations

from urllib.parse import quote

from lgr_common.errors import BackendError
from lgr_common.metrics import Counters

from lgr_ranker.backends.http import ResilientPost
from lgr_ranker.settings import RankerConfig


class GeminiChat:
    def __init__(self, post: ResilientPost, *, base_url: str, model: str, api_key: str | None = None,
                 max_tokens: int | None = None) -> None:
        self.name = f"gemini:{model}"
        self.max_tokens = max_tokens
        self.model = model
        self.url = f"{base_url.rstrip('/')}/v1beta/models/{quote(model, safe='-._')}:generateContent"
        self._post = post
        self._headers = {"x-goog-api-key": api_key} if api_key else {}

    @classmethod
    def from_config(cls, config: RankerConfig, counters: Counters) -> GeminiChat:
        post = ResilientPost.from_config("gemini", config, counters)
        return cls(post, base_url=config.base_url or "https://generativelanguage.googleapis.com", model=config.model,
                   api_key=config.api_key, max_tokens=config.max_tokens)

    async def complete(self, prompt: str, system: str = "") -> str:
        return await self.chat([{"role": "user", "content": prompt}], system)

    async def chat(self, turns: list[dict[str, str]], system: str = "") -> str:
        """One answer to a conversation of user/assistant turns (Gemini calls the assistant
        `model`)."""
        contents = [{"role": "model" if t["role"] == "assistant" else "user", "parts": [{"text": t["content"]}]}
                    for t in turns]
        payload: dict = {"contents": contents, "generationConfig": {"temperature": 0}}
        if self.max_tokens:
            payload["generationConfig"]["maxOutputTokens"] = self.max_tokens
        if system:
            payload["systemInstruction"] = {"parts": [{"text": system}]}
        body = await self._post(self.url, json=payload, headers=self._headers)
        if not isinstance(body, dict):
            raise BackendError(f"{self.name}: unexpected answer shape: {str(body)[:200]}", backend=self.name)
        candidates = body.get("candidates")
        if not candidates:
            # Blocked by a safety filter (promptFeedback.blockReason): an empty answer.
            return ""
        try:
            parts = candidates[0].get("content", {}).get("parts", [])
            return "".join(p.get("text", "") for p in parts if isinstance(p, dict) and not p.get("thought"))
        except (AttributeError, IndexError, TypeError):
            raise BackendError(f"{self.name}: unexpected answer shape: {str(body)[:200]}", backend=self.name) from None

    async def close(self) -> None:
        await self._post.client.aclose()
