"""MRID's HTTP API inside the mapper process, hosted like the ranker's (`lgr_common.asgi`: a
socket bound before uvicorn starts, signals left to `lgr_common.service`)."""

from __future__ import annotations

import logging

from lgr_common.asgi import serve_asgi
from lgr_common.service import ServiceContext

from lgr_mapper.mrid.api import create_app
from lgr_mapper.mrid.database import Mrid

log = logging.getLogger(__name__)


async def serve_api(ctx: ServiceContext, mrid: Mrid, host: str, port: int, token: str | None) -> None:
    sock = await serve_asgi(ctx, create_app(mrid, token), host, port, lifespan="off", name="mrid-http", backlog=128)
    log.info("MRID API on http://%s:%d", host, sock.getsockname()[1])
