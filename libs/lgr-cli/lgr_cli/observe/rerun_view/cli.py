"""`lgr rerun`: the bus tap into Rerun."""

from __future__ import annotations

import argparse
import asyncio
import os
import signal
import sys

from lgr_common import keys

from lgr_cli.observe.rerun_view.sinks import parse_sink  # noqa
from lgr_cli.observe.rerun_view.view import RerunView  # noqa



def main(argv: list[str] | None = None) -> int:
    """`lgr rerun [--sink SINK] [--key 'lgr/**']`: everything on the bus, into Rerun, live."""
    from lgr_common.bus import Bus
    from lgr_common.logs import setup_logging
    from lgr_common.settings import LgrSettings

    from lgr_cli.observe.tap import BusTap

    parser = argparse.ArgumentParser(prog="lgr rerun", description=main.__doc__)
    parser.add_argument("--sink", default=os.environ.get("LGR_RERUN") or "web",
                        help="FILE.rrd, rerun+http://HOST:PORT/proxy (a running viewer), web[:WEB_PORT[:GRPC_PORT]] "
                             "(serve the web viewer) or spawn (start the native viewer); default $LGR_RERUN or web")
    parser.add_argument("--key", default=f"{keys.ROOT}/**", help="Zenoh key expression to watch (default lgr/**)")
    parser.add_argument("--duration", type=float, default=None, help="stop after this many seconds")
    parser.add_argument("--log-level", default="INFO")
    args = parser.parse_args(argv)
    setup_logging("rerun", args.log_level)
    try:
        sink = parse_sink(args.sink)
    except ValueError as exc:
        parser.error(str(exc))

    async def run() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        view = RerunView(sink)
        if view.url:
            print(f"lgr rerun: streaming to {view.url}" + (f", web viewer http://127.0.0.1:{sink.web_port}"
                                                          if sink.kind == "web" else ""), flush=True)
        bus = Bus.open(LgrSettings())
        tap = BusTap(bus.session, args.key, lambda t: view.observe(t.key, t.message))
        try:
            if args.duration is None:
                await stop.wait()
            else:
                try:
                    await asyncio.wait_for(stop.wait(), args.duration)
                except asyncio.TimeoutError:
                    pass
        finally:
            tap.close()
            bus.close()
            out = view.close()
            print(f"lgr rerun: {view.recordings} recordings, {tap.counters.get('tap_received'):.0f} messages"
                  + (f", {view.dropped} not shown (viewer behind)" if view.dropped else "")
                  + (f", {tap.counters.get('tap_dropped'):.0f} dropped" if tap.counters.get("tap_dropped") else "")
                  + (f"; wrote {out}" if out else ""), flush=True)

    asyncio.run(run())
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
