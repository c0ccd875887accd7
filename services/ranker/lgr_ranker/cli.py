"""`lgr ranker api|worker`: run the ranker's REST API or one of its workers.

    lgr ranker api --host 127.0.0.1 --port 8751    # POST /v1/rank; inline without LGR_REDIS_URL
    lgr ranker worker                              # executes jobs from Redis (needs LGR_REDIS_URL)
"""

from __future__ import annotations

import argparse
import functools

from lgr_common.asgi import is_loopback
from lgr_common.errors import SettingError
from lgr_common.service import serve
from lgr_common.settings import LOCAL_RANKER_PORT

from lgr_ranker import __version__
from lgr_ranker.service import api_main, worker_main
from lgr_ranker.settings import RankerSettings


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="lgr ranker", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="role", required=True)
    api = sub.add_parser("api", help="serve POST /v1/rank")
    api.add_argument("--host", default="127.0.0.1")
    api.add_argument("--port", type=int, default=LOCAL_RANKER_PORT)
    sub.add_parser("worker", help="execute ranking jobs from the Redis queue")
    args = parser.parse_args(argv)
    settings = RankerSettings.load()
    if args.role == "api":
        if settings.ranker_auth_token is None and not is_loopback(args.host):
            raise SettingError("LGR_RANKER_AUTH_TOKEN", f"serving on {args.host} (beyond this machine) requires a "
                                                        "bearer token; `lgr certs` makes one (secrets/ranker.env)")
        serve("ranker", settings, functools.partial(api_main, host=args.host, port=args.port), __version__)
    else:
        serve("ranker-worker", settings, worker_main, __version__)

