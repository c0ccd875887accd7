"""Hosting an ASGI app inside a service (`lgr_common.service.run`): the ranker's REST API and
the mapper's MRID API.

uvicorn's `Server.serve()` normally installs its own SIGINT/SIGTERM handlers, which would take
the signals away from the service runtime (whose stop event also closes the bus and publishes
the final "stopping" heartbeat). `_Server` leaves the signals to the runtime; on stop, the
runtime's cleanup asks uvicorn to exit and waits for a graceful shutdown. The socket is bound
before uvicorn starts, so a taken port fails the service start with a clear error (uvicorn would
`sys.exit` from inside the loop). uvicorn is imported on use: only services that serve HTTP
depend on it.
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import logging
import socket

from lgr_common.service import ServiceContext

log = logging.getLogger(__name__)
STOP_TIMEOUT_S = 10.0


def bind(host: str, port: int, backlog: int = 2048) -> socket.socket:
    """The listening socket (port 0: a free one)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    # IPPROTO_TCP explicitly: asyncio sets TCP_NODELAY on accepted connections only for sockets
    # whose proto says TCP; without it, Nagle and delayed ACKs add ~40 ms to keep-alive requests.
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise OSError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.listen(backlog)
    sock.setblocking(False)
    return sock


async def serve_asgi(ctx: ServiceContext, app, host: str, port: int, *, lifespan: str = "on",
                     name: str = "uvicorn", backlog: int = 2048) -> socket.socket:
    """Serve `app` on `host:port` for the life of the service; returns once uvicorn is up (the
    socket, for the port actually bound). uvicorn stopping during start-up raises."""
    import uvicorn

    class _Server(uvicorn.Server):
        @contextlib.contextmanager
        def capture_signals(self):
            yield

    sock = bind(host, port, backlog)
    config = uvicorn.Config(app, lifespan=lifespan, log_config=None, access_log=False,
                            timeout_graceful_shutdown=5, server_header=False)
    server = _Server(config)
    serving = asyncio.create_task(server.serve(sockets=[sock]), name=name)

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
            serving.result()  # raises what stopped uvicorn
            raise RuntimeError("uvicorn stopped during startup")
        await asyncio.sleep(0.02)
    return sock


def is_loopback(host: str) -> bool:
    """Whether `host` only reaches this machine (a server there needs no bearer token)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False
