"""`lgr router`: the Zenoh router of a deployment (zenoh-python in router mode), configured from
`LGR_*` settings like every service, so that its TLS, the users it admits and its access control
rules come from the same code (`lgr_common.security`, rules from `lgr_common.keys.GRANTS`):

    LGR_ZENOH_LISTEN=tls/0.0.0.0:7447  LGR_ZENOH_TLS_CA=ca.pem  LGR_ZENOH_TLS_CERT=router.pem
    LGR_ZENOH_TLS_KEY=router.key  LGR_ZENOH_USERS_FILE=users.txt  LGR_ZENOH_ACCESS_CONTROL=true

It heartbeats on `lgr/{r}/health/router` like a service (`lgr status --service router`), with
the router-side metrics:

- `router_refused{reason=tls|usrpwd}`: sessions refused at the handshake (no or a foreign client
  certificate; a missing or wrong user/password). Zenoh 1.10 keeps no counter of these (its admin
  space `@/<zid>/router/metrics` holds only `zenoh_build_info`), but logs each one on the
  accepting side; the router reads its own Zenoh log (stdout) and counts those records (a
  `RUST_LOG` set in its environment replaces the log filter that makes them visible).
- `router_sessions{user=...}`: the sessions open now, by authenticated user (Zenoh's admin space).

Messages that access control denies to an admitted session are not counted: Zenoh logs them only
at TRACE level, one record per message checked. The denied publisher or querier sees nothing
(its puts vanish, its queries get no answer), which is what the deployment tests check.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import threading

import zenoh

from lgr_common import __version__
from lgr_common.errors import SettingError
from lgr_common.service import ServiceContext, serve
from lgr_common.settings import LgrSettings

_ANSI = re.compile(r"\x1b\[[0-9;]*m")
REFUSALS: tuple[tuple[str, re.Pattern[str]], ...] = (
    ("tls", re.compile(r"zenoh_link_tls::unicast: (peer sent no certificates|invalid peer certificate"
                       r"|received fatal alert)")),
    ("usrpwd", re.compile(r"establishment::accept: UsrPwd extension - Recv \w+\. ")),
)
# WARN for TLS refusals; the user/password verdict is a DEBUG record of the accepting side.
ZENOH_LOG = "warn,zenoh_transport::unicast::establishment::accept=debug"


def refusal_of(line: str) -> str | None:
    """The reason (`tls`, `usrpwd`) when a Zenoh log line records a refused session."""
    for reason, pattern in REFUSALS:
        if pattern.search(line):
            return reason
    return None


class ZenohLog:
    """Zenoh's log (written by Rust to fd 1) through a pipe: refusals are counted, WARN and
    ERROR records pass on to the real stdout, the DEBUG chatter is dropped."""

    def __init__(self) -> None:
        self.refused: dict[str, int] = {}
        self._lock = threading.Lock()

    def start(self) -> None:
        read_fd, write_fd = os.pipe()
        self._out = os.dup(1)
        os.dup2(write_fd, 1)
        os.close(write_fd)
        threading.Thread(target=self._pump, args=(read_fd,), name="zenoh-log", daemon=True).start()
        zenoh.init_log_from_env_or(ZENOH_LOG)

    def _pump(self, read_fd: int) -> None:
        with os.fdopen(read_fd, "rb") as pipe:
            for raw in pipe:
                line = _ANSI.sub("", raw.decode(errors="replace"))
                reason = refusal_of(line)
                if reason is not None:
                    with self._lock:
                        self.refused[reason] = self.refused.get(reason, 0) + 1
                if reason is not None or " DEBUG " not in line[:40]:
                    os.write(self._out, raw)

    def counts(self) -> dict[str, int]:
        with self._lock:
            return dict(self.refused)


def sessions_by_user(session: zenoh.Session) -> dict[str, int]:
    """Open sessions per authenticated user, from the router's admin space."""
    selector = f"@/{session.zid()}/session/transport/unicast/*/link/*"
    users: dict[str, int] = {}
    for reply in session.get(selector, timeout=2.0):
        if reply.ok is None:
            continue
        try:
            link = json.loads(reply.ok.payload.to_bytes())
        except ValueError:
            continue
        user = link.get("auth_identifier") or "anonymous"
        users[user] = users.get(user, 0) + 1
    return users


async def router_main(ctx: ServiceContext, zenoh_log: ZenohLog) -> None:
    ctx.status = "ok"
    known: set[str] = set()
    while True:
        for reason, count in zenoh_log.counts().items():
            ctx.counters.set("router_refused", count, reason=reason)
        users = await asyncio.to_thread(sessions_by_user, ctx.bus.session)
        for user in known | set(users):
            ctx.counters.set("router_sessions", users.get(user, 0), user=user)
        known |= set(users)
        ctx.detail = f"{sum(users.values())} sessions, {sum(zenoh_log.counts().values())} refused"
        await asyncio.sleep(ctx.settings.heartbeat_s)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="lgr router", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.parse_args(argv)
    settings = LgrSettings()
    if not settings.zenoh_listen:
        raise SettingError("LGR_ZENOH_LISTEN", "the router needs the endpoint(s) it listens on, e.g. tls/0.0.0.0:7447")
    zenoh_log = ZenohLog()
    zenoh_log.start()
    serve("router", settings, lambda ctx: router_main(ctx, zenoh_log), __version__, zenoh_mode="router")
