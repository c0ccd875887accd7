"""`lgr navigator`: run the navigator service (settings from `LGR_*`, see `NavigatorSettings`)."""

from __future__ import annotations

import argparse

from lgr_common.service import serve

from lgr_navigator import __version__
from lgr_navigator.service import main as service_main
from lgr_navigator.settings import NavigatorSettings


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="lgr navigator", description=__doc__)
    parser.parse_args(argv)
    serve("navigator", NavigatorSettings.load(), service_main, __version__)
