"""MRID's HTTP API inside the mapper process: uvicorn on a socket bound before it starts (a taken
port fails the start with a clear error), its signals left to `lgr_common.service` (whose stop
asks uvicorn to exit). The same hosting as the ranker's API (`lgr_ranker.service`); services do
not import each other, so the few lines live here too."""

from __future__ import annotations

import asyncio
import contextlib
import logging
import socket
from collections.abc import Iterator

import uvicorn

from lgr_common.service import ServiceContext

from lgr_mapper.mrid.api import create_app
from lgr_mapper.mrid.database import Mrid

log = logging.getLogger(__name__)
STOP_TIMEOUT_S = 10.0


class _Server(uvicorn.Server):
    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        yield


def bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise OSError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.listen(128)
    sock.setblocking(False)
    return sock


async def serve_api(ctx: ServiceContext, mrid: Mrid, host: str, port: int, token: str | None) -> None:
    sock = bind(host, port)
    config = uvicorn.Config(create_app(mrid, token), lifespan="off", log_config=None, access_log=False,
                            timeout_graceful_shutdown=5, server_header=False)
    server = _Server(config)
    serving = asyncio.create_task(server.serve(sockets=[sock]), name="mrid-http")

    async def stop() -> None:
        server.should_exit = True
        try:
            await asyncio.wait_for(asyncio.shield(serving), STOP_TIMEOUT_S)
        except asyncio.TimeoutError:
            server.force_exit = True
            serving.cancel()
        sock.close()

    ctx.on_stop(stop)
    while not server.started:
        if serving.done():
            serving.result()
            raise RuntimeError("uvicorn stopped during startup")
        await asyncio.sleep(0.02)
    log.info("MRID API on http://%s:%d", host, sock.getsockname()[1])
