"""The Zenoh session of a process, from settings: endpoints, mode, TLS and credentials."""

from __future__ import annotations

import json
import logging

import zenoh

from lgr_common import security
from lgr_common.errors import SettingsError
from lgr_common.settings import LgrSettings

log = logging.getLogger(__name__)


def zenoh_config(settings: LgrSettings, service: str | None = None, mode: str | None = None) -> zenoh.Config:
    """Peer (or client, or router) mode on explicit endpoints, multicast scouting off unless
    asked, with the TLS, authentication and access control the settings ask for
    (`lgr_common.security`; a SettingError names what is wrong)."""
    listen, connect = _endpoints(settings, service, mode)
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(mode or settings.zenoh_mode))
    config.insert_json5("listen/endpoints", json.dumps(listen))
    config.insert_json5("connect/endpoints", json.dumps(connect))
    config.insert_json5("scouting/multicast/enabled", json.dumps(settings.zenoh_multicast))
    if mode == "router":  # its admin space lists the open sessions (access control keeps clients out)
        config.insert_json5("adminspace/enabled", "true")
    security.apply(config, settings, listen, connect)
    return config


def _endpoints(settings: LgrSettings, service: str | None, mode: str | None) -> tuple[list[str], list[str]]:
    if mode == "router":  # a router listens where it is told and joins only the routers it is told
        return list(settings.zenoh_listen), list(settings.zenoh_connect)
    return settings.zenoh_endpoints(service)


def open_session(settings: LgrSettings, service: str | None = None, mode: str | None = None) -> zenoh.Session:
    """`zenoh.open` of `zenoh_config`; a session the router refuses raises a SettingError that
    names the setting to fix (Zenoh itself only says "Unable to connect")."""
    config = zenoh_config(settings, service, mode)
    listen, connect = _endpoints(settings, service, mode)
    log.info("zenoh: %s", security.posture(settings, listen, connect))
    exposed = security.exposed(settings, listen)
    if exposed:
        log.warning("zenoh: listening on %s without TLS or authentication: anyone who reaches it can command "
                    "the robot (see `lgr certs`)", ", ".join(exposed))
    try:
        return zenoh.open(config)
    except zenoh.ZError as exc:
        if "listener" in str(exc).lower():
            return _open_beside(settings, service, exc)
        if "Unable to connect" in str(exc) and security.is_secure(settings):
            raise security.explain_refusal(settings, connect, exc) from None
        raise


def _open_beside(settings: LgrSettings, service: str | None, exc: zenoh.ZError) -> zenoh.Session:
    reason = str(exc).split(" at /")[0]
    listen, _ = settings.zenoh_endpoints(service)
    if settings.zenoh_listen:
        raise SettingsError([f"LGR_ZENOH_LISTEN={','.join(listen)!r}: cannot listen there ({reason}); "
                             "accepted values: free endpoints, or unset for the local defaults"]) from None
    beside = settings.beside_endpoints(service)
    log.info("%s: %s is taken (another %s on this host?): listening on a free port instead, connected to %s",
             service, ",".join(listen), service, ",".join(beside.zenoh_connect))
    try:
        return zenoh.open(zenoh_config(beside, service))
    except zenoh.ZError as again:
        raise SettingsError([f"LGR_ZENOH_BASE_PORT={settings.zenoh_base_port}: no local Zenoh listener could be "
                             f"opened ({str(again).split(' at /')[0]}); accepted values: a base port whose next "
                             "five ports are free, or LGR_ZENOH_LISTEN"]) from None
