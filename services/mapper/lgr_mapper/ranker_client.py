"""The ranker's HTTP client: `POST {LGR_RANKER_URL}/v2/rank` (DESIGN §5), and `/v1/rank` for a
ranker of before `/v2` (one that answers 404 there; its responses carry no `knowledge`).

Every failure surfaces as `RankerUnavailable` (a TransportError) with what went wrong, so the
caller (`process_viewpoint`) scores the viewpoint neutrally and the episode goes on: a timeout,
a refused connection, a non-200 status, or a body that is not a valid RankResponse.
"""

from __future__ import annotations

import httpx
from pydantic import ValidationError

from lgr_common.errors import TransportError
from lgr_common.messages import RankRequest, RankResponse


class RankerUnavailable(TransportError):
    """The ranker gave no usable answer."""


class RankerClient:
    def __init__(self, base_url: str, timeout_s: float = 30.0, auth_token: str | None = None,
                 transport: httpx.AsyncBaseTransport | None = None) -> None:
        headers = {"Authorization": f"Bearer {auth_token}"} if auth_token else {}
        self.base_url = base_url.rstrip("/")
        self.url = self.base_url + "/v2/rank"
        self._client = httpx.AsyncClient(timeout=timeout_s, headers=headers, transport=transport)

    async def rank(self, request: RankRequest) -> RankResponse:
        reply = await self._post(request)
        if reply.status_code == 404 and self.url.endswith("/v2/rank"):
            self.url = self.base_url + "/v1/rank"  # an older ranker: ask it as it expects, from now on
            reply = await self._post(request)
        if reply.status_code != 200:
            raise RankerUnavailable(f"ranker answered {reply.status_code}: {reply.text[:200]}",
                                    url=self.url, status=reply.status_code)
        try:
            return RankResponse.model_validate_json(reply.content)
        except ValidationError as exc:
            raise RankerUnavailable(f"ranker answered an invalid body: {exc.errors()[0]['msg']}", url=self.url) from None

    async def _post(self, request: RankRequest) -> httpx.Response:
        try:
            return await self._client.post(self.url, content=request.model_dump_json(exclude_none=True),
                                            headers={"Content-Type": "application/json"})
        except httpx.TimeoutException as exc:
            raise RankerUnavailable(f"ranker timed out: {type(exc).__name__}", url=self.url) from None
        except httpx.HTTPError as exc:
            raise RankerUnavailable(f"ranker unreachable: {type(exc).__name__}: {exc}", url=self.url) from None

    async def aclose(self) -> None:
        await self._client.aclose()
