"""`lgr mapper`: run the mapper service (configured by `LGR_*` environment variables; see the
service's README for the table)."""

from __future__ import annotations

import argparse

from lgr_common.service import serve

from lgr_mapper import __version__
from lgr_mapper.service import main as service_main
from lgr_mapper.settings import MapperSettings


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="lgr mapper", description=__doc__)
    parser.parse_args(argv)
    serve("mapper", MapperSettings.load(), service_main, __version__)
