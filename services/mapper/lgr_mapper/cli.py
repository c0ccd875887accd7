"""`lgr mapper`: run the mapper service (configured by `LGR_*` environment variables; see the
service's README for the table)."""

from __future__ import annotations

import argparse
import functools

from lgr_common.asgi import is_loopback
from lgr_common.errors import SettingError
from lgr_common.service import serve

from lgr_mapper import __version__
from lgr_mapper.service import main as service_main
from lgr_mapper.settings import MapperSettings


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="lgr mapper", description=__doc__)
    parser.add_argument("--host", default=None, help="MRID's HTTP API host (default LGR_MAPPER_HTTP_HOST, 127.0.0.1)")
    parser.add_argument("--port", type=int, default=None,
                        help="serve MRID's HTTP API on this port (default LGR_MAPPER_HTTP_PORT; unset: no HTTP)")
    args = parser.parse_args(argv)
    settings = MapperSettings.load()
    host = args.host or settings.mapper_http_host
    if (args.port is not None or settings.mapper_http_port is not None) and settings.mapper_http_token is None \
            and not is_loopback(host):
        raise SettingError("LGR_MAPPER_HTTP_TOKEN", f"serving MRID's API on {host} (beyond this machine) requires a "
                                                    "bearer token")
    serve("mapper", settings, functools.partial(service_main, http_host=args.host, http_port=args.port), __version__)

