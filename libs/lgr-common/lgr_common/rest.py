"""What the project's HTTP APIs share (the ranker's REST API, the mapper's MRID API): the liveness
route and the bearer-token check, written once so both answer alike.

    add_healthz(app)                                        # GET /healthz -> {"status": "ok"}
    bearer = BearerToken(token, on_refused=count)           # token None: no check
    @app.get(..., dependencies=[Depends(bearer)])           # as a dependency, or
    bearer.check(request.headers.get("authorization"))      # called inline on a hot path

A request whose `Authorization` is not `Bearer <token>` (the scheme in any case, RFC 7235) gets
401 `{"detail": "missing or wrong bearer token"}` with `WWW-Authenticate: Bearer`; the token is
compared in constant time. FastAPI is imported here: only the services that serve HTTP (and
depend on it) import this module, as with `lgr_common.asgi`'s uvicorn.
"""

from __future__ import annotations

import hmac
from collections.abc import Callable
from typing import Annotated

from fastapi import FastAPI, Header, HTTPException

UNAUTHORISED = "missing or wrong bearer token"


async def healthz() -> dict[str, str]:
    return {"status": "ok"}


def add_healthz(app: FastAPI) -> None:
    """`GET /healthz`: liveness, the process answers (readiness is each API's own `/readyz`)."""
    app.add_api_route("/healthz", healthz, methods=["GET"], summary="Liveness: the process answers")


class BearerToken:
    """The bearer-token check of one API; `on_refused` is called for each refused request (a
    counter)."""

    def __init__(self, token: str | None, on_refused: Callable[[], None] | None = None) -> None:
        self.token, self.on_refused = token, on_refused

    def accepts(self, authorization: str | None) -> bool:
        if self.token is None:
            return True
        scheme, _, given = (authorization or "").partition(" ")
        return scheme.lower() == "bearer" and hmac.compare_digest(given.strip().encode(), self.token.encode())

    def check(self, authorization: str | None) -> None:
        """Raise the 401 unless `authorization` carries the token."""
        if not self.accepts(authorization):
            if self.on_refused is not None:
                self.on_refused()
            raise HTTPException(401, UNAUTHORISED, headers={"WWW-Authenticate": "Bearer"})

    def __call__(self, authorization: Annotated[str | None, Header()] = None) -> None:
        """As a FastAPI dependency."""
        self.check(authorization)
