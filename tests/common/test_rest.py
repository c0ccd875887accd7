"""The HTTP APIs' shared pieces (lgr_common.rest): one liveness route, one bearer-token check, the
same answers from the ranker's API and MRID's."""

from __future__ import annotations

from typing import Annotated

import httpx
import pytest
from fastapi import Depends, FastAPI, Header

from lgr_common.rest import UNAUTHORISED, BearerToken, add_healthz


def app_with(bearer: BearerToken) -> FastAPI:
    app = FastAPI()
    add_healthz(app)

    @app.get("/as-dependency", dependencies=[Depends(bearer)])
    async def guarded() -> dict:
        return {"ok": True}

    @app.get("/inline")
    async def inline(authorization: Annotated[str | None, Header()] = None) -> dict:
        bearer.check(authorization)
        return {"ok": True}

    return app


async def get(app: FastAPI, path: str, authorization: str | None = None) -> httpx.Response:
    headers = {"Authorization": authorization} if authorization is not None else {}
    async with httpx.AsyncClient(transport=httpx.ASGITransport(app=app), base_url="http://api") as client:
        return await client.get(path, headers=headers)


@pytest.mark.parametrize("path", ["/as-dependency", "/inline"])
async def test_the_token_is_required_and_each_refusal_is_counted(path):
    refused = []
    app = app_with(BearerToken("s3cret", on_refused=lambda: refused.append(1)))
    for authorization in (None, "Bearer wrong", "Basic s3cret", "s3cret", "Bearer"):
        response = await get(app, path, authorization)
        assert response.status_code == 401, authorization
        assert response.json() == {"detail": UNAUTHORISED} and response.headers["www-authenticate"] == "Bearer"
    assert len(refused) == 5
    for authorization in ("Bearer s3cret", "bearer s3cret", "Bearer  s3cret "):
        assert (await get(app, path, authorization)).json() == {"ok": True}, authorization
    assert len(refused) == 5


async def test_no_token_no_check_and_healthz_needs_none():
    assert (await get(app_with(BearerToken(None)), "/as-dependency")).json() == {"ok": True}
    response = await get(app_with(BearerToken("s3cret")), "/healthz")
    assert response.status_code == 200 and response.json() == {"status": "ok"}
