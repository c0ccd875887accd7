"""`lgr perception`: run the perception service (views in, detections out, for every robot).

Configured by the environment: LGR_PERCEPTION_DETECTOR, LGR_PERCEPTION_NOISE, LGR_PERCEPTION_SEED
and the noise parameters (see services/perception/README.md). `lgr perception eval` measures
detection quality against the simulator's ground truth.
"""

from __future__ import annotations

import argparse

from lgr_common.service import serve

from lgr_perception import __version__
from lgr_perception.service import main as service_main
from lgr_perception.settings import PerceptionSettings


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="lgr perception", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.parse_args(argv)
    serve("perception", PerceptionSettings.load(), service_main, __version__)
